"""The sequence procedure in the engine on the simulated bench at --time-scale max: every
kind of step with the truth beside the measured, the speed trace replayed into auto mode
(the cycle log's ground speed is the interpolated trace), an abort at a step boundary
resumed, an unreachable target refused before anything moves."""

from __future__ import annotations

import time

import numpy as np
import pytest

from app.config import Config
from app.engine.ipc import EngineError, IpcClient
from app.engine.recorder import read_cycle_log
from app.engine.service import EngineService
from app.engine.store import Store

# 3 -> 6 -> 4 km/h, then a stop (below machine.min_speed_kmh = 0.5 km/h from t = 11.75 s)
TRACE = {"source": "tr.csv", "t_s": [0.0, 4.0, 8.0, 10.0, 12.0, 13.0],
         "speed_kmh": [3.0, 6.0, 4.0, 4.0, 0.0, 0.0]}
STEPS = [
    {"speed_rpm": 30, "hold_s": 10},
    {"voltage_v": 3, "hold_s": 8},
    {"wait": "operator", "prompt": "check the hopper"},
    {"rate_kg_ha": 200, "speed_kmh": 3, "hold_s": 8},
    {"rate_kg_ha": 200, "speed_trace": TRACE},
]


def until(client: IpcClient, pred, timeout_s: float = 60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = client.poll(1.0)
        if msg is not None and pred(msg):
            return msg
    raise AssertionError("condition not met in time")


def awaiting(msg) -> bool:
    proc = msg.data.get("procedure") if msg.type == "telemetry" else None
    return bool(proc and proc.get("awaiting"))


def ended(run_id: str):
    return lambda m: m.type == "event" and m.event == "run_ended" and m.data["run_id"] == run_id


@pytest.fixture
def engine(short_dir, monkeypatch):
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    svc = EngineService(Config(), time_scale="max", socket=short_dir / "e.sock",
                        data=short_dir / "data").start_background()
    try:
        with IpcClient(svc.socket_path, timeout_s=30) as c:
            c.call("take_control")
            c.subscribe()
            yield c, short_dir / "data" / "fertibench.sqlite"
    finally:
        svc.stop()


def test_a_sequence_runs_every_kind_of_step_and_replays_the_trace(engine):
    c, db = engine
    run_id = c.call("procedure_start", procedure="sequence",
                    options={"source": "t.toml", "steps": STEPS})["run_id"]
    req = until(c, awaiting).data["procedure"]["awaiting"]
    assert req["prompt"] == "Sequence step 3/5, motor stopped: check the hopper"
    c.call("procedure_input", run_id=run_id, kind="confirm", data={})
    assert until(c, ended(run_id)).data["status"] == "completed"
    with Store(db) as store:
        result, run = store.result(run_id), store.run(run_id)
        stored = {p.point_key: p.data for p in store.points(run_id)}
    assert result.passed
    steps = result.summary["steps"]
    assert [(s["index"], s["kind"]) for s in steps] == [
        (1, "speed_rpm"), (2, "voltage_v"), (3, "wait"), (4, "rate_kg_ha"), (5, "rate_kg_ha")]
    one, two, four, five = (steps[i]["metrics"] for i in (0, 1, 3, 4))
    # truth: the default controller reaches 30 r/min and holds it within 0.3 r/min
    assert abs(one["truth"]["steady_state_error"]) < 0.3
    assert one["truth"]["settling_time_s"] is not None and one["truth"]["rise_time_s"] > 0
    # the simulator's n(Vc) is G3 x 0.985 about its zero-speed voltage: at 3 V
    # (15.71 x 3 - 20.32) x 0.985 = 26.408 r/min
    assert two["truth"]["speed_mean_rpm"] == pytest.approx(26.408, abs=0.15)
    assert two["speed_mean_rpm"] == pytest.approx(26.408, abs=0.3)
    # G2: 200 kg/ha x 1.05 x 3 km/h x 0.6 m / 0.6 = 630 g/min per motor; inverse G4 at
    # 10 mm: (630 + 28.909 - 11.075) / 26.0226 = 24.895 r/min
    assert steps[3]["target_speed_rpm"] == pytest.approx(24.895, abs=0.001)
    assert set(four) >= {"rise_time_s", "settling_time_s", "overshoot_pct", "iae", "j"}
    # 131 samples (t = 0..13 s), 13 of them below 0.5 km/h (t >= 11.8 s): not counted
    assert five["samples"] == 118 and five["stopped_s"] == pytest.approx(1.3, abs=1e-6)
    # on the truth the rate follows the pass within a few % on average (the hard stop,
    # 4 -> 0 km/h in 2 s against the motor's 1 s lag, gives the largest errors)
    assert five["truth"]["mean_abs_error_pct"] < 5.0 and five["truth"]["lag_s"] == 0.0

    meta, _, rows = read_cycle_log(run.log_path)
    t0, t1 = stored["step:5"]["step_start_s"], stored["step:5"]["step_end_s"]
    fed = [(r["t_s"], r["speed_kmh"]) for r in rows if t0 <= r["t_s"] <= t1]
    t, v = np.array(fed).T
    assert len(fed) >= 100  # 10 s at 100 ms
    np.testing.assert_allclose(v, np.interp(t - t0, TRACE["t_s"], TRACE["speed_kmh"]),
                               atol=1e-6)


def test_abort_at_a_step_boundary_and_resume(engine):
    c, db = engine
    steps = [{"speed_rpm": 20, "hold_s": 4}, {"wait": "operator"}, {"speed_rpm": 30, "hold_s": 4}]
    run_id = c.call("procedure_start", procedure="sequence",
                    options={"steps": steps})["run_id"]
    until(c, awaiting)
    c.call("procedure_abort", run_id=run_id)
    assert until(c, ended(run_id)).data["status"] == "aborted"
    with Store(db) as store:
        first = [(p.point_key, p.id, p.data) for p in store.points(run_id)]
    assert [k for k, _, _ in first] == ["step:1"]

    assert c.call("procedure_start", resume_run_id=run_id)["run_id"] == run_id
    req = until(c, awaiting).data["procedure"]["awaiting"]
    assert req["point_key"] == "step:2"  # the first unfinished step
    c.call("procedure_input", run_id=run_id, kind="confirm", data={})
    assert until(c, ended(run_id)).data["status"] == "completed"
    with Store(db) as store:
        pts = store.points(run_id)
        assert [p.point_key for p in pts] == ["step:1", "step:2", "step:3"]
        assert (pts[0].point_key, pts[0].id, pts[0].data) == first[0]  # not run again
        assert store.result(run_id).passed


def test_an_unreachable_step_is_refused_before_anything_moves(engine):
    c, _ = engine
    with pytest.raises(EngineError, match=r"step 2: speed_rpm 80 r/min cannot be reached"):
        c.call("procedure_start", procedure="sequence", options={"steps": [
            {"speed_rpm": 30, "hold_s": 4}, {"speed_rpm": 80, "hold_s": 4}]})
    status = c.call("status")
    assert status["mode"] == "stop"
    with pytest.raises(EngineError, match=r"step 1: hold_s must be within \[0.5, 3600\] s"):
        c.call("procedure_start", procedure="sequence",
               options={"steps": [{"speed_rpm": 30, "hold_s": 1e9}]})


def test_a_liquid_bench_runs_flow_steps_and_refuses_granular_ones(short_dir, monkeypatch):
    from app.config import loads

    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    svc = EngineService(loads('[bench]\nrig = "liquid"\n'), time_scale="max",
                        socket=short_dir / "e.sock", data=short_dir / "data").start_background()
    try:
        with IpcClient(svc.socket_path, timeout_s=30) as c:
            c.call("take_control")
            c.subscribe()
            with pytest.raises(EngineError, match=r"step 1: speed_rpm 30 r/min: a speed_rpm "
                                                  r"step runs on the granular rig"):
                c.call("procedure_start", procedure="sequence",
                       options={"steps": [{"speed_rpm": 30, "hold_s": 4}]})
            with pytest.raises(EngineError, match=r"step 1: flow_m3_h 5 m\^3/h cannot be "
                                                  r"reached: flow_m3_h must be below"):
                c.call("procedure_start", procedure="sequence",
                       options={"steps": [{"flow_m3_h": 5, "hold_s": 4}]})
            run_id = c.call("procedure_start", procedure="sequence", options={
                "steps": [{"flow_m3_h": 0.3, "hold_s": 20}]})["run_id"]
            assert until(c, ended(run_id), 120).data["status"] == "completed"
            with Store(short_dir / "data" / "fertibench.sqlite") as store:
                step = store.result(run_id).summary["steps"][0]
    finally:
        svc.stop()
    assert step["initial_m3_h"] == 0.0 and step["initial_rpm"] is None
    m = step["metrics"]
    # from rest the flow rises past 90 % of 0.3 m^3/h inside the 20 s hold (the default
    # Cohen-Coon PID: about 7 s), on the flowmeter as on the truth (its noise only apart)
    assert m["rise_time_s"] == pytest.approx(m["truth"]["rise_time_s"], abs=1.0)
    assert m["j"] > 0 and set(m) >= {"settling_time_s", "overshoot_pct", "itae"}
