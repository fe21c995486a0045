"""Schema, record types and errors of the bench database (see ``app.engine.store``).

``MIGRATIONS`` maps each schema version to the statements that bring the previous version
to it; ``Store`` applies the missing ones on open and records them in
``schema_migrations``. Record types are frozen dataclasses with JSON columns decoded.
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass, fields
from typing import Any, TypeVar

from app.engine import _json

__all__ = ["FROM_RUN", "MIGRATIONS", "OUTBOX_TABLES", "RUN_STATUSES", "Alarm", "Calibration",
           "Commissioning", "DuplicatePoint", "NotFound", "Point", "Result", "Run", "StoreError", "record"]

RUN_STATUSES = ("running", "completed", "aborted", "failed", "interrupted")

OUTBOX_TABLES = {"runs": "id", "calibrations": "version", "procedure_points": "id",
                 "procedure_results": "run_id", "alarms": "id", "commissioning": "id"}
"""The replicated tables and their key column, parents first (a run before its points)."""

_NOW = "strftime('%Y-%m-%dT%H:%M:%f+00:00', 'now')"
"""SQLite's current UTC time as ISO 8601 with milliseconds (the outbox's queue time)."""

_REQUEUE = ("DELETE FROM outbox WHERE tbl = '{table}' AND row_key = CAST(NEW.{key} AS TEXT); "
            "INSERT INTO outbox (tbl, row_key, queued_at) VALUES ('{table}', "
            "CAST(NEW.{key} AS TEXT), " + _NOW + ");")
"""A trigger's body: the row's entry replaced by one with a new ``seq``. A delete and an
insert, not ``INSERT OR REPLACE``: inside a trigger the outer statement's conflict policy
wins (an upsert's ``ON CONFLICT`` would turn the replace into an error). The key cast to
text: compared with an integer, the text column would be converted row by row and its
index not used (a full scan per write, slow with a long outage's backlog)."""

MIGRATIONS: dict[int, list[str]] = {
    1: [
        """CREATE TABLE runs (
            id TEXT PRIMARY KEY, kind TEXT NOT NULL, rig TEXT NOT NULL,
            started_at TEXT NOT NULL, ended_at TEXT,
            status TEXT NOT NULL CHECK (status IN ('running', 'completed', 'aborted',
                                                   'failed', 'interrupted')),
            config_hash TEXT NOT NULL, calibration_version INTEGER, seed INTEGER,
            operator TEXT, material TEXT, meta_json TEXT NOT NULL, log_path TEXT)""",
        """CREATE TABLE calibrations (
            version INTEGER PRIMARY KEY AUTOINCREMENT, created_at TEXT NOT NULL,
            kind TEXT NOT NULL, coefficients_json TEXT NOT NULL, data_json TEXT NOT NULL,
            r2 REAL, note TEXT NOT NULL, override_reason TEXT,
            active INTEGER NOT NULL DEFAULT 0 CHECK (active IN (0, 1)))""",
        # At most one active calibration per kind, enforced by the database itself.
        "CREATE UNIQUE INDEX calibrations_one_active ON calibrations(kind) WHERE active = 1",
        """CREATE TABLE procedure_points (
            id INTEGER PRIMARY KEY AUTOINCREMENT, run_id TEXT NOT NULL REFERENCES runs(id),
            procedure TEXT NOT NULL, point_key TEXT NOT NULL, repetition INTEGER NOT NULL,
            data_json TEXT NOT NULL, created_at TEXT NOT NULL, config_hash TEXT,
            calibration_version INTEGER, seed INTEGER,
            UNIQUE (run_id, point_key, repetition))""",
        """CREATE TABLE procedure_results (
            run_id TEXT PRIMARY KEY REFERENCES runs(id), summary_json TEXT NOT NULL,
            passed INTEGER NOT NULL CHECK (passed IN (0, 1)), created_at TEXT NOT NULL)""",
        """CREATE TABLE alarms (
            id INTEGER PRIMARY KEY AUTOINCREMENT, run_id TEXT REFERENCES runs(id),
            time_s REAL NOT NULL, wall_time TEXT NOT NULL, code TEXT NOT NULL,
            message TEXT NOT NULL, acknowledged INTEGER NOT NULL DEFAULT 0, ack_time TEXT,
            config_hash TEXT, calibration_version INTEGER, seed INTEGER)""",
        "CREATE INDEX alarms_by_run ON alarms(run_id)",
    ],
    2: [
        # One row per commissioning verdict or override (app.engine.commissioning): the
        # newest row for (bench, devices_hash) says whether this device set may run.
        """CREATE TABLE commissioning (
            id INTEGER PRIMARY KEY AUTOINCREMENT, created_at TEXT NOT NULL,
            bench TEXT NOT NULL, devices_hash TEXT NOT NULL,
            state TEXT NOT NULL CHECK (state IN ('passed', 'failed', 'overridden')),
            run_id TEXT REFERENCES runs(id), reason TEXT, operator TEXT,
            summary_json TEXT NOT NULL)""",
        "CREATE INDEX commissioning_by_devices ON commissioning(bench, devices_hash)",
    ],
    3: [
        # An alarm's message with its code (control.text.Msg payload, JSON; NULL for the
        # rows of older versions and texts without a code): a report re-rendered in
        # another language renders it there. ``message`` keeps the English text.
        "ALTER TABLE alarms ADD COLUMN message_code_json TEXT",
    ],
    4: [
        # The lab outbox (app.lab): every committed change of a replicated table queues
        # its row's key here in the same transaction (the triggers below), whoever writes
        # it. One entry per row: a later change replaces it with a higher ``seq``, so a
        # shipper that read an older state deletes only the ``seq`` it shipped and the
        # newer state stays queued. ``rejected`` holds the lab server's refusal of a row
        # it can never take (kept, shown in ``lab sync --status``; never dropped).
        """CREATE TABLE outbox (
            seq INTEGER PRIMARY KEY AUTOINCREMENT, tbl TEXT NOT NULL, row_key TEXT NOT NULL,
            queued_at TEXT NOT NULL, rejected TEXT, UNIQUE (tbl, row_key))""",
        # This database's identity in a lab: made once, never changed (a copy of the
        # data directory is the same bench's history).
        """CREATE TABLE bench_identity (
            one INTEGER PRIMARY KEY CHECK (one = 1), bench_id TEXT NOT NULL,
            created_at TEXT NOT NULL)""",
        # 128 random bits as 32 hex digits
        f"INSERT INTO bench_identity VALUES (1, lower(hex(randomblob(16))), {_NOW})",
        # The shipper's last outcome, for `status` and `lab sync --status` without an
        # engine; ``lab`` names the lab it is of (host:port/db).
        """CREATE TABLE lab_sync_state (
            one INTEGER PRIMARY KEY CHECK (one = 1), lab TEXT, last_attempt_at TEXT,
            last_sync_at TEXT, last_error TEXT, failing_since TEXT,
            shipped_total INTEGER NOT NULL DEFAULT 0)""",
        "INSERT INTO lab_sync_state (one) VALUES (1)",
        *(statement for table, key in OUTBOX_TABLES.items() for statement in (
            *(f"CREATE TRIGGER outbox_{table}_{event.lower()} AFTER {event} ON {table} "
              f"BEGIN {_REQUEUE.format(table=table, key=key)} END"
              for event in ("INSERT", "UPDATE")),
            # The history written before this version is queued too: a bench that joins
            # a lab ships all of it.
            f"INSERT INTO outbox (tbl, row_key, queued_at) "
            f"SELECT '{table}', {key}, {_NOW} FROM {table} ORDER BY rowid")),
    ],
}
"""Schema version -> statements bringing the previous version to it."""


class StoreError(Exception):
    """A store operation that cannot be done (unknown id, duplicate, newer schema)."""


class NotFound(StoreError, LookupError):
    """No row with the given id/version."""


class DuplicatePoint(StoreError):
    """A point with the same (run_id, point_key, repetition) is already stored."""


class _FromRun:
    def __repr__(self) -> str:
        return "FROM_RUN"


FROM_RUN: Any = _FromRun()
"""Default for provenance fields: copy config_hash/calibration_version/seed from the run."""


@dataclass(frozen=True, slots=True)
class Run:
    """One run (a procedure, a free test, a tuning session). Times ISO UTC."""

    id: str
    kind: str
    rig: str
    started_at: str
    ended_at: str | None
    status: str
    config_hash: str
    calibration_version: int | None
    seed: int | None
    operator: str | None
    material: str | None
    meta: dict[str, Any]
    log_path: str | None


@dataclass(frozen=True, slots=True)
class Calibration:
    """A stored calibration; ``version`` increases with every save."""

    version: int
    created_at: str
    kind: str
    coefficients: Any
    data: Any
    r2: float | None
    note: str
    override_reason: str | None
    active: bool


@dataclass(frozen=True, slots=True)
class Point:
    """One completed measurement of a procedure (``repetition`` counts from 0 or 1, the
    procedure's choice)."""

    id: int
    run_id: str
    procedure: str
    point_key: str
    repetition: int
    data: Any
    created_at: str
    config_hash: str | None
    calibration_version: int | None
    seed: int | None


@dataclass(frozen=True, slots=True)
class Result:
    """A procedure's summary and pass/fail verdict."""

    run_id: str
    summary: Any
    passed: bool
    created_at: str


@dataclass(frozen=True, slots=True)
class Alarm:
    """An alarm raised at engine time ``time_s`` (seconds) / ``wall_time`` (ISO UTC);
    ``message`` is a :class:`control.text.Msg` when it was stored with its code (render
    it with ``app.i18n.render``), else the text as stored."""

    id: int
    run_id: str | None
    time_s: float
    wall_time: str
    code: str
    message: str
    acknowledged: bool
    ack_time: str | None
    config_hash: str | None
    calibration_version: int | None
    seed: int | None


@dataclass(frozen=True, slots=True)
class Commissioning:
    """A commissioning verdict (``passed``/``failed``, from run ``run_id``) or an override
    with its ``reason``, for the device configuration ``devices_hash`` of ``bench``."""

    id: int
    created_at: str
    bench: str
    devices_hash: str
    state: str
    run_id: str | None
    reason: str | None
    operator: str | None
    summary: Any


R = TypeVar("R", Run, Calibration, Point, Result, Alarm, Commissioning)


def record(cls: type[R], row: sqlite3.Row) -> R:
    """Build a record from a row: field ``x`` comes from column ``x``, or is decoded from
    JSON column ``x_json``; ``bool`` fields convert SQLite's 0/1."""
    keys = set(row.keys())
    values: dict[str, Any] = {}
    for f in fields(cls):
        value = row[f.name] if f.name in keys else _json.loads(row[f.name + "_json"])
        values[f.name] = bool(value) if f.type == "bool" else value
    return cls(**values)
