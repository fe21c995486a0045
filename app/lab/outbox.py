"""The bench side of the lab replication: the store's outbox (SQLite).

The store's triggers (``app.engine.store_schema``, version 4) queue ``(table, key)`` of
every inserted or updated row of a replicated table in the same transaction as the change:
nothing committed can miss the queue, whichever process wrote it (the engine, a
``tune --save``, a CLI calibration). :class:`Outbox` reads the queue in ``seq`` order
with the rows' *current* content, and forgets an entry only after the lab committed it
(:meth:`Outbox.done`, by ``seq``: an entry replaced meanwhile by a newer change has a new
``seq`` and stays queued).

Its own connection to the store file: the shipper never takes the store's lock, and its
writes (deleting shipped entries) use ``synchronous=NORMAL``: a power cut can undo the
last deletions, which only re-ships those rows (idempotent), so the fsync is not worth a
delay in the engine's own commits.
"""

from __future__ import annotations

import json
import os
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.engine.store_schema import OUTBOX_TABLES
from control.text import Msg

__all__ = ["Batch", "Outbox", "OutboxState"]

_CHILD_TABLES = ("procedure_points", "procedure_results", "alarms", "commissioning")
"""Tables whose rows reference a run: the run goes with them (the lab's foreign keys)."""

_TEXT_KEYED = ("runs", "procedure_results")
"""Tables keyed by text (a run id); the others by an integer."""


@dataclass
class Batch:
    """Entries read from the outbox and the lab rows they stand for.

    ``rows[table]``: tuples in ``app.lab.schema.TABLE_COLUMNS`` order plus ``queued_at``;
    ``parent_runs``: runs the batch's children reference that it does not ship itself
    (inserted if the lab lacks them, else left as they are); ``seqs`` the entries to
    acknowledge; ``queued_at`` each entry's queue time by ``seq``."""

    seqs: list[int] = field(default_factory=list)
    rows: dict[str, list[tuple[Any, ...]]] = field(default_factory=dict)
    parent_runs: list[tuple[Any, ...]] = field(default_factory=list)
    entry_of: dict[tuple[str, str], int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.seqs)


@dataclass(frozen=True)
class OutboxState:
    """What ``status`` shows of the replication, read from the store (no lab needed)."""

    backlog: int
    rejected: int
    oldest_queued_at: str | None
    lab: str | None
    last_attempt_at: str | None
    last_sync_at: str | None
    last_error: str | None
    failing_since: str | None
    shipped_total: int

    def as_dict(self) -> dict[str, Any]:
        return {"backlog": self.backlog, "rejected": self.rejected,
                "oldest_queued_at": self.oldest_queued_at, "recorded_lab": self.lab,
                "last_attempt_at": self.last_attempt_at, "last_sync_at": self.last_sync_at,
                "last_error": self.last_error, "failing_since": self.failing_since,
                "shipped_total": self.shipped_total}


def lab_row(table: str, r: sqlite3.Row) -> tuple[Any, ...]:
    """A store row as the lab's columns (``app.lab.schema.TABLE_COLUMNS``): JSON columns
    stay JSON text (cast to jsonb by the server), SQLite's 0/1 become booleans, and a run's
    calibration and schedule versions are lifted out of its meta."""
    if table == "runs":
        meta = json.loads(r["meta_json"])
        controller = meta.get("controller") if isinstance(meta, dict) else None
        versions = meta.get("calibration_versions") if isinstance(meta, dict) else None
        schedule = controller.get("schedule_version") if isinstance(controller, dict) else None
        return (r["id"], r["kind"], r["rig"], r["started_at"], r["ended_at"], r["status"],
                r["config_hash"], r["calibration_version"],
                None if versions is None else json.dumps(versions),
                schedule if isinstance(schedule, int) else None, r["seed"], r["operator"],
                r["material"], r["meta_json"], r["log_path"])
    if table == "calibrations":
        return (r["version"], r["created_at"], r["kind"], r["coefficients_json"],
                r["data_json"], r["r2"], r["note"], r["override_reason"], bool(r["active"]))
    if table == "procedure_points":
        return (r["id"], r["run_id"], r["procedure"], r["point_key"], r["repetition"],
                r["data_json"], r["created_at"], r["config_hash"], r["calibration_version"],
                r["seed"])
    if table == "procedure_results":
        return (r["run_id"], r["summary_json"], bool(r["passed"]), r["created_at"])
    if table == "alarms":
        return (r["id"], r["run_id"], r["time_s"], r["wall_time"], r["code"], r["message"],
                bool(r["acknowledged"]), r["ack_time"], r["config_hash"],
                r["calibration_version"], r["seed"], r["message_code_json"])
    if table == "commissioning":
        return (r["id"], r["created_at"], r["bench"], r["devices_hash"], r["state"],
                r["run_id"], r["reason"], r["operator"], r["summary_json"])
    raise ValueError(Msg("table must be one of {tables}, got {table!r}",
                         tables=", ".join(OUTBOX_TABLES), table=table))


class Outbox:
    """The outbox of the store at ``path`` (a store of schema version 4 or later: open it
    once with ``app.engine.store.Store`` first, which migrates it)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(Msg("no bench database at {path}", path=self.path))
        self._db = sqlite3.connect(self.path, timeout=5.0, isolation_level=None,
                                   check_same_thread=False)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.execute("PRAGMA busy_timeout=5000")
        rows = self._db.execute("SELECT name FROM sqlite_master WHERE type = 'table' AND "
                                "name = 'bench_identity'").fetchall()
        if not rows:
            self._db.close()
            raise ValueError(Msg("{path} has no outbox (store schema older than 4): open "
                                 "it with this fertibench once", path=self.path))

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> Outbox:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def bench_id(self) -> str:
        return self._db.execute("SELECT bench_id FROM bench_identity").fetchone()[0]

    def store_schema(self) -> int:
        return self._db.execute("SELECT MAX(version) FROM schema_migrations").fetchone()[0]

    def read(self, limit: int) -> Batch:
        """The oldest ``limit`` entries not set aside, with their rows' current content
        (one read transaction: a consistent picture)."""
        batch = Batch()
        db = self._db
        db.execute("BEGIN")
        try:
            entries = db.execute("SELECT seq, tbl, row_key, queued_at FROM outbox "
                                 "WHERE rejected IS NULL ORDER BY seq LIMIT ?",
                                 (limit,)).fetchall()
            queued_at = {e["seq"]: e["queued_at"] for e in entries}
            keys: dict[str, list[tuple[int, str]]] = {}
            for e in entries:
                keys.setdefault(e["tbl"], []).append((e["seq"], e["row_key"]))
            need_runs: set[str] = set()
            for table, key_column in OUTBOX_TABLES.items():
                wanted = keys.get(table, [])
                if not wanted:
                    continue
                by_key = {str(r[key_column]): r for r in self._rows(table, key_column,
                                                                     [k for _, k in wanted])}
                out = batch.rows.setdefault(table, [])
                for seq, key in wanted:
                    batch.seqs.append(seq)
                    row = by_key.get(key)
                    if row is None:  # gone from the store (never done by fertibench)
                        continue
                    out.append((*lab_row(table, row), queued_at[seq]))
                    batch.entry_of[(table, key)] = seq
                    if table in _CHILD_TABLES and row["run_id"] is not None:
                        need_runs.add(row["run_id"])
            shipped_runs = {k for _, k in keys.get("runs", [])}
            missing = sorted(need_runs - shipped_runs)
            for row in self._rows("runs", "id", missing):
                batch.parent_runs.append((*lab_row("runs", row), None))
        finally:
            db.execute("COMMIT")
        return batch

    def _rows(self, table: str, key_column: str, keys: list[str]) -> list[sqlite3.Row]:
        """The rows of ``table`` whose key is among ``keys`` (the outbox's text; integer
        keys compared as integers, so the primary key's index is used)."""
        values: list[Any] = keys if table in _TEXT_KEYED else [int(k) for k in keys]
        out: list[sqlite3.Row] = []
        for i in range(0, len(values), 500):  # SQLite's parameter limit
            chunk = values[i:i + 500]
            marks = ", ".join("?" * len(chunk))
            out += self._db.execute(f"SELECT * FROM {table} WHERE "  # noqa: S608 - fixed names
                                    f"{key_column} IN ({marks})", chunk).fetchall()
        return out

    def done(self, seqs: list[int], synced_at: str, lab: str | None = None) -> None:
        """Forget the shipped entries ``seqs`` and note the success in ``lab`` (host:port/db;
        one transaction)."""
        db = self._db
        db.execute("BEGIN IMMEDIATE")
        try:
            for i in range(0, len(seqs), 500):
                chunk = seqs[i:i + 500]
                db.execute(f"DELETE FROM outbox WHERE seq IN ({', '.join('?' * len(chunk))})",
                           chunk)
            db.execute("UPDATE lab_sync_state SET last_attempt_at = ?, last_sync_at = ?, "
                       "last_error = NULL, failing_since = NULL, "
                       "shipped_total = shipped_total + ?, lab = COALESCE(?, lab)",
                       (synced_at, synced_at, len(seqs), lab))
        except BaseException:
            db.execute("ROLLBACK")
            raise
        db.execute("COMMIT")

    def reject(self, seq: int, error: str) -> None:
        """Set entry ``seq`` aside with the lab's refusal (kept; never shipped again until
        :meth:`retry_rejected`)."""
        self._db.execute("UPDATE outbox SET rejected = ? WHERE seq = ?", (error[:2000], seq))

    def retry_rejected(self) -> int:
        """Queue the set-aside entries again (after the lab was fixed); how many."""
        return self._db.execute("UPDATE outbox SET rejected = NULL WHERE rejected IS NOT NULL"
                                ).rowcount

    def failed(self, error: str, at: str, lab: str | None = None) -> None:
        """Note a failed attempt to reach ``lab`` (the first failure of a streak starts
        ``failing_since``; a failure with another lab than the record's starts a new one)."""
        self._db.execute("UPDATE lab_sync_state SET last_attempt_at = ?, last_error = ?, "
                         "failing_since = CASE WHEN failing_since IS NULL OR "
                         "COALESCE(lab, '') != COALESCE(?, lab, '') THEN ? "
                         "ELSE failing_since END, "
                         "last_sync_at = CASE WHEN COALESCE(lab, '') != COALESCE(?, lab, '') "
                         "THEN NULL ELSE last_sync_at END, lab = COALESCE(?, lab)",
                         (at, error[:2000], lab, at, lab, lab))

    def state(self) -> OutboxState:
        db = self._db
        backlog, rejected = db.execute(
            "SELECT COUNT(*), COUNT(rejected) FROM outbox").fetchone()
        oldest = db.execute("SELECT queued_at FROM outbox WHERE rejected IS NULL "
                            "ORDER BY seq LIMIT 1").fetchone()
        s = db.execute("SELECT * FROM lab_sync_state").fetchone()
        return OutboxState(backlog=backlog - rejected, rejected=rejected,
                           oldest_queued_at=oldest[0] if oldest else None, lab=s["lab"],
                           last_attempt_at=s["last_attempt_at"],
                           last_sync_at=s["last_sync_at"], last_error=s["last_error"],
                           failing_since=s["failing_since"], shipped_total=s["shipped_total"])

    def rejected_entries(self) -> list[dict[str, Any]]:
        return [dict(r) for r in self._db.execute(
            "SELECT seq, tbl, row_key, queued_at, rejected FROM outbox "
            "WHERE rejected IS NOT NULL ORDER BY seq")]

