"""The lab database's schema (PostgreSQL) and its migrations.

Every table of a bench's store that a lab keeps (``app.engine.store_schema.OUTBOX_TABLES``)
has a lab twin keyed by ``(bench_id, <the bench's key>)``: the bench's own ids stay what
they are (run ids, calibration versions, point ids), and the bench id makes them unique
across benches. A shipped row is upserted on that key, so shipping it twice changes
nothing (at-least-once delivery, no duplicates). Each row also carries ``queued_at`` (when
the bench queued its latest state) and ``synced_at`` (when the lab committed it): their
difference is the sync lag.

Times are ``timestamptz`` (the bench's ISO UTC text), JSON columns ``jsonb``. A run's
``calibration_versions`` (speed, discharge) and ``schedule_version`` are columns, taken
from its meta, so "every result measured with calibration 7" is a plain query (joined on
``calibrations (bench_id, version)``). No foreign key on those versions: a run may name a
version whose row the lab has not received yet, and a constraint would stall the bench's
queue on it; the points, results and alarms of a run do reference it (the shipper sends
the run with them).

``MIGRATIONS`` maps each version to its statements; :func:`migrate` applies the missing
ones in one transaction under an advisory lock (two benches connecting to an empty lab at
once), and refuses a database whose schema is newer than this code (``LabSchemaTooNew``):
an old bench never writes into a layout it does not know.
"""

from __future__ import annotations

from typing import Any

from control.text import Msg

__all__ = ["LATEST", "MIGRATIONS", "LabSchemaTooNew", "TABLE_COLUMNS", "migrate"]

_ROW = "queued_at timestamptz NOT NULL, synced_at timestamptz NOT NULL DEFAULT now()"

MIGRATIONS: dict[int, list[str]] = {
    1: [
        """CREATE TABLE benches (
            bench_id text PRIMARY KEY, name text NOT NULL, host text NOT NULL,
            software_version text NOT NULL, store_schema integer NOT NULL,
            first_seen timestamptz NOT NULL DEFAULT now(),
            last_seen timestamptz NOT NULL DEFAULT now())""",
        f"""CREATE TABLE runs (
            bench_id text NOT NULL REFERENCES benches, id text NOT NULL, kind text NOT NULL,
            rig text NOT NULL, started_at timestamptz NOT NULL, ended_at timestamptz,
            status text NOT NULL, config_hash text NOT NULL, calibration_version integer,
            calibration_versions jsonb, schedule_version integer, seed bigint,
            operator text, material text, meta jsonb NOT NULL, log_path text, {_ROW},
            PRIMARY KEY (bench_id, id))""",
        "CREATE INDEX runs_by_start ON runs (started_at DESC)",
        "CREATE INDEX runs_by_calibration ON runs (bench_id, calibration_version)",
        f"""CREATE TABLE calibrations (
            bench_id text NOT NULL REFERENCES benches, version integer NOT NULL,
            created_at timestamptz NOT NULL, kind text NOT NULL, coefficients jsonb NOT NULL,
            data jsonb NOT NULL, r2 double precision, note text NOT NULL,
            override_reason text, active boolean NOT NULL, {_ROW},
            PRIMARY KEY (bench_id, version))""",
        f"""CREATE TABLE procedure_points (
            bench_id text NOT NULL, id bigint NOT NULL, run_id text NOT NULL,
            procedure text NOT NULL, point_key text NOT NULL, repetition integer NOT NULL,
            data jsonb NOT NULL, created_at timestamptz NOT NULL, config_hash text,
            calibration_version integer, seed bigint, {_ROW},
            PRIMARY KEY (bench_id, id), FOREIGN KEY (bench_id, run_id) REFERENCES runs)""",
        "CREATE INDEX points_by_run ON procedure_points (bench_id, run_id)",
        f"""CREATE TABLE procedure_results (
            bench_id text NOT NULL, run_id text NOT NULL, summary jsonb NOT NULL,
            passed boolean NOT NULL, created_at timestamptz NOT NULL, {_ROW},
            PRIMARY KEY (bench_id, run_id), FOREIGN KEY (bench_id, run_id) REFERENCES runs)""",
        f"""CREATE TABLE alarms (
            bench_id text NOT NULL, id bigint NOT NULL, run_id text,
            time_s double precision NOT NULL, wall_time timestamptz NOT NULL,
            code text NOT NULL, message text NOT NULL, acknowledged boolean NOT NULL,
            ack_time timestamptz, config_hash text, calibration_version integer,
            seed bigint, message_code jsonb, {_ROW},
            PRIMARY KEY (bench_id, id), FOREIGN KEY (bench_id, run_id) REFERENCES runs)""",
        f"""CREATE TABLE commissioning (
            bench_id text NOT NULL, id bigint NOT NULL, created_at timestamptz NOT NULL,
            bench text NOT NULL, devices_hash text NOT NULL, state text NOT NULL,
            run_id text, reason text, operator text, summary jsonb NOT NULL, {_ROW},
            PRIMARY KEY (bench_id, id), FOREIGN KEY (bench_id, run_id) REFERENCES runs)""",
        # Every result with what it refers to: the bench, the run, the calibration
        # versions it was measured with and the schedule version it ran (NULL where the
        # run used none, or the version's row has not arrived yet).
        """CREATE VIEW results_with_versions AS
            SELECT b.name AS bench, r.bench_id, r.id AS run_id, r.kind, r.rig,
                   r.started_at, r.ended_at, r.status, res.passed, res.summary,
                   r.calibration_version, r.calibration_versions, r.schedule_version,
                   cal.kind AS calibration_kind, cal.coefficients AS calibration,
                   sch.coefficients AS schedule, r.operator, r.material
            FROM procedure_results res
            JOIN runs r ON r.bench_id = res.bench_id AND r.id = res.run_id
            JOIN benches b ON b.bench_id = r.bench_id
            LEFT JOIN calibrations cal
                   ON cal.bench_id = r.bench_id AND cal.version = r.calibration_version
            LEFT JOIN calibrations sch
                   ON sch.bench_id = r.bench_id AND sch.version = r.schedule_version""",
    ],
}
"""Lab schema version -> the statements bringing the previous version to it."""

LATEST = max(MIGRATIONS)

TABLE_COLUMNS: dict[str, tuple[str, ...]] = {
    "runs": ("id", "kind", "rig", "started_at", "ended_at", "status", "config_hash",
             "calibration_version", "calibration_versions", "schedule_version", "seed",
             "operator", "material", "meta", "log_path"),
    "calibrations": ("version", "created_at", "kind", "coefficients", "data", "r2", "note",
                     "override_reason", "active"),
    "procedure_points": ("id", "run_id", "procedure", "point_key", "repetition", "data",
                         "created_at", "config_hash", "calibration_version", "seed"),
    "procedure_results": ("run_id", "summary", "passed", "created_at"),
    "alarms": ("id", "run_id", "time_s", "wall_time", "code", "message", "acknowledged",
               "ack_time", "config_hash", "calibration_version", "seed", "message_code"),
    "commissioning": ("id", "created_at", "bench", "devices_hash", "state", "run_id",
                      "reason", "operator", "summary"),
}
"""The lab columns of each replicated table besides ``bench_id``, ``queued_at`` and
``synced_at``, in the order the shipper sends them; the first is the bench's key."""

JSON_COLUMNS = frozenset({"calibration_versions", "meta", "coefficients", "data", "summary",
                          "message_code"})
"""Columns of type jsonb (sent as JSON text)."""


class LabSchemaTooNew(Exception):
    """The lab database's schema is newer than this fertibench knows."""


def migrate(conn: Any) -> int:
    """Bring the lab database on ``conn`` (a psycopg connection, in autocommit mode:
    ``app.lab.pg.connect``) to
    :data:`LATEST`; returns the version it was at. Raises ``LabSchemaTooNew`` (nothing
    written) if the database is ahead of this code."""
    with conn.transaction():
        # One migrator at a time across every bench; released at the end of the transaction.
        conn.execute("SELECT pg_advisory_xact_lock(hashtext('fertibench lab schema'))")
        conn.execute("CREATE TABLE IF NOT EXISTS lab_schema_migrations ("
                     "version integer PRIMARY KEY, applied_at timestamptz NOT NULL "
                     "DEFAULT now(), software_version text NOT NULL)")
        current = conn.execute("SELECT max(version) FROM lab_schema_migrations"
                               ).fetchone()[0] or 0
        if current > LATEST:
            raise LabSchemaTooNew(Msg(
                "the lab database's schema is version {current}, newer than this fertibench "
                "knows ({latest}); upgrade fertibench on this bench (nothing was written)",
                current=current, latest=LATEST))
        from app import __version__

        for version in range(current + 1, LATEST + 1):
            for statement in MIGRATIONS[version]:
                conn.execute(statement)
            conn.execute("INSERT INTO lab_schema_migrations (version, software_version) "
                         "VALUES (%s, %s)", (version, __version__))
    return current
