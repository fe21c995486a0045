"""Shipping the outbox to the lab: each batch in one lab transaction of idempotent
upserts, then acknowledged in the store.

At least once, never twice: a row is upserted on ``(bench_id, its key)``, so a batch sent
again after a crash between the lab's commit and the outbox's acknowledgement (an engine
SIGKILLed, a power cut) overwrites the rows with the same content. A batch the lab
refuses for one row's content (:class:`app.lab.pg.LabRejected`) is sent again row by row:
the refused rows are set aside in the outbox with the server's message (kept, shown in
``lab sync --status``), the rest ship.

Order inside a transaction: the bench's row, the runs the batch's points, results and
alarms reference (inserted if missing, untouched if present: their own queued change
brings their content), then the tables parents first (``OUTBOX_TABLES``' order).
"""

from __future__ import annotations

import socket
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from app.engine.store_schema import OUTBOX_TABLES
from app.lab import pg, schema
from app.lab.outbox import Batch, Outbox
from app.lab.settings import LabSection, url_without_secrets
from control.text import Msg

__all__ = ["ShipReport", "prepare", "ship_all", "ship_batch"]

_TIME_COLUMNS = frozenset({"started_at", "ended_at", "created_at", "wall_time", "ack_time"})


def _value(column: str) -> str:
    if column in schema.JSON_COLUMNS:
        return "%s::jsonb"
    if column in _TIME_COLUMNS:
        return "%s::timestamptz"
    return "%s"


def _upsert(table: str, *, parents_only: bool = False) -> str:
    columns = schema.TABLE_COLUMNS[table]
    key = columns[0]
    names = ", ".join(("bench_id", *columns, "queued_at"))
    values = ", ".join(("%s", *(_value(c) for c in columns),
                        "COALESCE(%s::timestamptz, now())"))
    if parents_only:
        return (f"INSERT INTO {table} ({names}) VALUES ({values}) "  # noqa: S608 - fixed names
                f"ON CONFLICT (bench_id, {key}) DO NOTHING")
    updates = ", ".join(f"{c} = EXCLUDED.{c}" for c in (*columns[1:], "queued_at"))
    return (f"INSERT INTO {table} ({names}) VALUES ({values}) "  # noqa: S608 - fixed names
            f"ON CONFLICT (bench_id, {key}) DO UPDATE SET {updates}, synced_at = now()")


_SQL = {table: _upsert(table) for table in OUTBOX_TABLES}
_PARENT_RUN_SQL = _upsert("runs", parents_only=True)
_BENCH_SQL = ("INSERT INTO benches (bench_id, name, host, software_version, store_schema) "
              "VALUES (%s, %s, %s, %s, %s) ON CONFLICT (bench_id) DO UPDATE SET "
              "name = EXCLUDED.name, host = EXCLUDED.host, "
              "software_version = EXCLUDED.software_version, "
              "store_schema = EXCLUDED.store_schema, last_seen = now()")


@dataclass(frozen=True)
class BenchIdentity:
    """Who ships: the store's ``bench_id`` and what the lab shows of the bench."""

    bench_id: str
    name: str
    host: str
    software_version: str
    store_schema: int

    def row(self) -> tuple[Any, ...]:
        return (self.bench_id, self.name, self.host, self.software_version, self.store_schema)


def identity(outbox: Outbox, name: str) -> BenchIdentity:
    from app import __version__

    return BenchIdentity(outbox.bench_id(), name, socket.gethostname(), __version__,
                         outbox.store_schema())


@dataclass(frozen=True)
class ShipReport:
    """One call of :func:`ship_all`: entries acknowledged, rows set aside, batches."""

    shipped: int
    rejected: int
    batches: int


def prepare(conn: Any, lab: LabSection | None, bench: BenchIdentity) -> None:
    """Migrate the lab schema (``LabSchemaTooNew`` if it is ahead of us) and register
    the bench."""
    def run() -> None:
        schema.migrate(conn)
        with conn.transaction():
            conn.execute(_BENCH_SQL, bench.row())
    pg.call(lab, run)


def _send(conn: Any, bench: BenchIdentity, batch: Batch) -> None:
    # A transaction of its own, never a savepoint of an open one: acknowledged in the
    # outbox once this block returns, the rows must be committed by then.
    if conn.info.transaction_status != pg.IDLE:
        raise pg.LabError(Msg("the lab connection has a transaction open: a batch would "
                              "not be committed on its own"))
    with conn.transaction():
        conn.execute(_BENCH_SQL, bench.row())
        with conn.cursor() as cur:
            if batch.parent_runs:
                cur.executemany(_PARENT_RUN_SQL, [(bench.bench_id, *r) for r in batch.parent_runs])
            for table in OUTBOX_TABLES:
                rows = batch.rows.get(table)
                if rows:
                    cur.executemany(_SQL[table], [(bench.bench_id, *r) for r in rows])


def ship_batch(conn: Any, lab: LabSection | None, bench: BenchIdentity, outbox: Outbox,
               limit: int) -> tuple[int, int]:
    """Ship up to ``limit`` entries; returns ``(acknowledged, set aside)``. Raises
    ``LabUnavailable`` / ``LabError`` (nothing acknowledged) when the lab fails."""
    batch = outbox.read(limit)
    if not batch:
        return 0, 0
    try:
        with pg.translated(lab):
            _send(conn, bench, batch)
    except pg.LabRejected:
        return _one_by_one(conn, lab, bench, outbox, batch)
    outbox.done(batch.seqs, now_iso(), _name(lab))
    return len(batch), 0


def _one_by_one(conn: Any, lab: LabSection | None, bench: BenchIdentity, outbox: Outbox,
                batch: Batch) -> tuple[int, int]:
    """A refused batch sent again a row at a row (each with the runs it references)."""
    parents = {r[0]: r for r in batch.parent_runs}
    rows_of = {(t, str(r[0])): r for t, rows in batch.rows.items() for r in rows}
    shipped: list[int] = []
    rejected = 0
    for (table, key), seq in batch.entry_of.items():
        row = rows_of[(table, key)]
        single = Batch(seqs=[seq], rows={table: [row]})
        run_id = _run_of(table, row)
        if run_id in parents:
            single.parent_runs = [parents[run_id]]
        try:
            with pg.translated(lab):
                _send(conn, bench, single)
        except pg.LabRejected as exc:
            outbox.reject(seq, str(exc))
            rejected += 1
            continue
        shipped.append(seq)
    gone = sorted(set(batch.seqs) - set(batch.entry_of.values()))  # rows no longer stored
    outbox.done(shipped + gone, now_iso(), _name(lab))
    return len(shipped) + len(gone), rejected


def _run_of(table: str, row: tuple[Any, ...]) -> str | None:
    """The run a lab row of ``table`` references (None for runs and calibrations)."""
    columns = schema.TABLE_COLUMNS[table]
    return row[columns.index("run_id")] if "run_id" in columns else None


def ship_all(conn: Any, lab: LabSection | None, bench: BenchIdentity, outbox: Outbox,
             batch_size: int, max_batches: int | None = None,
             after_batch: Callable[[], None] | None = None) -> ShipReport:
    """Ship batches until the outbox is empty (or ``max_batches`` were sent);
    ``after_batch`` is called after each acknowledged batch (progress)."""
    shipped = rejected = batches = 0
    while max_batches is None or batches < max_batches:
        done, aside = ship_batch(conn, lab, bench, outbox, batch_size)
        if done == 0 and aside == 0:
            break
        shipped, rejected, batches = shipped + done, rejected + aside, batches + 1
        if after_batch is not None:
            after_batch()
    return ShipReport(shipped, rejected, batches)


def _name(lab: LabSection | None) -> str | None:
    return None if lab is None else url_without_secrets(lab.database_url)


def now_iso() -> str:
    """The current UTC time as the store writes it (ISO 8601, milliseconds)."""
    return datetime.now(UTC).isoformat(timespec="milliseconds")
