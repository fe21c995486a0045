"""Procedures at every time scale (issue 12, item 1): the simulated scale weighs the catch
at real time, scaled and ``max``; at ``max`` the bench clock stands still while a
procedure waits for the operator, and status and telemetry say how the clock runs."""

from __future__ import annotations

import time

import pytest

from app.config import Config
from app.engine.ipc import IpcClient
from app.engine.service import EngineService
from tests.app.engine.test_engine_procedures import is_point as point_stored
from tests.app.engine.test_engine_procedures import until

ONE_CATCH = {"speeds_kmh": [3.0], "targets_g_min": [719.0], "repetitions": 1,
             "min_repetitions": 1, "catch_s": 2.0, "settle_min_s": 1.0,
             "settle_window_s": 1.0}


def awaiting(msg) -> dict | None:
    if msg.type != "telemetry" or not msg.data.get("procedure"):
        return None
    return msg.data["procedure"].get("awaiting")


@pytest.fixture
def engine(short_dir, monkeypatch, request):
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    svc = EngineService(Config(), time_scale=request.param, socket=short_dir / "e.sock",
                        data=short_dir / "data").start_background()
    try:
        yield svc
    finally:
        svc.stop()


@pytest.mark.parametrize("engine", ["max", 1.0, 10.0], indirect=True)
def test_the_simulated_scale_weighs_the_catch_at_every_time_scale(engine):
    with IpcClient(engine.socket_path, timeout_s=30) as c:
        c.call("take_control")
        c.subscribe()
        c.call("procedure_start", procedure="constant-speed", options=ONE_CATCH)
        point = until(c, point_stored, 120).data["data"]["data"]
    assert point["weight_source"] == "scale" and point["settled"]
    # the catch itself, not an empty pan: within the simulator's few % of the expectation
    assert point["weighed_g"] == pytest.approx(point["expected_g"], rel=0.1)


@pytest.mark.parametrize("engine", ["max"], indirect=True)
def test_at_max_the_bench_clock_waits_for_the_typed_weight(engine):
    with IpcClient(engine.socket_path, timeout_s=30) as c:
        c.call("take_control")
        c.subscribe()
        run_id = c.call("procedure_start", procedure="constant-speed",
                        options={**ONE_CATCH, "use_scale": False})["run_id"]
        request = awaiting(until(c, lambda m: bool(awaiting(m)), 120))
        assert "weight" in request["accepts"] and request["required"]
        status = c.call("status")
        assert status["time_scale"] == "max" and status["clock_held"] is True
        t_held = status["t_s"]
        time.sleep(1.5)  # a technician reading the form: 15 cycles of real time
        telemetry = until(c, lambda m: m.type == "telemetry", 10).data
        assert telemetry["clock_held"] is True and telemetry["time_scale"] == "max"
        # at most the catch time (here: not at all) -- not hours of simulated bench
        assert c.call("status")["t_s"] - t_held <= ONE_CATCH["catch_s"]
        guard = {"point_key": request["point_key"], "repetition": request["repetition"]}
        reply = c.call("procedure_input", run_id=run_id, kind="weight",
                       data={"value": request["expected_g"], **guard})
        assert reply["accepted"]
        ended = until(c, lambda m: m.type == "event" and m.event == "run_ended", 60)
        assert ended.data["status"] == "completed"
        status = c.call("status")
        assert status["clock_held"] is False


@pytest.mark.parametrize("engine", [10.0], indirect=True)
def test_a_scaled_clock_is_never_held(engine):
    with IpcClient(engine.socket_path, timeout_s=30) as c:
        status = c.call("status")
    assert status["time_scale"] == 10.0 and status["clock_held"] is False
