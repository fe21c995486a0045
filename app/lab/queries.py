"""The read side of the lab: its history across benches, one run for its report, the
CSV export (``fertibench history --lab``, ``report RUN --lab``, ``lab export``).

Every function takes an open lab connection (``app.lab.pg.connect``) and the lab's
settings (for the messages); psycopg's errors come out as ``app.lab.pg.LabError`` and its
kinds. Values come back as the bench's store holds them: times as its ISO UTC text with
milliseconds (``2026-12-18T06:41:46.797+00:00``), JSON columns decoded, so a lab row
compares equal to the bench's record. (A JSON object read from the lab has its keys in
``jsonb``'s order, not the bench's: equal as dicts, and every report format looks keys up
or sorts them.)

A bench is named by its ``[bench] name`` or its ``bench_id`` (32 hex digits; a prefix of
at least :data:`MIN_ID_PREFIX` is enough when it names one bench).
"""

from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from app.engine.store_schema import Point, Result, Run
from app.lab import pg, schema
from app.lab.settings import LabSection, url_without_secrets
from control.text import Msg

__all__ = ["EXPORT_TABLES", "MAX_BENCH_CHARS", "MIN_ID_PREFIX", "LabRun", "bench_ids",
           "check_bench_text", "check_out_dir", "export_csv", "lab_history", "lab_run", "parse_since"]

MIN_ID_PREFIX = 6
"""Hex digits a bench id prefix needs to name a bench."""

MAX_BENCH_CHARS = 128
"""The longest bench name or id a user may type."""

MAX_RUN_ID_CHARS = 128
"""The longest run id (as the store allows)."""

EXPORT_TABLES = ("benches", "runs", "calibrations", "procedure_points", "procedure_results",
                 "alarms", "commissioning")
"""The lab tables ``export_csv`` writes, one CSV each, parents first."""

_BENCH_COLUMNS = ("bench_id", "name", "host", "software_version", "store_schema",
                  "first_seen", "last_seen")
_RUN_COLUMNS = ("id", "kind", "rig", "started_at", "ended_at", "status", "config_hash",
                "calibration_version", "seed", "operator", "material", "meta", "log_path")
_POINT_COLUMNS = ("id", "run_id", "procedure", "point_key", "repetition", "data",
                  "created_at", "config_hash", "calibration_version", "seed")


def _iso(value: Any) -> Any:
    """A ``timestamptz`` as the store's text; anything else as it is."""
    if isinstance(value, datetime):
        return value.astimezone(UTC).isoformat(timespec="milliseconds")
    return value


def _where(lab: LabSection | None) -> str:
    return url_without_secrets(lab.database_url) if lab is not None else "the lab database"


# -- benches -------------------------------------------------------------------------------

def check_bench_text(text: str) -> str:
    """``text`` as typed for ``--bench``: 1 to :data:`MAX_BENCH_CHARS` printable
    characters (``ValueError`` naming ``--bench`` otherwise)."""
    if not isinstance(text, str) or not 1 <= len(text) <= MAX_BENCH_CHARS or \
            not text.isprintable() or not text.strip():
        raise ValueError(Msg("--bench must be a bench name or id of 1 to {max} printable "
                             "characters, got {text!r}", max=MAX_BENCH_CHARS,
                             text=str(text)[:MAX_BENCH_CHARS + 10]))
    return text


def bench_ids(conn: Any, bench: str | None, lab: LabSection | None = None) -> list[str] | None:
    """The bench ids ``bench`` names (``None``: every bench, no filter). A name names
    every bench of that name; else a bench id or a prefix of at least
    :data:`MIN_ID_PREFIX` hex digits naming one bench. ``ValueError`` listing the lab's
    bench names when it names none."""
    if bench is None:
        return None
    text = check_bench_text(bench).strip()
    with pg.translated(lab), conn.transaction():
        _check_lab(conn, lab)
        return _bench_ids(conn, text, lab)


def _check_lab(conn: Any, lab: LabSection | None) -> None:
    """``ValueError`` when the lab database has no fertibench tables yet (no bench ever
    shipped to it) rather than the server's "relation does not exist"."""
    if conn.execute("SELECT to_regclass('benches') IS NULL OR to_regclass('runs') IS NULL"
                    ).fetchone()[0]:
        raise ValueError(Msg("the lab database {lab} holds no fertibench records yet: no "
                             "bench has shipped to it (fertibench lab sync on a bench)",
                             lab=_where(lab)))


def _bench_ids(conn: Any, text: str, lab: LabSection | None) -> list[str]:
    known = [(r[0], r[1]) for r in conn.execute(
        "SELECT bench_id, name FROM benches ORDER BY name, bench_id").fetchall()]
    by_name = [bid for bid, name in known if name == text]
    if by_name:
        return by_name
    lowered = text.lower()
    if len(lowered) >= MIN_ID_PREFIX and all(c in "0123456789abcdef" for c in lowered):
        by_id = [bid for bid, __ in known if bid.startswith(lowered)]
        if len(by_id) == 1:
            return by_id
        if by_id:
            raise ValueError(Msg("--bench {bench!r} is the start of several bench ids "
                                 "({ids}); give more digits", bench=text,
                                 ids=", ".join(by_id)))
    names = ", ".join(sorted({name for __, name in known})) or "-"
    raise ValueError(Msg("--bench {bench!r}: no such bench in the lab {lab}; its benches: "
                         "{names} (a name, or a bench id of at least {digits} hex digits)",
                         bench=text, lab=_where(lab), names=names, digits=MIN_ID_PREFIX))


# -- history -------------------------------------------------------------------------------

_RUNS_SQL = (
    "SELECT r.bench_id, b.name, " + ", ".join(f"r.{c}" for c in _RUN_COLUMNS)
    + ", r.schedule_version, res.summary, res.passed, res.created_at "
    "FROM runs r JOIN benches b USING (bench_id) "
    "LEFT JOIN procedure_results res ON res.bench_id = r.bench_id AND res.run_id = r.id ")

_POINTS_SQL = (
    "SELECT p.bench_id, " + ", ".join(f"p.{c}" for c in _POINT_COLUMNS)
    + " FROM procedure_points p JOIN unnest(%s::text[], %s::text[]) AS k(bench_id, run_id) "
    "ON p.bench_id = k.bench_id AND p.run_id = k.run_id ORDER BY p.bench_id, p.run_id, p.id")


@dataclass(frozen=True)
class LabRun:
    """A run as the lab holds it: the store's records (``app.reports.render`` takes
    ``run``, ``points``, ``result`` as for a local run) and the bench it ran on."""

    bench: str
    bench_id: str
    run: Run
    points: list[Point]
    result: Result | None
    schedule_version: int | None


def _lab_run(row: tuple[Any, ...], points: list[Point]) -> LabRun:
    bench_id, name = row[0], row[1]
    n = len(_RUN_COLUMNS)
    run = Run(**{c: _iso(v) for c, v in zip(_RUN_COLUMNS, row[2:2 + n], strict=True)})
    schedule, summary, passed, created = row[2 + n:]
    result = None if passed is None else Result(run.id, summary, bool(passed), _iso(created))
    return LabRun(name, bench_id, run, points, result, schedule)


def _points(conn: Any, keys: list[tuple[str, str]]) -> dict[tuple[str, str], list[Point]]:
    out: dict[tuple[str, str], list[Point]] = {k: [] for k in keys}
    if not keys:
        return out
    rows = conn.execute(_POINTS_SQL, ([k[0] for k in keys], [k[1] for k in keys])).fetchall()
    for r in rows:
        point = Point(**{c: _iso(v) for c, v in zip(_POINT_COLUMNS, r[1:], strict=True)})
        out[(r[0], point.run_id)].append(point)
    return out


def _runs(conn: Any, where: str, params: tuple[Any, ...],
          limit: int | None = None) -> list[LabRun]:
    sql = _RUNS_SQL + where + " ORDER BY r.started_at DESC, b.name, r.bench_id, r.id DESC"
    if limit is not None:
        sql, params = sql + " LIMIT %s", (*params, limit)
    rows = conn.execute(sql, params).fetchall()
    points = _points(conn, [(r[0], r[2]) for r in rows])
    return [_lab_run(r, points[(r[0], r[2])]) for r in rows]


def _point_dict(p: Point) -> dict[str, Any]:
    return {"id": p.id, "procedure": p.procedure, "point_key": p.point_key,
            "repetition": p.repetition, "data": p.data, "created_at": p.created_at,
            "config_hash": p.config_hash, "calibration_version": p.calibration_version,
            "seed": p.seed}


def lab_history(conn: Any, limit: int, bench: str | None = None, *,
                lab: LabSection | None = None) -> list[dict[str, Any]]:
    """The newest ``limit`` runs of the lab (of ``bench`` only, if given), newest first
    across benches: the keys of ``app.commands.history.history_rows`` plus ``bench``
    (its name), ``bench_id``, ``calibration_version``, ``schedule_version`` and
    ``points`` (the run's points in id order, as the store holds them)."""
    from app.commands.history import history_row

    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ValueError(Msg("limit must be a whole number >= 1, got {limit!r}", limit=limit))
    text = None if bench is None else check_bench_text(bench).strip()
    with pg.translated(lab), conn.transaction():
        _check_lab(conn, lab)
        ids = None if text is None else _bench_ids(conn, text, lab)
        where, params = ("WHERE r.bench_id = ANY(%s)", (ids,)) if ids is not None else ("", ())
        runs = _runs(conn, where, params, limit)
    out = []
    for found in runs:
        out.append({**history_row(found.run, found.result), "bench": found.bench,
                    "bench_id": found.bench_id,
                    "calibration_version": found.run.calibration_version,
                    "schedule_version": found.schedule_version,
                    "points": [_point_dict(p) for p in found.points]})
    return out


def lab_run(conn: Any, run_id: str, bench: str | None = None, *,
            lab: LabSection | None = None) -> LabRun:
    """The run ``run_id`` of the lab (on ``bench``, if given). ``ValueError`` when no
    bench has it, or when several do and ``bench`` was not given (naming them)."""
    if not isinstance(run_id, str) or not 1 <= len(run_id) <= MAX_RUN_ID_CHARS or \
            not run_id.isprintable():
        raise ValueError(Msg("RUN_ID must be 1 to {max} printable characters, got {run_id!r}",
                             max=MAX_RUN_ID_CHARS, run_id=str(run_id)[:MAX_RUN_ID_CHARS + 10]))
    text = None if bench is None else check_bench_text(bench).strip()
    with pg.translated(lab), conn.transaction():
        _check_lab(conn, lab)
        ids = None if text is None else _bench_ids(conn, text, lab)
        where = "WHERE r.id = %s"
        params: tuple[Any, ...] = (run_id,)
        if ids is not None:
            where, params = where + " AND r.bench_id = ANY(%s)", (run_id, ids)
        found = _runs(conn, where, params)
    if not found:
        if bench is not None:
            raise ValueError(Msg("RUN_ID {run_id!r}: bench {bench!r} has no such run in the "
                                 "lab {lab} (see fertibench history --lab --bench {bench})",
                                 run_id=run_id, bench=bench, lab=_where(lab)))
        raise ValueError(Msg("RUN_ID {run_id!r}: no such run in the lab {lab} (see "
                             "fertibench history --lab)", run_id=run_id, lab=_where(lab)))
    if len(found) > 1:
        raise ValueError(Msg("RUN_ID {run_id!r} is a run of several benches ({benches}); "
                             "say which with --bench (its name or bench id)", run_id=run_id,
                             benches=", ".join(f"{f.bench} ({f.bench_id[:8]})"
                                               for f in found)))
    return found[0]


# -- export --------------------------------------------------------------------------------

def parse_since(text: str) -> datetime:
    """``--since`` as an aware UTC time: an ISO 8601 date or date and time (no offset:
    UTC). ``ValueError`` naming ``--since`` otherwise."""
    if not isinstance(text, str) or not 1 <= len(text) <= 64:
        raise ValueError(Msg("--since must be an ISO 8601 date or time (UTC), such as "
                             "2026-12-01 or 2026-12-01T08:00, got {text!r}",
                             text=str(text)[:80]))
    try:
        when = datetime.fromisoformat(text.strip())
    except ValueError:
        raise ValueError(Msg("--since must be an ISO 8601 date or time (UTC), such as "
                             "2026-12-01 or 2026-12-01T08:00, got {text!r}",
                             text=text)) from None
    if when.tzinfo is None:
        return when.replace(tzinfo=UTC)
    return when.astimezone(UTC)


def _columns(table: str) -> tuple[str, ...]:
    if table == "benches":
        return _BENCH_COLUMNS
    return ("bench_id", *schema.TABLE_COLUMNS[table], "queued_at", "synced_at")


def _header(table: str) -> list[str]:
    """A CSV's header: the lab's columns, with the bench's name after ``bench_id``."""
    columns = list(_columns(table))
    if table != "benches":
        columns.insert(1, "bench_name")
    return columns


def _export_sql(table: str, ids: list[str] | None,
                since: datetime | None) -> tuple[str, list[Any]]:
    t = "t"
    select = ", ".join(f"{t}.{c}" for c in _columns(table))
    conds: list[str] = []
    params: list[Any] = []
    if table == "benches":
        sql = f"SELECT {select} FROM benches {t}"  # noqa: S608 - fixed names
    else:
        sql = (f"SELECT {t}.bench_id, b.name, {select.split(', ', 1)[1]} "  # noqa: S608
               f"FROM {table} {t} JOIN benches b USING (bench_id)")
    if ids is not None:
        conds.append(f"{t}.bench_id = ANY(%s)")
        params.append(ids)
    if since is not None:
        if table == "runs":
            conds.append(f"{t}.started_at >= %s")
            params.append(since)
        elif table in ("procedure_points", "procedure_results"):
            conds.append(f"EXISTS (SELECT 1 FROM runs r WHERE r.bench_id = {t}.bench_id "
                         f"AND r.id = {t}.run_id AND r.started_at >= %s)")
            params.append(since)
        elif table == "alarms":
            conds.append(f"(EXISTS (SELECT 1 FROM runs r WHERE r.bench_id = {t}.bench_id "
                         f"AND r.id = {t}.run_id AND r.started_at >= %s) "
                         f"OR ({t}.run_id IS NULL AND {t}.wall_time >= %s))")
            params += [since, since]
        elif table in ("calibrations", "commissioning"):
            conds.append(f"{t}.created_at >= %s")
            params.append(since)
    if conds:
        sql += " WHERE " + " AND ".join(conds)
    key = "bench_id" if table == "benches" else schema.TABLE_COLUMNS[table][0]
    return sql + f" ORDER BY {t}.bench_id, {t}.{key}", params


def _cell(column: str, value: Any) -> Any:
    if value is None:
        return ""
    if column in schema.JSON_COLUMNS:
        return json.dumps(value, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return _iso(value)


def check_out_dir(out_dir: Path, force: bool) -> None:
    """Refuse (``ValueError`` naming ``--out``) a file, or a non-empty directory unless
    ``force`` (then only the export's own CSV files are replaced)."""
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(Msg("--out: {out} exists and is not a directory", out=out_dir))
    if out_dir.is_dir() and any(out_dir.iterdir()) and not force:
        raise ValueError(Msg("--out: {out} is not empty; give an empty or new directory, "
                             "or --force to overwrite its CSV files", out=out_dir))


def export_csv(conn: Any, out_dir: str | os.PathLike[str], bench: str | None = None,
               since: datetime | str | None = None, *, force: bool = False,
               lab: LabSection | None = None) -> dict[str, int]:
    """Write one CSV per lab table (:data:`EXPORT_TABLES`) into ``out_dir``, of one
    consistent snapshot of the lab: the lab's columns with ``bench_name`` after
    ``bench_id``, JSON as compact JSON text, times as ISO UTC text, booleans
    ``true``/``false``, NULL as an empty cell. ``bench``: that bench's rows only;
    ``since``: the runs started at or after it and their points, results and alarms (an
    alarm outside a run by its time), calibrations and commissioning records created at
    or after it. Refuses (``ValueError``) a non-empty ``out_dir`` unless ``force``.
    Returns ``{table: rows written}``."""
    path = Path(out_dir)
    check_out_dir(path, force)
    when = parse_since(since) if isinstance(since, str) else since
    text = None if bench is None else check_bench_text(bench).strip()
    counts: dict[str, int] = {}
    with pg.translated(lab), conn.transaction():
        # One snapshot of every table (``conn`` must have no transaction open): rows
        # shipped meanwhile are in none of the files.
        conn.execute("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ, READ ONLY")
        _check_lab(conn, lab)
        ids = None if text is None else _bench_ids(conn, text, lab)
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ValueError(Msg("--out: cannot create {out}: {strerror}", out=path,
                                 strerror=exc.strerror)) from None
        for table in EXPORT_TABLES:
            counts[table] = _write_table(conn, path, table, ids, when)
    return counts


def _write_table(conn: Any, out: Path, table: str, ids: list[str] | None,
                 since: datetime | None) -> int:
    sql, params = _export_sql(table, ids, since)
    header = _header(table)
    target = out / f"{table}.csv"
    partial = out / f".{table}.csv.partial"
    n = 0
    try:
        # a server-side cursor: the rows stream, a big table is never all in memory
        with open(partial, "w", encoding="utf-8", newline="") as f, \
                conn.cursor(name=f"fertibench_export_{table}") as cur:
            writer = csv.writer(f)
            writer.writerow(header)
            cur.execute(sql, params)
            while rows := cur.fetchmany(2000):
                for row in rows:
                    writer.writerow([_cell(c, v) for c, v in zip(header, row, strict=True)])
                n += len(rows)
        os.replace(partial, target)
    except OSError as exc:
        partial.unlink(missing_ok=True)
        raise ValueError(Msg("--out: cannot write {file}: {strerror}", file=target,
                             strerror=exc.strerror)) from None
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    return n
