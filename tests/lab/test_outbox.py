"""The store's outbox (no lab server needed): every committed change queued in its own
transaction, one entry per row, a newer change superseding an entry being shipped, the
history before schema 4 queued by the migration, and nothing queued by a rolled-back
write."""

from __future__ import annotations

import sqlite3

import pytest

from app.engine.store import Store
from app.engine.store_schema import MIGRATIONS
from app.lab.outbox import Outbox


@pytest.fixture
def store(tmp_path):
    with Store(tmp_path / "s.sqlite") as s:
        yield s


def _entries(outbox: Outbox) -> list[tuple[str, str]]:
    return [(e["tbl"], e["row_key"]) for e in outbox._db.execute(
        "SELECT tbl, row_key FROM outbox ORDER BY seq")]


def test_every_replicated_write_is_queued_once_per_row(store):
    store.create_run("R1", "constant-speed", rig="granular", config_hash="c1")
    store.add_point("R1", "constant-speed", "k1", 1, {"g": 1.0})
    store.add_point("R1", "constant-speed", "k2", 1, {"g": 2.0})
    store.add_point("R1", "constant-speed", "k1", 1, {"g": 1.5}, replace=True)  # an upsert
    store.set_result("R1", {"theta": 98.0}, True)
    store.set_result("R1", {"theta": 97.0}, False)  # INSERT OR REPLACE
    alarm = store.add_alarm("R1", 1.0, "OFF_RATE", "off rate")
    store.ack_alarm(alarm.id)
    v = store.save_calibration("speed", {"slope": 1.0}, {}, activate=True)
    store.add_commissioning("default", "abc123", "passed", run_id="R1")
    store.end_run("R1", "completed")
    with Outbox(store.path) as outbox:
        entries = _entries(outbox)
        # one entry per row, in the order of each row's latest change
        assert entries == [("procedure_points", "2"), ("procedure_points", "1"),
                           ("procedure_results", "R1"), ("alarms", str(alarm.id)),
                           ("calibrations", str(v)), ("commissioning", "1"), ("runs", "R1")]
        batch = outbox.read(100)
        assert len(batch) == 7
        assert batch.rows["procedure_points"][1][5] == '{"g":1.5}'  # the current content
        assert batch.rows["procedure_results"][0][1:3] == ('{"theta":97.0}', False)
        assert batch.rows["alarms"][0][6] is True  # acknowledged, as a boolean
        assert batch.rows["runs"][0][5] == "completed"
        assert outbox.state().backlog == 7


def test_a_change_while_shipping_stays_queued(store):
    store.create_run("R1", "free", rig="granular", config_hash="c1")
    with Outbox(store.path) as outbox:
        batch = outbox.read(10)
        store.end_run("R1", "completed")  # changed after the shipper read it
        outbox.done(batch.seqs, "2026-12-18T00:00:00.000+00:00")
        assert _entries(outbox) == [("runs", "R1")]  # the newer state ships next
        assert outbox.read(10).rows["runs"][0][5] == "completed"
        assert outbox.state().shipped_total == 1


def test_a_rolled_back_write_queues_nothing(store):
    with pytest.raises(LookupError):
        store.end_run("R-none", "completed")
    with Outbox(store.path) as outbox:
        assert _entries(outbox) == []
    db = sqlite3.connect(store.path, isolation_level=None)
    db.execute("BEGIN")
    db.execute("INSERT INTO runs (id, kind, rig, started_at, status, config_hash, meta_json) "
               "VALUES ('R9', 'free', 'granular', '2026-01-01T00:00:00+00:00', 'running', "
               "'c', '{}')")
    db.execute("ROLLBACK")
    db.close()
    with Outbox(store.path) as outbox:
        assert _entries(outbox) == []


def test_children_bring_their_run_and_rejected_rows_are_kept_aside(store):
    store.create_run("R1", "free", rig="granular", config_hash="c1")
    with Outbox(store.path) as outbox:
        outbox.done(outbox.read(10).seqs, "2026-12-18T00:00:00.000+00:00")
        store.add_point("R1", "free", "k", 0, {})
        batch = outbox.read(10)
        assert [r[0] for r in batch.parent_runs] == ["R1"]  # the lab needs the run first
        outbox.reject(batch.seqs[0], "refused: bad")
        assert outbox.read(10).seqs == []
        state = outbox.state()
        assert (state.backlog, state.rejected) == (0, 1)
        assert outbox.rejected_entries()[0]["rejected"] == "refused: bad"
        assert outbox.retry_rejected() == 1 and len(outbox.read(10)) == 1


def test_the_migration_queues_the_history_written_before_it(tmp_path):
    path = tmp_path / "old.sqlite"
    db = sqlite3.connect(path, isolation_level=None)
    db.execute("CREATE TABLE schema_migrations (version INTEGER PRIMARY KEY, applied_at TEXT)")
    for version in (1, 2, 3):
        for statement in MIGRATIONS[version]:
            db.execute(statement)
        db.execute("INSERT INTO schema_migrations VALUES (?, '2026-01-01T00:00:00+00:00')",
                   (version,))
    db.execute("INSERT INTO runs (id, kind, rig, started_at, status, config_hash, meta_json) "
               "VALUES ('OLD', 'free', 'granular', '2026-01-01T00:00:00+00:00', 'completed', "
               "'c', '{}')")
    db.execute("INSERT INTO procedure_points (run_id, procedure, point_key, repetition, "
               "data_json, created_at) VALUES ('OLD', 'free', 'k', 0, '{}', "
               "'2026-01-01T00:00:00+00:00')")
    db.close()
    with Store(path) as s:
        assert s.schema_version == 4
    with Outbox(path) as outbox:
        assert _entries(outbox) == [("runs", "OLD"), ("procedure_points", "1")]
        bench_id = outbox.bench_id()
        assert len(bench_id) == 32 and int(bench_id, 16) >= 0
    with Store(path), Outbox(path) as outbox:  # made once, kept
        assert outbox.bench_id() == bench_id


def test_an_outbox_needs_a_migrated_store(tmp_path):
    with pytest.raises(FileNotFoundError, match="no bench database"):
        Outbox(tmp_path / "missing.sqlite")
    sqlite3.connect(tmp_path / "bare.sqlite").execute("CREATE TABLE x (y)").connection.close()
    with pytest.raises(ValueError, match="store schema older than 4"):
        Outbox(tmp_path / "bare.sqlite")
