"""``compare-bench`` through the engine on the simulated bench at --time-scale max:
controllers switched with the motor at rest, metrics on the measured signal and on the
truth, an unreachable case reported, the configured controller restored, and the liquid
line's dead time visible in the truth."""

from __future__ import annotations

import math

import pytest

from app.config import Config, loads
from app.engine.ipc import IpcClient
from app.engine.ipc_protocol import EngineError
from app.engine.procedures.compare_summary import METRIC_KEYS
from app.engine.rigs import GranularTarget
from app.engine.service import EngineService
from app.engine.store import Store
from control.granular import minimum_time_bound_s
from tests.app.engine.test_engine_procedures import until


@pytest.fixture
def start(short_dir, monkeypatch):
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    started = []

    def go(cfg: Config) -> EngineService:
        svc = EngineService(cfg, time_scale="max", socket=short_dir / "e.sock",
                            data=short_dir / "data").start_background()
        started.append(svc)
        return svc
    yield go
    for svc in started:
        svc.stop()


def run(svc: EngineService, options: dict, timeout_s: float = 120.0) -> tuple[str, dict]:
    """Run compare-bench; (run_id, the controller record after the run)."""
    with IpcClient(svc.socket_path, timeout_s=60) as c:
        c.call("take_control")
        c.subscribe()
        run_id = c.call("procedure_start", procedure="compare-bench",
                        options=options)["run_id"]
        ended = until(c, lambda m: m.type == "event" and m.event == "run_ended"
                      and m.data["run_id"] == run_id, timeout_s)
        assert ended.data["status"] == "completed"
        after = c.call("get_params")["controller_running"]
    return run_id, after


def stored(data_dir, run_id: str) -> tuple[dict, list[dict]]:
    with Store(data_dir / "fertibench.sqlite") as store:
        return store.result(run_id).summary, [p.data for p in store.points(run_id)]


def test_granular_controllers_from_rest_with_an_unreachable_case(start, short_dir):
    svc = start(Config())
    run_id, after = run(svc, {"controllers": ["pid", "predictive"],
                                    "speeds_rpm": [50.0, 3.0], "speed_hold_s": 8.0,
                                    "rest_s": 6.0})
    summary, points = stored(short_dir / "data", run_id)
    assert after["kind"] == "predictive"  # the configured controller again
    assert [(r["controller"], r["target"]) for r in summary["rows"]] == [
        ("pid", 50.0), ("pid", 3.0), ("predictive", 50.0), ("predictive", 3.0)]
    by = {(p["controller"], p["target"]): p for p in points}
    # 3 r/min needs 1.48 V, below the 1.5 V stop (DOMAIN §4): a row saying so, not run
    for c in ("pid", "predictive"):
        row = by[(c, 3.0)]
        assert row["metrics"] is None and "3" in row["unreachable"]
        assert "trace" not in row
    for c, kind in (("pid", "pid"), ("predictive", "predictive")):
        row = by[(c, 50.0)]
        assert row["controller_record"]["kind"] == kind and row["unreachable"] is None
        assert set(row["metrics"]) == set(METRIC_KEYS) == set(row["truth_metrics"])
        # from rest: 6 s without an edge leaves at most 15 e^-6 = 0.037 r/min (options doc)
        assert 0.0 <= row["initial_truth"] <= 15.0 * math.exp(-6.0)
        assert row["trace"]["t_s"][0] == 0.0 and row["trace"]["measured"][0] == 0.0
        assert row["trace"]["t_s"][-1] == pytest.approx(8.0, abs=0.1)
        truth = row["truth_metrics"]
        # no controller beats the 0-5 V clamp's minimum-time bound to the 2 % band
        # (DOMAIN §4: ~1.9 s to 98 % of 50 r/min at full voltage, 1 s motor lag)
        assert truth["settling_time_s"] >= minimum_time_bound_s(50.0, sample_time_s=0.1) - 0.1
        assert abs(truth["steady_state_error"]) <= 0.5  # within 1 % of 50 r/min
    # the predictive schedule settles near the bound; ITAE ranks it first at 50 r/min
    assert by[("predictive", 50.0)]["truth_metrics"]["settling_time_s"] <= 2.5
    assert summary["verdict"]["per_case"][0]["best"] == "predictive"
    assert summary["verdict"]["per_case"][1]["best"] is None  # nobody ran 3 r/min
    assert summary["verdict"]["overall"] == "predictive" and summary["passed"] is True


def test_a_controller_is_selected_only_with_the_motor_stopped(start):
    svc = start(Config())
    engine = svc.engine
    assert engine is not None
    ctx = engine.procedure_context

    def running() -> str:
        engine.rig.set_target(GranularTarget("speed_rpm", 35.0))
        try:
            ctx.select_controller("pid")
        except ValueError as exc:
            return str(exc)
        finally:
            engine.rig.set_target(GranularTarget("voltage_v", 0.0))
        return "accepted"

    assert "only with the motor stopped" in engine.submit(running)
    assert engine.submit(lambda: ctx.select_controller("segmented", "paper-table2"))[
        "schedule_source"] == "preset paper-table2"
    assert engine.submit(lambda: type(engine.rig.controller).__name__) == "GranularController"
    engine.submit(ctx.restore_controller)
    assert engine.submit(lambda: engine.rig.predictive) is True
    assert engine.cfg.controller.kind == "default"
    with IpcClient(svc.socket_path, timeout_s=30) as c:  # a liquid controller, refused
        c.call("take_control")
        with pytest.raises(EngineError, match=r"controllers: 'bp-pid' \(index 0\) does not "
                           "run on the granular rig; it takes pid, paper-table2, predictive"):
            c.call("procedure_start", procedure="compare-bench",
                   options={"controllers": ["bp-pid"]})
        c.call("set_params", controller={"side": "plc"})  # the FX3U's PID: no predictive
        with pytest.raises(EngineError, match="controllers: 'predictive' cannot run here: "
                           "controller.side: must be 'pc' for kind 'predictive'"):
            c.call("procedure_start", procedure="compare-bench")
        assert c.call("status")["mode"] == "stop"  # refused before anything moved


def test_liquid_step_shows_the_dead_time_in_the_truth(start, short_dir):
    svc = start(loads('[bench]\nrig = "liquid"\n[controller]\nkind = "bp-pid"\n'))
    run_id, after = run(svc, {"controllers": ["pid"], "flows_m3_h": [0.6],
                                    "flow_hold_s": 60.0, "rest_s": 2.0})
    summary, points = stored(short_dir / "data", run_id)
    assert after["kind"] == "bp-pid"
    (row,) = points
    assert row["case"] == "0.6 m³/h" and row["controller_record"]["kind"] == "pid"
    trace = row["trace"]
    # control.plants.LiquidLine: tau = 6 s -- nothing reaches the meter before it
    early = [y for t, y in zip(trace["t_s"], trace["truth"], strict=True) if t < 5.9]
    late = [y for t, y in zip(trace["t_s"], trace["truth"], strict=True) if t > 6.5]
    assert early and max(early) == pytest.approx(0.0, abs=1e-9) and late[0] > 0.0
    truth = row["truth_metrics"]
    assert truth["peak_time_s"] > 6.0 and truth["settling_time_s"] is not None
    assert abs(truth["steady_state_error"]) < 0.012  # 2 % of 0.6 m³/h
    assert "6 s" in summary["plant"] and "11 s" in summary["plant"]
