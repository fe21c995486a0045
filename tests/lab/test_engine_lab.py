"""The engine process with a lab: its shipper replicates what the engine records, its
``status`` and telemetry carry the replication's state, and an engine SIGKILLed mid-sync
loses and duplicates nothing once it runs again."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile

import psycopg
import pytest

from app import config as config_mod
from app.engine.ipc import IpcClient
from app.engine.service import EngineService
from app.lab.outbox import Outbox
from app.lab.verify import verify
from tests.lab.conftest import make_bench
from tests.lab.pg_local import wait_for
from tests.lab.test_ship import _bulk

pytestmark = pytest.mark.slow


def _verified(store, url):
    with psycopg.connect(url) as conn:
        return verify(store, conn)


def test_the_engine_ships_what_it_records_and_reports_the_state(tmp_path, lab_url):
    bench = make_bench(tmp_path, "bench-a", lab_url)
    cfg = config_mod.load(bench.config)
    sock = tempfile.mkdtemp(prefix="fb-", dir="/tmp") + "/e.sock"
    with EngineService(cfg, time_scale="max", socket=sock, data=bench.data) as service:
        with IpcClient(sock, timeout_s=10) as client:
            wait_for(lambda: client.call("status")["lab"]["state"] == "synced", 30,
                     "the shipper synced")
            status = client.call("status")["lab"]
            assert status["configured"] and status["backlog"] == 0
            assert status["lab"].endswith(lab_url.split("/")[3].split("?")[0])
            # a calibration the engine saved at start is in the lab already
            assert status["shipped_total"] >= 1
        assert service.engine.telemetry()["lab"]["state"] == "synced"
    result = _verified(bench.store, lab_url)
    assert result.ok and result.rows["calibrations"] >= 1, result.as_dict()


def test_an_engine_without_a_lab_says_so(tmp_path):
    cfg = config_mod.loads('[bench]\nname = "nolab"\n')
    sock = tempfile.mkdtemp(prefix="fb-", dir="/tmp") + "/e.sock"
    with EngineService(cfg, time_scale="max", socket=sock, data=tmp_path) as service:
        with IpcClient(sock, timeout_s=10) as client:
            assert client.call("status")["lab"] == {"configured": False}
        assert service.engine.telemetry()["lab"] is None


def _engine(bench, env) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "app.cli", "engine", "--config",
                             str(bench.config), "--time-scale", "max"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)


def test_an_engine_sigkilled_mid_sync_loses_and_duplicates_nothing(tmp_path, lab_url):
    bench = make_bench(tmp_path, "bench-k", lab_url, "batch_size = 20\n")
    from app.engine.store import Store

    Store(bench.store).close()
    _bulk(bench.store, "BIG", 30_000)
    env = {**os.environ, "FERTIBENCH_DATA_DIR": str(bench.data),
           "FERTIBENCH_RUNTIME_DIR": tempfile.mkdtemp(prefix="fb-", dir="/tmp")}
    proc = _engine(bench, env)
    try:
        with Outbox(bench.store) as outbox:
            wait_for(lambda: outbox.state().shipped_total > 0, 60, "the first batches",
                     poll_s=0.002)
            os.killpg(proc.pid, signal.SIGKILL)  # mid-sync: no close, no last flush
            proc.wait(10)
            left = outbox.state().backlog
        assert left > 10_000, left  # most of it still queued
        with psycopg.connect(lab_url) as conn:  # what the lab took before the kill
            assert 0 < conn.execute("SELECT count(*) FROM procedure_points").fetchone()[0]
        proc = _engine(bench, env)  # the engine again: its shipper goes on
        with Outbox(bench.store) as outbox:
            wait_for(lambda: outbox.state().backlog == 0, 120, "the backlog shipped")
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(30)
    result = _verified(bench.store, lab_url)
    assert result.ok, result.as_dict()
    totals = result.totals()
    assert (totals["lost"], totals["duplicated"]) == (0, 0)
    assert result.rows["procedure_points"] == 30_000
    with psycopg.connect(lab_url) as conn:  # the interrupted run: its new state arrived
        assert conn.execute("SELECT status FROM runs WHERE id = 'BIG'").fetchone()[0] == \
            "interrupted"
