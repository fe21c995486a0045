"""SQLite store of runs, calibrations, procedure points/results and alarms.

Durability: the database runs in WAL mode with ``synchronous=FULL``. Every public
write is committed before it returns (autocommit; multi-statement changes use one
explicit ``BEGIN IMMEDIATE`` transaction), so each completed measurement is committed at
once and a SIGKILL loses at most the cycle in progress. FULL rather than NORMAL because
NORMAL in WAL mode may roll back the last commits on a power cut, and a bench rig losing
power mid-procedure is a realistic event; our write rate (a point every few seconds, rare
alarms) makes the extra fsync per commit irrelevant.

Threads: one connection opened with ``check_same_thread=False`` and guarded by a lock;
SQLite serialises writers anyway and the engine writes rarely, so a connection per thread
would buy nothing. Other processes (a CLI report) open their own ``Store``; WAL lets them
read while the engine writes (``busy_timeout`` 5 s for the rare write clash).

Schema (``app.engine.store_schema``): versioned by ``schema_migrations``; ``MIGRATIONS``
are applied on open. Times
are ISO 8601 UTC strings (``wall``/``*_at``) except ``alarms.time_s``, the engine clock in
seconds. JSON columns hold strict JSON (NaN/inf rejected; numpy values converted).

Size: one class for one database (over ~400 lines): its transactions span tables (a
point and its run, a calibration and its activation), so the queries stay together; the
schema and the record types are in app.engine.store_schema.
"""

from __future__ import annotations

import os
import sqlite3
import threading
from collections.abc import Callable, Generator, Iterable
from contextlib import contextmanager
from dataclasses import replace
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from app.engine import _json
from app.engine._checks import finite, identifier, text, whole
from app.engine.store_schema import (
    FROM_RUN,
    MIGRATIONS,
    RUN_STATUSES,
    Alarm,
    Calibration,
    Commissioning,
    DuplicatePoint,
    NotFound,
    Point,
    Result,
    Run,
    StoreError,
    record,
)
from control.text import Msg

__all__ = ["FROM_RUN", "MIGRATIONS", "RUN_STATUSES", "Alarm", "Calibration", "Commissioning",
           "DuplicatePoint", "NotFound", "Point", "Result", "Run", "Store", "StoreError"]

_SEED_MAX = 2**63 - 1
"""Largest value an SQLite INTEGER column holds."""


def _utc_now() -> datetime:
    return datetime.now(UTC)


def _opt_int(name: str, value: Any, maximum: int = _SEED_MAX) -> int | None:
    if value is None:
        return None
    whole(name, value)
    if value > maximum:
        raise ValueError(Msg("{name} must be <= {maximum} (SQLite INTEGER), got {value}",
                             name=name, maximum=maximum, value=value))
    return value


def _opt_text(name: str, value: Any) -> str | None:
    return None if value is None else text(name, value)


def _inserted_id(cur: sqlite3.Cursor) -> int:
    """The rowid of the row the INSERT on ``cur`` made (``lastrowid`` is None only
    before any INSERT)."""
    row_id = cur.lastrowid
    assert row_id is not None, "an INSERT sets lastrowid"
    return row_id


def _with_code(alarm: Alarm, code_json: str | None) -> Alarm:
    """``alarm`` with its message as the :class:`Msg` stored with it (kept as the stored
    text when there is none, or when it no longer formats: a template since changed)."""
    if code_json is None:
        return alarm
    try:
        message = Msg.from_payload(_json.loads(code_json))
    except (ValueError, KeyError, IndexError, TypeError, AttributeError):
        return alarm
    return replace(alarm, message=message)


_LAST_PEOPLE = {column: f"SELECT {column} FROM runs WHERE {column} IS NOT NULL AND "  # noqa: S608
                 f"{column} != '' ORDER BY started_at DESC, rowid DESC LIMIT 1"
                 for column in ("operator", "material")}


class Store:
    """The bench database at ``path`` (created with its schema if missing).

    ``utc_now``: returns the current aware UTC ``datetime``; used for every timestamp the
    caller does not pass (tests inject a fixed one). Usable as a context manager.
    """

    def __init__(self, path: str | os.PathLike[str], *,
                 utc_now: Callable[[], datetime] = _utc_now) -> None:
        self.path = Path(path)
        if not callable(utc_now):
            raise ValueError(Msg("utc_now must be callable, got {utc_now!r}", utc_now=utc_now))
        self._utc_now = utc_now
        self._lock = threading.RLock()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, timeout=5.0, isolation_level=None,
                                   check_same_thread=False)
        try:
            self._db.row_factory = sqlite3.Row
            mode = self._db.execute("PRAGMA journal_mode=WAL").fetchone()[0]
            if mode.lower() != "wal":
                raise StoreError(Msg("{path}: cannot enable WAL mode (got {mode!r}); is it on "
                                     "a network file system?",
                                     path=self.path, mode=mode))
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.execute("PRAGMA foreign_keys=ON")
            self._db.execute("PRAGMA busy_timeout=5000")
            self._migrate()
        except BaseException:
            self._db.close()
            raise

    # -- plumbing ------------------------------------------------------------------------

    @contextmanager
    def _tx(self) -> Generator[sqlite3.Connection, None, None]:
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    def _q(self, sql: str, params: Iterable[Any] = ()) -> list[sqlite3.Row]:
        with self._lock:
            return self._db.execute(sql, tuple(params)).fetchall()

    def _migrate(self) -> None:
        with self._tx() as db:
            db.execute("CREATE TABLE IF NOT EXISTS schema_migrations ("
                       "version INTEGER PRIMARY KEY, applied_at TEXT NOT NULL)")
            current = db.execute("SELECT MAX(version) FROM schema_migrations").fetchone()[0]
            current = current or 0
            latest = max(MIGRATIONS)
            if current > latest:
                raise StoreError(Msg("{path}: schema version {current} is newer than this "
                                     "fertibench supports ({latest}); upgrade fertibench",
                                     path=self.path, current=current, latest=latest))
            # The wall clock, not the injected one: when the file's schema changed is
            # not a time of the bench's records (and a test's fixed clock then does not
            # shift with the number of migrations).
            applied_at = _utc_now().isoformat(timespec="milliseconds")
            for version in range(current + 1, latest + 1):
                for statement in MIGRATIONS[version]:
                    db.execute(statement)
                db.execute("INSERT INTO schema_migrations VALUES (?, ?)",
                           (version, applied_at))

    def _stamp(self, name: str, value: str | datetime | None) -> str:
        """ISO UTC text for ``value`` (``None`` -> now)."""
        if value is None:
            value = self._utc_now()
        if isinstance(value, str):
            try:
                value = datetime.fromisoformat(value)
            except ValueError:
                raise ValueError(Msg("{name} must be an ISO 8601 UTC time, got {value!r}",
                                     name=name, value=value)) from None
        if not isinstance(value, datetime) or value.utcoffset() != timedelta(0):
            raise ValueError(Msg("{name} must be an ISO 8601 UTC time, got {value!r}",
                                 name=name, value=value))
        return value.isoformat(timespec="milliseconds")

    def _provenance(self, run_id: str | None, config_hash: Any, calibration_version: Any,
                    seed: Any) -> tuple[str | None, int | None, int | None]:
        run = self.run(run_id) if run_id is not None else None
        pick = [(v if v is not FROM_RUN else (getattr(run, n) if run else None))
                for n, v in (("config_hash", config_hash),
                             ("calibration_version", calibration_version), ("seed", seed))]
        return (_opt_text("config_hash", pick[0]), _opt_int("calibration_version", pick[1]),
                _opt_int("seed", pick[2]))

    @property
    def schema_version(self) -> int:
        """Highest applied migration."""
        return self._q("SELECT MAX(version) FROM schema_migrations")[0][0]

    def close(self) -> None:
        """Close the connection (idempotent)."""
        with self._lock:
            self._db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- runs ----------------------------------------------------------------------------

    def create_run(self, run_id: str, kind: str, *, rig: str, config_hash: str,
                   calibration_version: int | None = None, seed: int | None = None,
                   operator: str | None = None, material: str | None = None,
                   meta: dict[str, Any] | None = None, log_path: str | os.PathLike | None = None,
                   started_at: str | datetime | None = None) -> Run:
        """Insert a run with status ``running``; ``StoreError`` if ``run_id`` exists."""
        row = (identifier("run_id", run_id, 128), identifier("kind", kind), identifier("rig", rig),
               self._stamp("started_at", started_at), text("config_hash", config_hash),
               _opt_int("calibration_version", calibration_version), _opt_int("seed", seed),
               _opt_text("operator", operator), _opt_text("material", material),
               _json.dumps({} if meta is None else meta, "meta"),
               None if log_path is None else os.fspath(log_path))
        try:
            self._q("INSERT INTO runs (id, kind, rig, started_at, status, config_hash, "
                    "calibration_version, seed, operator, material, meta_json, log_path) "
                    "VALUES (?, ?, ?, ?, 'running', ?, ?, ?, ?, ?, ?, ?)", row)
        except sqlite3.IntegrityError:
            raise StoreError(Msg("a run with id {run_id!r} already exists", run_id=run_id)) from None
        return self.run(run_id)

    def end_run(self, run_id: str, status: str, ended_at: str | datetime | None = None) -> Run:
        """Close a running run with a final ``status`` (not ``running``)."""
        if status not in RUN_STATUSES[1:]:
            raise ValueError(Msg("status must be one of {statuses}, got {status!r}",
                                 statuses=RUN_STATUSES[1:], status=status))
        with self._tx() as db:
            run = self.run(run_id)
            if run.status != "running":
                raise StoreError(Msg("run {run_id!r} already ended with status {status!r}",
                                     run_id=run_id, status=run.status))
            db.execute("UPDATE runs SET status = ?, ended_at = ? WHERE id = ?",
                       (status, self._stamp("ended_at", ended_at), run_id))
        return self.run(run_id)

    def reopen_run(self, run_id: str) -> Run:
        """Set an ended run back to ``running`` (a procedure resumed after an abort or a
        restart); its points stay, ``ended_at`` is cleared."""
        with self._tx() as db:
            run = self.run(run_id)
            if run.status == "running":
                raise StoreError(Msg("run {run_id!r} is still running", run_id=run_id))
            db.execute("UPDATE runs SET status = 'running', ended_at = NULL WHERE id = ?",
                       (run_id,))
        return self.run(run_id)

    def run(self, run_id: str) -> Run:
        """The run ``run_id``; ``NotFound`` if there is none."""
        rows = self._q("SELECT * FROM runs WHERE id = ?", (run_id,))
        if not rows:
            raise NotFound(Msg("no run with id {run_id!r}", run_id=run_id))
        return record(Run, rows[0])

    def runs(self, limit: int = 50) -> list[Run]:
        """The ``limit`` most recently started runs, newest first."""
        rows = self._q("SELECT * FROM runs ORDER BY started_at DESC, rowid DESC LIMIT ?",
                       (whole("limit", limit, minimum=1),))
        return [record(Run, r) for r in rows]

    # -- procedure points and results ----------------------------------------------------

    def add_point(self, run_id: str, procedure: str, point_key: str, repetition: int,
                  data: Any, *, replace: bool = False, created_at: str | datetime | None = None,
                  config_hash: Any = FROM_RUN, calibration_version: Any = FROM_RUN,
                  seed: Any = FROM_RUN) -> Point:
        """Store and commit one completed measurement; returns it as stored.

        Provenance defaults to the run's. A second point with the same
        ``(run_id, point_key, repetition)`` raises ``DuplicatePoint`` unless ``replace``.
        """
        prov = self._provenance(run_id, config_hash, calibration_version, seed)
        values = (run_id, identifier("procedure", procedure), text("point_key", point_key),
                  whole("repetition", repetition), _json.dumps(data, "data"),
                  self._stamp("created_at", created_at), *prov)
        upsert = (" ON CONFLICT (run_id, point_key, repetition) DO UPDATE SET "
                  "procedure = excluded.procedure, data_json = excluded.data_json, "
                  "created_at = excluded.created_at, config_hash = excluded.config_hash, "
                  "calibration_version = excluded.calibration_version, seed = excluded.seed"
                  if replace else "")
        try:
            self._q("INSERT INTO procedure_points (run_id, procedure, point_key, repetition, "
                    "data_json, created_at, config_hash, calibration_version, seed) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)" + upsert, values)
        except sqlite3.IntegrityError:
            raise DuplicatePoint(Msg("run {run_id!r} already has point {point_key!r} "
                                     "repetition {repetition}",
                                     run_id=run_id, point_key=point_key, repetition=repetition)) from None
        rows = self._q("SELECT * FROM procedure_points WHERE run_id = ? AND point_key = ? "
                       "AND repetition = ?", (run_id, point_key, repetition))
        return record(Point, rows[0])

    def points(self, run_id: str, procedure: str | None = None) -> list[Point]:
        """The run's points in the order they were first stored."""
        sql, params = "SELECT * FROM procedure_points WHERE run_id = ?", [run_id]
        if procedure is not None:
            sql, params = sql + " AND procedure = ?", [run_id, procedure]
        return [record(Point, r) for r in self._q(sql + " ORDER BY id", params)]

    def missing_points(self, run_id: str,
                       expected_keys: Iterable[str | tuple[str, int]]) -> list[Any]:
        """The expected points not yet stored, in the given order (for resuming).

        An item ``(point_key, repetition)`` is missing unless exactly that point exists;
        a bare ``point_key`` is missing unless some repetition of it exists.
        """
        stored = {(r["point_key"], r["repetition"]) for r in self._q(
            "SELECT point_key, repetition FROM procedure_points WHERE run_id = ?", (run_id,))}
        stored_keys = {key for key, _ in stored}
        missing, seen = [], set()
        for item in expected_keys:
            if isinstance(item, str):
                absent = item not in stored_keys
            elif (isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str)
                  and isinstance(item[1], int) and not isinstance(item[1], bool)):
                absent = item not in stored
            else:
                raise ValueError(Msg("expected_keys items must be point_key strings or "
                                     "(point_key, repetition) pairs, got {item!r}",
                                     item=item))
            if absent and item not in seen:
                missing.append(item)
                seen.add(item)
        return missing

    def set_result(self, run_id: str, summary: Any, passed: bool,
                   created_at: str | datetime | None = None) -> Result:
        """Store (or replace) the run's summary and verdict."""
        if not isinstance(passed, bool):
            raise ValueError(Msg("passed must be True or False, got {passed!r}", passed=passed))
        self.run(run_id)
        self._q("INSERT OR REPLACE INTO procedure_results VALUES (?, ?, ?, ?)",
                (run_id, _json.dumps(summary, "summary"), int(passed),
                 self._stamp("created_at", created_at)))
        result = self.result(run_id)
        assert result is not None
        return result

    def last_people(self) -> dict[str, str]:
        """The operator and the material of the newest run that recorded each (missing
        keys: none did)."""
        out = {}
        for column, sql in _LAST_PEOPLE.items():
            rows = self._q(sql)
            if rows:
                out[column] = rows[0][0]
        return out

    def result(self, run_id: str) -> Result | None:
        """The run's result, or ``None`` if none was set."""
        rows = self._q("SELECT * FROM procedure_results WHERE run_id = ?", (run_id,))
        if not rows:
            return None
        return record(Result, rows[0])

    # -- calibrations --------------------------------------------------------------------

    def save_calibration(self, kind: str, coefficients: Any, data: Any, *,
                         r2: float | None = None, note: str = "",
                         override_reason: str | None = None, activate: bool = False,
                         created_at: str | datetime | None = None) -> int:
        """Store a calibration (``kind`` e.g. ``speed``, ``discharge``); returns its version.
        With ``activate`` it becomes the active one of its kind in the same transaction."""
        if r2 is not None and finite("r2", r2) > 1.0:
            raise ValueError(Msg("r2 must be <= 1, got {r2:g}", r2=r2))
        values = (self._stamp("created_at", created_at), identifier("kind", kind),
                  _json.dumps(coefficients, "coefficients"), _json.dumps(data, "data"),
                  None if r2 is None else float(r2), text("note", note, allow_empty=True),
                  _opt_text("override_reason", override_reason), int(bool(activate)))
        with self._tx() as db:
            if activate:
                db.execute("UPDATE calibrations SET active = 0 WHERE kind = ? AND active = 1",
                           (kind,))
            cur = db.execute("INSERT INTO calibrations (created_at, kind, coefficients_json, "
                             "data_json, r2, note, override_reason, active) "
                             "VALUES (?, ?, ?, ?, ?, ?, ?, ?)", values)
            return _inserted_id(cur)

    def activate_calibration(self, version: int, *,
                             override_reason: str | None = None) -> Calibration:
        """Make ``version`` the active calibration of its kind (deactivating the previous
        one atomically); ``override_reason``, if given, is recorded on it."""
        reason = _opt_text("override_reason", override_reason)
        with self._tx() as db:
            cal = self.calibration(version)
            db.execute("UPDATE calibrations SET active = 0 WHERE kind = ? AND active = 1",
                       (cal.kind,))
            db.execute("UPDATE calibrations SET active = 1, "
                       "override_reason = COALESCE(?, override_reason) WHERE version = ?",
                       (reason, version))
        return self.calibration(version)

    def calibration(self, version: int) -> Calibration:
        """Calibration ``version``; ``NotFound`` if there is none."""
        rows = self._q("SELECT * FROM calibrations WHERE version = ?",
                       (whole("version", version, minimum=1),))
        if not rows:
            raise NotFound(Msg("no calibration with version {version}", version=version))
        return record(Calibration, rows[0])

    def active_calibration(self, kind: str) -> Calibration | None:
        """The active calibration of ``kind``, or ``None`` if none is active."""
        rows = self._q("SELECT * FROM calibrations WHERE kind = ? AND active = 1", (kind,))
        return record(Calibration, rows[0]) if rows else None

    def calibrations(self, kind: str | None = None) -> list[Calibration]:
        """All calibrations (of ``kind`` if given), newest version first."""
        if kind is None:
            rows = self._q("SELECT * FROM calibrations ORDER BY version DESC")
        else:
            rows = self._q("SELECT * FROM calibrations WHERE kind = ? ORDER BY version DESC",
                           (kind,))
        return [record(Calibration, r) for r in rows]

    # -- alarms --------------------------------------------------------------------------

    def add_alarm(self, run_id: str | None, time_s: float, code: str, message: str, *,
                  wall_time: str | datetime | None = None, config_hash: Any = FROM_RUN,
                  calibration_version: Any = FROM_RUN, seed: Any = FROM_RUN) -> Alarm:
        """Store an alarm (``run_id`` ``None`` for one raised outside a run); a
        :class:`Msg` ``message`` is stored with its code (:class:`Alarm`)."""
        prov = self._provenance(run_id, config_hash, calibration_version, seed)
        coded = _json.payload(message) if isinstance(message, Msg) else None
        code_json = None if coded is None else _json.dumps(coded, "message")
        with self._tx() as db:
            cur = db.execute(
                "INSERT INTO alarms (run_id, time_s, wall_time, code, message, "
                "message_code_json, config_hash, calibration_version, seed) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (run_id, finite("time_s", time_s), self._stamp("wall_time", wall_time),
                 identifier("code", code), text("message", message), code_json, *prov))
            cur_id = _inserted_id(cur)
        return self._alarms("WHERE id = ?", (cur_id,))[0]

    def ack_alarm(self, alarm_id: int, ack_time: str | datetime | None = None) -> bool:
        """Acknowledge an alarm; True if it was unacknowledged until now."""
        stamp = self._stamp("ack_time", ack_time)
        with self._tx() as db:
            if not self._alarms("WHERE id = ?", (whole("alarm_id", alarm_id),)):
                raise NotFound(Msg("no alarm with id {alarm_id}", alarm_id=alarm_id))
            cur = db.execute("UPDATE alarms SET acknowledged = 1, ack_time = ? "
                             "WHERE id = ? AND acknowledged = 0", (stamp, alarm_id))
            return cur.rowcount == 1

    def alarms(self, run_id: str | None = None, *,
               unacknowledged_only: bool = False) -> list[Alarm]:
        """Alarms of ``run_id`` (all alarms if ``None``), oldest first."""
        where, params = [], []
        if run_id is not None:
            where, params = ["run_id = ?"], [run_id]
        if unacknowledged_only:
            where.append("acknowledged = 0")
        return self._alarms(("WHERE " + " AND ".join(where)) if where else "", params)

    def _alarms(self, where: str, params: Iterable[Any]) -> list[Alarm]:
        rows = self._q(f"SELECT * FROM alarms {where} ORDER BY id", params)
        return [_with_code(record(Alarm, r), r["message_code_json"]) for r in rows]

    # -- commissioning -------------------------------------------------------------------

    def add_commissioning(self, bench: str, devices_hash: str, state: str, *,
                          run_id: str | None = None, reason: str | None = None,
                          operator: str | None = None, summary: Any = None,
                          created_at: str | datetime | None = None) -> Commissioning:
        """Record a commissioning verdict (``passed``/``failed`` of run ``run_id``) or an
        ``overridden`` one (``reason`` required) for ``devices_hash`` of ``bench``."""
        if state not in ("passed", "failed", "overridden"):
            raise ValueError(Msg("state must be passed, failed or overridden, got {state!r}",
                                 state=state))
        if state == "overridden" and not (reason and reason.strip()):
            raise ValueError(Msg("reason must say why commissioning is overridden"))
        if run_id is not None:
            self.run(run_id)
        with self._tx() as db:
            cur = db.execute(
                "INSERT INTO commissioning (created_at, bench, devices_hash, state, run_id, "
                "reason, operator, summary_json) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (self._stamp("created_at", created_at), identifier("bench", bench),
                 identifier("devices_hash", devices_hash), state, run_id,
                 _opt_text("reason", reason), _opt_text("operator", operator),
                 _json.dumps(summary or {}, "summary")))
            row_id = _inserted_id(cur)
        rows = self._q("SELECT * FROM commissioning WHERE id = ?", (row_id,))
        return record(Commissioning, rows[0])

    def commissioning(self, bench: str, devices_hash: str | None = None
                      ) -> list[Commissioning]:
        """Commissioning records of ``bench`` (of one ``devices_hash``), newest first."""
        where, params = "WHERE bench = ?", [bench]
        if devices_hash is not None:
            where, params = where + " AND devices_hash = ?", [bench, devices_hash]
        rows = self._q(f"SELECT * FROM commissioning {where} ORDER BY id DESC", params)
        return [record(Commissioning, r) for r in rows]
