import math
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from app.engine.store import DuplicatePoint, NotFound, Store, StoreError

ROOT = Path(__file__).resolve().parents[3]
NOW = datetime(2025, 3, 1, 8, 0, 0, tzinfo=UTC)


@pytest.fixture
def store(tmp_path):
    with Store(tmp_path / "bench.db", utc_now=lambda: NOW) as s:
        yield s


def _run(store, run_id="R1", **kw):
    args = dict(rig="granular", config_hash="cfg1", calibration_version=3, seed=42)
    args.update(kw)
    return store.create_run(run_id, "speed_calibration", **args)


def test_wal_mode_and_schema(tmp_path):
    path = tmp_path / "bench.db"
    with Store(path) as s:
        assert s.schema_version == 4
        _run(s)
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert {"runs", "calibrations", "procedure_points", "procedure_results", "alarms",
            "schema_migrations", "commissioning"} <= tables
    db.close()
    with Store(path) as s:  # reopening does not migrate again
        assert s.schema_version == 4 and s.run("R1").status == "running"
        assert s._q("PRAGMA synchronous")[0][0] == 2  # FULL


def test_newer_schema_is_refused(tmp_path):
    path = tmp_path / "bench.db"
    Store(path).close()
    db = sqlite3.connect(path)
    db.execute("INSERT INTO schema_migrations VALUES (99, 'x')")
    db.commit()
    db.close()
    with pytest.raises(StoreError, match="schema version 99 is newer"):
        Store(path)


def test_runs_lifecycle(store):
    run = _run(store, operator="Zoë", material="urea", meta={"rate_kg_ha": 150},
               log_path=Path("/data/R1.csv"))
    assert run.status == "running" and run.started_at == "2025-03-01T08:00:00.000+00:00"
    assert run.meta == {"rate_kg_ha": 150} and run.log_path == "/data/R1.csv"
    _run(store, "R2", started_at="2025-03-02T08:00:00+00:00")
    assert [r.id for r in store.runs(limit=10)] == ["R2", "R1"]
    assert [r.id for r in store.runs(limit=1)] == ["R2"]
    ended = store.end_run("R1", "completed", ended_at="2025-03-01T09:00:00Z")
    assert ended.status == "completed" and ended.ended_at.startswith("2025-03-01T09:00:00")
    with pytest.raises(StoreError, match="already ended"):
        store.end_run("R1", "aborted")
    with pytest.raises(ValueError, match="status"):
        store.end_run("R2", "running")
    with pytest.raises(NotFound, match="no run with id 'nope'"):
        store.run("nope")
    with pytest.raises(StoreError, match="already exists"):
        _run(store)
    with pytest.raises(ValueError, match="seed"):
        _run(store, "R3", seed=2**64)
    with pytest.raises(ValueError, match="started_at"):
        _run(store, "R3", started_at="2025-03-01T08:00:00+01:00")
    with pytest.raises(ValueError, match="meta is not JSON-serialisable"):
        _run(store, "R3", meta={"x": math.nan})
    with pytest.raises(ValueError, match="run_id"):
        _run(store, "bad id")


def test_points_json_provenance_and_uniqueness(store):
    _run(store)
    data = {"speed_rpm": 30.0, "mass_g": np.float64(123.4), "samples": np.arange(3),
            "nested": {"ok": True, "text": "ünï, \"q\""}}
    p = store.add_point("R1", "speed_calibration", "rpm=30", 1, data)
    assert p.data == {"speed_rpm": 30.0, "mass_g": 123.4, "samples": [0, 1, 2],
                      "nested": {"ok": True, "text": "ünï, \"q\""}}
    assert (p.config_hash, p.calibration_version, p.seed) == ("cfg1", 3, 42)
    with pytest.raises(DuplicatePoint, match="'rpm=30' repetition 1"):
        store.add_point("R1", "speed_calibration", "rpm=30", 1, {"speed_rpm": 31.0})
    replaced = store.add_point("R1", "speed_calibration", "rpm=30", 1, {"speed_rpm": 31.0},
                               replace=True)
    assert replaced.id == p.id and replaced.data == {"speed_rpm": 31.0}
    other = store.add_point("R1", "speed_calibration", "rpm=30", 2, [1, 2], seed=None,
                            config_hash="cfg2")
    assert other.seed is None and other.config_hash == "cfg2"
    assert [(q.point_key, q.repetition) for q in store.points("R1")] == [("rpm=30", 1),
                                                                         ("rpm=30", 2)]
    assert store.points("R1", procedure="other") == []
    with pytest.raises(ValueError, match="data is not JSON-serialisable"):
        store.add_point("R1", "speed_calibration", "rpm=40", 1, {"x": math.inf})
    with pytest.raises(ValueError, match="repetition"):
        store.add_point("R1", "speed_calibration", "rpm=40", -1, {})
    with pytest.raises(NotFound):
        store.add_point("nope", "speed_calibration", "rpm=40", 1, {})


def test_missing_points_for_resume(store):
    _run(store)
    for key, rep in [("rpm=10", 1), ("rpm=10", 2), ("rpm=20", 1)]:
        store.add_point("R1", "speed_calibration", key, rep, {})
    plan = [(k, r) for k in ("rpm=10", "rpm=20", "rpm=30") for r in (1, 2)]
    assert store.missing_points("R1", plan) == [("rpm=20", 2), ("rpm=30", 1), ("rpm=30", 2)]
    assert store.missing_points("R1", ["rpm=10", "rpm=30", "rpm=30"]) == ["rpm=30"]
    with pytest.raises(ValueError, match="expected_keys"):
        store.missing_points("R1", [("rpm=10", "1")])


def test_calibrations_one_active_per_kind(store):
    v1 = store.save_calibration("speed", {"a": 1.0, "b": 0.1}, {"x": [1, 2]}, r2=0.99,
                                activate=True)
    v2 = store.save_calibration("speed", [2.0, 0.2], [], r2=0.7, note="new sensor")
    v3 = store.save_calibration("discharge", {"k_g_rev": 12.5}, {}, activate=True)
    assert (v1, v2, v3) == (1, 2, 3)
    assert store.active_calibration("speed").version == 1
    cal = store.activate_calibration(v2, override_reason="r2 low but sensor replaced")
    assert cal.active and cal.override_reason == "r2 low but sensor replaced"
    assert cal.coefficients == [2.0, 0.2] and cal.note == "new sensor" and cal.r2 == 0.7
    assert store.active_calibration("speed").version == 2
    assert not store.calibration(v1).active
    assert store.active_calibration("discharge").version == 3  # other kinds untouched
    assert store.active_calibration("flow") is None
    v4 = store.save_calibration("speed", {}, {}, activate=True)
    assert [c.version for c in store.calibrations("speed") if c.active] == [v4]
    assert [c.version for c in store.calibrations()] == [4, 3, 2, 1]
    with pytest.raises(NotFound):
        store.activate_calibration(99)
    with pytest.raises(ValueError, match="r2"):
        store.save_calibration("speed", {}, {}, r2=1.5)
    with pytest.raises(ValueError, match="kind"):
        store.save_calibration("", {}, {})


def test_alarms_and_results(store):
    _run(store)
    a = store.add_alarm("R1", 12.5, "scale_timeout", "no reading from the scale for 2 s")
    assert a.time_s == 12.5 and not a.acknowledged and a.seed == 42
    idle = store.add_alarm(None, 1.0, "plc_disconnected", "PLC not answering")
    assert idle.run_id is None and idle.config_hash is None
    assert store.ack_alarm(a.id) is True
    assert store.ack_alarm(a.id) is False
    assert [x.id for x in store.alarms("R1")] == [a.id]
    assert store.alarms("R1")[0].ack_time is not None
    assert [x.id for x in store.alarms(unacknowledged_only=True)] == [idle.id]
    assert len(store.alarms()) == 2
    with pytest.raises(NotFound):
        store.ack_alarm(999)
    with pytest.raises(ValueError, match="message"):
        store.add_alarm("R1", 1.0, "x", "two\nlines")

    assert store.result("R1") is None
    r = store.set_result("R1", {"cv_percent": 3.2, "points": [1, 2]}, passed=True)
    assert r.passed is True and r.summary == {"cv_percent": 3.2, "points": [1, 2]}
    assert store.set_result("R1", {}, passed=False).passed is False
    with pytest.raises(ValueError, match="passed"):
        store.set_result("R1", {}, passed=1)
    with pytest.raises(NotFound):
        store.set_result("nope", {}, passed=True)


def test_concurrent_writers_share_the_store(store):
    _run(store)

    def writer(n):
        for rep in range(25):
            store.add_point("R1", "p", f"k{n}", rep, {"n": n})

    threads = [threading.Thread(target=writer, args=(n,)) for n in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(store.points("R1")) == 100


def test_sigkill_loses_nothing_committed(tmp_path):
    path = tmp_path / "bench.db"
    script = textwrap.dedent(f"""
        import sys
        from app.engine.store import Store
        s = Store({str(path)!r})
        s.create_run("R1", "test", rig="granular", config_hash="c")
        i = 0
        while True:
            s.add_point("R1", "p", "k", i, {{"i": i}})
            print(i, flush=True)
            i += 1
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, stdout=subprocess.PIPE,
                            text=True)
    try:
        last = -1
        for line in proc.stdout:
            last = int(line)
            if last >= 30:
                break
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=10)
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL and last >= 30
    with Store(path) as s:
        reps = [p.repetition for p in s.points("R1")]
    assert reps[: last + 1] == list(range(last + 1))  # everything reported committed is there


def test_a_version_1_database_gains_the_commissioning_table(tmp_path):
    """A bench database of phase 1 (schema 1) is migrated on open, its runs kept."""
    from app.engine.store_schema import MIGRATIONS

    path = tmp_path / "old.db"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE schema_migrations (version INTEGER PRIMARY KEY, "
               "applied_at TEXT NOT NULL)")
    for statement in MIGRATIONS[1]:
        db.execute(statement)
    db.execute("INSERT INTO schema_migrations VALUES (1, '2026-01-01T00:00:00.000+00:00')")
    db.commit()
    db.close()
    with Store(path) as s:
        assert s.schema_version == 4
        rec = s.add_commissioning("bench-1", "abc123", "overridden", reason="PLC swapped",
                                  operator="Li")
        assert s.commissioning("bench-1", "abc123") == [rec]
        assert s.commissioning("bench-1", "other") == []
        with pytest.raises(ValueError, match="reason must say why"):
            s.add_commissioning("bench-1", "abc123", "overridden")
        with pytest.raises(ValueError, match="state must be passed, failed or overridden"):
            s.add_commissioning("bench-1", "abc123", "maybe")
