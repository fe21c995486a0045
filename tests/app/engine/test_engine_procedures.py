"""Procedures in the engine: a SIGKILL mid-procedure loses no completed point and the
run resumes at the first missing one; an unstable scale raises SCALE_UNSTABLE."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from app.config import Config
from app.engine.ipc import IpcClient
from app.engine.launcher import wait_for_socket
from app.engine.service import EngineService
from app.engine.store import Store

SHORT = {"speeds_kmh": [2.0, 4.0], "targets_g_min": [719.0], "repetitions": 2,
         "catch_s": 10.0}


def until(client: IpcClient, pred, timeout_s: float = 60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = client.poll(1.0)
        if msg is not None and pred(msg):
            return msg
    raise AssertionError("condition not met in time")


def is_point(msg) -> bool:
    return (msg.type == "event" and msg.event == "procedure" and msg.data["kind"] == "point"
            and not msg.data["data"]["point_key"].endswith(":catch"))


def measured(store: Store, run_id: str) -> list[tuple[str, int]]:
    return [(p.point_key, p.repetition) for p in store.points(run_id)
            if not p.point_key.endswith(":catch")]


def test_sigkill_mid_procedure_loses_no_point_and_resume_completes(short_dir):
    env = {**os.environ, "FERTIBENCH_RUNTIME_DIR": str(short_dir / "run"),
           "FERTIBENCH_DATA_DIR": str(short_dir / "data")}
    (short_dir / "data").mkdir()
    sock = short_dir / "run" / "default.sock"

    def engine() -> subprocess.Popen:
        proc = subprocess.Popen([sys.executable, "-m", "app.cli", "engine", "--time-scale",
                                 "max"], env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        wait_for_socket(sock, 30, proc)
        return proc

    first = engine()
    try:
        with IpcClient(sock, timeout_s=30) as c:
            c.call("take_control")
            c.subscribe()
            run_id = c.call("procedure_start", procedure="constant-speed",
                            options=SHORT)["run_id"]
            seen = [until(c, is_point).data["data"]["point_key"]]
            first.send_signal(signal.SIGKILL)
            first.wait(10)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    store = Store(short_dir / "data" / "fertibench.sqlite")
    try:
        kept = measured(store, run_id)
        assert len(kept) >= len(seen) and seen[0] in {k for k, _ in kept}
    finally:
        store.close()
    second = engine()
    try:
        with IpcClient(sock, timeout_s=30) as c:
            c.call("take_control")
            c.subscribe()
            assert c.call("procedure_start", resume_run_id=run_id)["run_id"] == run_id
            ended = until(c, lambda m: m.type == "event" and m.event == "run_ended"
                          and m.data["run_id"] == run_id, 120)
            assert ended.data["status"] == "completed"
            c.call("shutdown")
        second.wait(15)
    finally:
        if second.poll() is None:
            second.kill()
            second.wait()
    store = Store(short_dir / "data" / "fertibench.sqlite")
    try:
        points = measured(store, run_id)
        assert sorted(points) == sorted(set(points))  # nothing measured twice
        assert len(points) == 4 and set(kept) <= set(points)
        assert store.result(run_id).passed
    finally:
        store.close()


def test_unstable_scale_raises_scale_unstable(short_dir, monkeypatch):
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    svc = EngineService(Config(), time_scale="max", socket=short_dir / "e.sock",
                        data=short_dir / "data").start_background()
    try:
        with IpcClient(svc.socket_path, timeout_s=30) as c:
            c.call("take_control")
            c.subscribe()
            c.call("sim_faults", scale_unstable=True)
            run_id = c.call("procedure_start", procedure="constant-speed", options={
                **SHORT, "speeds_kmh": [3.0], "repetitions": 1, "scale_timeout_s": 30.0,
            })["run_id"]
            alarm = until(c, lambda m: m.type == "event" and m.event == "alarm").data
            assert alarm["code"] == "SCALE_UNSTABLE" and alarm["severity"] == "warning"
            c.call("procedure_abort", run_id=run_id)
    finally:
        svc.stop()


@pytest.mark.parametrize("bad", [{"procedure": "dance"}, {"procedure": "constant-speed",
                                                          "options": {"catch_s": -1}}])
def test_bad_procedure_start_is_refused(short_dir, monkeypatch, bad):
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    svc = EngineService(Config(), time_scale="max", socket=short_dir / "e.sock",
                        data=short_dir / "data").start_background()
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            from app.engine.ipc import EngineError

            with pytest.raises(EngineError, match="procedure must be one of|catch_s"):
                c.call("procedure_start", **bad)
            assert c.call("status")["mode"] == "stop"
    finally:
        svc.stop()
