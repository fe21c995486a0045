"""Shipping to a real PostgreSQL: row for row, idempotent, a refused row set aside, a
newer lab schema refused, two benches at once, the server killed mid-sync."""

from __future__ import annotations

import sqlite3
import threading
import time

import psycopg
import pytest

from app.engine.store import Store
from app.lab import pg
from app.lab.outbox import Outbox
from app.lab.schema import LATEST, LabSchemaTooNew, migrate
from app.lab.settings import LabSection
from app.lab.ship import _send, identity, prepare, ship_all
from app.lab.shipper import LabShipper
from app.lab.verify import verify
from tests.lab.pg_local import LocalPostgres, wait_for


def _fill(store: Store, run_id: str, points: int) -> None:
    store.create_run(run_id, "constant-speed", rig="granular", config_hash="c1",
                     calibration_version=None, meta={"calibration_versions": {"speed": 1},
                                                     "controller": {"schedule_version": 4}})
    for i in range(points):
        store.add_point(run_id, "constant-speed", f"cs:v{i}", 1,
                        {"weighed_g": 1000.0 + i, "theta_pct": 98.25, "note": "ü"})
    store.set_result(run_id, {"theta_mean_pct": 98.25}, True)
    store.add_alarm(run_id, 12.5, "OFF_RATE", "off rate")
    store.end_run(run_id, "completed")


def _bulk(path, run_id: str, points: int) -> None:
    """Many points in one transaction (the triggers queue each): a big backlog, fast."""
    db = sqlite3.connect(path, isolation_level=None)
    db.execute("BEGIN")
    db.execute("INSERT INTO runs (id, kind, rig, started_at, status, config_hash, meta_json) "
               "VALUES (?, 'free', 'granular', '2026-12-18T00:00:00.000+00:00', 'running', "
               "'c', '{}')", (run_id,))
    db.executemany("INSERT INTO procedure_points (run_id, procedure, point_key, repetition, "
                   "data_json, created_at) VALUES (?, 'free', ?, 0, '{\"i\": 1}', "
                   "'2026-12-18T00:00:01.000+00:00')",
                   [(run_id, f"k{i}") for i in range(points)])
    db.execute("COMMIT")
    db.close()


def _ship(store_path, url, name="b1", batch=500):
    lab = LabSection(database_url=url, batch_size=batch)
    with Outbox(store_path) as outbox, pg.connect(lab, name) as conn:
        bench = identity(outbox, name)
        prepare(conn, lab, bench)
        return ship_all(conn, lab, bench, outbox, batch)


def _verify(store_path, url):
    with psycopg.connect(url) as conn:
        return verify(store_path, conn)


def test_a_store_arrives_row_for_row_and_twice_changes_nothing(tmp_path, lab_url):
    with Store(tmp_path / "s.sqlite") as store:
        _fill(store, "R1", 25)
        store.save_calibration("speed", {"slope": 11.4}, {"points": [1, 2]}, r2=0.999,
                               activate=True)
        store.add_commissioning("b1", "abc123", "passed", run_id="R1")
    report = _ship(tmp_path / "s.sqlite", lab_url, batch=7)
    assert (report.shipped, report.rejected, report.batches) == (30, 0, 5)
    result = _verify(tmp_path / "s.sqlite", lab_url)
    assert result.ok and result.totals()["rows"] == 30, result.as_dict()
    # the engine killed after the lab's commit, before the outbox forgot: sent again
    lab = LabSection(database_url=lab_url)
    with Outbox(tmp_path / "s.sqlite") as outbox, pg.connect(lab) as conn:
        outbox._db.execute("INSERT INTO outbox (tbl, row_key, queued_at) SELECT "
                           "'procedure_points', id, '2026-12-18T00:00:00.000+00:00' "
                           "FROM procedure_points")
        bench = identity(outbox, "b1")
        _send(conn, bench, outbox.read(1000))  # committed in the lab, not acknowledged
        assert ship_all(conn, lab, bench, outbox, 1000).shipped == 25
    result = _verify(tmp_path / "s.sqlite", lab_url)
    assert result.ok and result.totals()["duplicated"] == 0
    with psycopg.connect(lab_url) as conn:
        assert conn.execute("SELECT count(*) FROM procedure_points").fetchone()[0] == 25
        run = conn.execute("SELECT status, schedule_version, calibration_versions, "
                           "synced_at >= queued_at FROM runs").fetchone()
        assert run == ("completed", 4, {"speed": 1}, True)
        bench_row = conn.execute("SELECT name, software_version, store_schema FROM benches"
                                 ).fetchone()
        assert bench_row[0] == "b1" and bench_row[2] == 4


def test_a_row_the_lab_refuses_is_set_aside_and_the_rest_ships(tmp_path, lab_url):
    path = tmp_path / "s.sqlite"
    with Store(path) as store:
        _fill(store, "R1", 3)
    db = sqlite3.connect(path, isolation_level=None)  # jsonb has no \u0000: PostgreSQL refuses
    db.execute("INSERT INTO procedure_points (run_id, procedure, point_key, repetition, "
               "data_json, created_at) VALUES ('R1', 'x', 'bad', 0, '{\"t\": \"a\\u0000b\"}', "
               "'2026-12-18T00:00:00.000+00:00')")
    db.close()
    report = _ship(path, lab_url)
    assert (report.shipped, report.rejected) == (6, 1)
    with Outbox(path) as outbox:
        assert outbox.state().backlog == 0 and outbox.state().rejected == 1
        assert "refused a record" in outbox.rejected_entries()[0]["rejected"]
    result = _verify(path, lab_url)
    assert result.totals()["lost"] == 1 and result.totals()["mismatched"] == 0


def test_a_lab_schema_newer_than_ours_is_refused_and_nothing_written(tmp_path, lab_url):
    with psycopg.connect(lab_url) as conn:
        migrate(conn)
        conn.execute("INSERT INTO lab_schema_migrations (version, software_version) "
                     "VALUES (%s, '9.9')", (LATEST + 1,))
        conn.commit()
        with pytest.raises(LabSchemaTooNew, match=f"version {LATEST + 1}, newer than this "
                                                  f"fertibench knows \\({LATEST}\\)"):
            migrate(conn)
    with Store(tmp_path / "s.sqlite") as store:
        _fill(store, "R1", 2)
    lab = LabSection(database_url=lab_url, sync_interval_s=0.1, retry_max_s=1.0)
    shipper = LabShipper(lab, tmp_path / "s.sqlite", "b1").start()
    try:
        wait_for(lambda: shipper.status()["state"] == "refused", 10, "the refusal")
        assert "upgrade fertibench" in shipper.status()["last_error"]
        assert shipper.status()["backlog"] == 5
    finally:
        shipper.close()
    with psycopg.connect(lab_url) as conn:
        assert conn.execute("SELECT count(*) FROM benches").fetchone()[0] == 0
        assert conn.execute("SELECT count(*) FROM runs").fetchone()[0] == 0


def test_two_benches_writing_at_once_into_a_new_lab(tmp_path, lab_url):
    lab = LabSection(database_url=lab_url, sync_interval_s=0.1, batch_size=20)
    paths = [tmp_path / f"b{i}.sqlite" for i in (1, 2)]
    stores = [Store(p) for p in paths]
    # both shippers meet an empty lab: the migration runs once, under its lock
    shippers = [LabShipper(lab, p, f"b{i}").start() for i, p in enumerate(paths, 1)]
    try:
        writers = [threading.Thread(target=_fill, args=(s, f"R{i}", 120))
                   for i, s in enumerate(stores, 1)]
        for w in writers:
            w.start()
        for w in writers:
            w.join()
        for sh in shippers:
            wait_for(lambda sh=sh: sh.status()["state"] == "synced"
                     and sh.status()["backlog"] == 0, 30, "both benches synced")
    finally:
        for sh in shippers:
            sh.close()
        for s in stores:
            s.close()
    for p in paths:
        result = _verify(p, lab_url)
        assert result.ok and result.totals()["rows"] == 1 + 120 + 1 + 1, result.as_dict()
    with psycopg.connect(lab_url) as conn:
        assert conn.execute("SELECT count(*) FROM lab_schema_migrations").fetchone()[0] == LATEST
        assert conn.execute("SELECT count(*), count(DISTINCT bench_id) FROM runs"
                            ).fetchone() == (2, 2)


def test_the_server_killed_mid_sync_and_restarted_loses_and_duplicates_nothing(tmp_path):
    server = LocalPostgres().start()
    try:
        url = server.create_database("lab")
        path = tmp_path / "s.sqlite"
        Store(path).close()
        _bulk(path, "BIG", 20000)
        lab = LabSection(database_url=url, sync_interval_s=0.1, batch_size=50,
                         retry_max_s=1.0, connect_timeout_s=2.0)
        shipper = LabShipper(lab, path, "b1").start()
        try:
            wait_for(lambda: shipper.status()["shipped_total"] > 0, 30, "the first batches",
                     poll_s=0.001)
            server.kill()  # mid-sync: batches were in flight
            with Outbox(path) as outbox:
                left = outbox.state().backlog
            assert left > 10_000  # most of it still to go
            with Store(path) as store:  # the bench goes on recording meanwhile
                _fill(store, "DURING", 5)
            wait_for(lambda: shipper.status()["state"] == "unreachable", 30, "unreachable")
            down = shipper.status()
            assert down["backlog"] > 0 and down["failing_since"] is not None
            assert "unreachable" in down["last_error"]
            server.start()
            wait_for(lambda: shipper.status()["state"] == "synced", 60, "synced again")
        finally:
            shipper.close()
        result = _verify(path, url)
        assert result.ok, result.as_dict()
        assert result.totals() == {"rows": 20001 + 8, "lost": 0, "mismatched": 0, "extra": 0,
                                   "duplicated": 0}
    finally:
        server.destroy()


def test_no_server_is_unreachable_with_the_lab_named_and_no_password(tmp_path):
    lab = LabSection(database_url="postgresql://fb@/lab?host=/nonexistent&port=5999",
                     connect_timeout_s=1.0)
    with pytest.raises(pg.LabUnavailable, match="/nonexistent:5999/lab is unreachable"):
        pg.connect(lab, "b1", environ={"FERTIBENCH_LAB_PASSWORD": "s3cret"})


def test_each_result_with_the_calibration_and_schedule_it_refers_to(tmp_path, lab_url):
    with Store(tmp_path / "s.sqlite") as store:
        speed = store.save_calibration("speed", {"slope_rpm_per_v": 11.4}, {}, activate=True)
        schedule = store.save_calibration("schedule", {"segments": [1, 2]}, {}, activate=True)
        store.create_run("R1", "constant-speed", rig="granular", config_hash="c1",
                         calibration_version=speed,
                         meta={"calibration_versions": {"speed": speed},
                               "controller": {"schedule_version": schedule}})
        store.set_result("R1", {"theta_mean_pct": 98.2}, True)
    _ship(tmp_path / "s.sqlite", lab_url)
    with psycopg.connect(lab_url) as conn:
        row = conn.execute("SELECT bench, run_id, passed, calibration_version, "
                           "calibration_kind, calibration, schedule_version, schedule "
                           "FROM results_with_versions").fetchall()
    assert row == [("b1", "R1", True, speed, "speed", {"slope_rpm_per_v": 11.4}, schedule,
                    {"segments": [1, 2]})]


def test_closing_while_a_connection_attempt_hangs_returns_at_once(tmp_path):
    """A lab whose connection attempt hangs (a dead route, before its timeout) never holds
    up the engine's stop: close() gives up waiting and leaves the attempt to its thread."""
    Store(tmp_path / "s.sqlite").close()
    release = threading.Event()

    def hanging_connect(lab, bench):
        release.wait(30)
        raise pg.LabUnavailable("gave up")

    lab = LabSection(database_url="postgresql://fb@/lab?host=/nonexistent")
    shipper = LabShipper(lab, tmp_path / "s.sqlite", "b1", connect=hanging_connect).start()
    try:
        wait_for(lambda: shipper.cycles == 0 and shipper._thread is not None, 5, "the thread")
        t0 = time.monotonic()
        shipper.close(timeout_s=0.3)
        assert time.monotonic() - t0 < 2.0
    finally:
        release.set()


def test_records_written_after_idle_checks_are_committed_in_the_lab(tmp_path, lab_url):
    """The idle shipper checks the lab (SELECT 1) every interval; what it ships after that
    is committed on its own (seen from another connection), not a savepoint of an open
    transaction that the connection would roll back when it drops."""
    path = tmp_path / "s.sqlite"
    with Store(path) as store:
        _fill(store, "R1", 2)
        lab = LabSection(database_url=lab_url, sync_interval_s=0.1)
        shipper = LabShipper(lab, path, "b1").start()
        try:
            wait_for(lambda: shipper.status()["state"] == "synced", 10, "synced")
            cycles = shipper.cycles
            wait_for(lambda: shipper.cycles >= cycles + 3, 10, "idle checks")
            _fill(store, "R2", 3)
            with Outbox(path) as outbox:  # acknowledged: the outbox forgot them
                wait_for(lambda: outbox.state().backlog == 0, 10, "R2 shipped")
            with psycopg.connect(lab_url) as other:  # before the shipper's connection closes
                assert other.execute("SELECT count(*) FROM procedure_points WHERE "
                                     "run_id = 'R2'").fetchone()[0] == 3
        finally:
            shipper.close()
