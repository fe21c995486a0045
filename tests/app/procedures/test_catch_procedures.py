"""calibrate-discharge, flowmeter-accuracy and constant-speed end to end.

The simulated bench discharges 2 % more than the paper's G4 (``discharge_bias``) and its
n(Vc) gain is 0.985 of the paper's: the calibration must find 1.02 x G4, the Hall-derived
mass must be ~2 % off the weighed one, and theta must be ~98 %.
"""

from __future__ import annotations

import time

import pytest

from app.engine.procedures import ProcedureContext, WeightRequest
from control.calibration import PAPER_DISCHARGE_FIT as G4
from devices.sim import noise
from devices.sim.physics import GranularBenchSettings
from tests.app.procedures.fake_ctx import run

BIAS = 1.02


def test_discharge_calibration_finds_the_bias(make, store):
    proc, ctx = make("calibrate-discharge", machine=None)
    run(proc, ctx)
    assert proc.state == "done", proc.message
    s = proc.summary()
    assert s["coef_n"] == pytest.approx(G4.cn_g_min_per_rpm * BIAS, rel=2e-3)
    assert s["coef_l"] == pytest.approx(G4.cl_g_min_per_mm * BIAS, rel=0.03)
    assert s["intercept"] == pytest.approx(G4.c0_g_min * BIAS, abs=1.5)
    assert s["r2"] > 0.9999
    assert set(s["std_errors"]) == {"intercept", "coef_n", "coef_l"}
    assert s["std_errors"]["coef_n"] < 0.05
    assert len(s["points"]) == 18 and len(s["residuals"]) == 18
    assert {p["gate_mm"] for p in s["points"]} == {10.0, 20.0, 30.0}
    for p in proc.points:
        assert p["flow_g_min"] == pytest.approx(p["weighed_g"] * 60.0 / p["catch_s"])
        # edge-aligned; the catch ends on the cycle at ``end - 1e-9`` or later (run_catch),
        # and the 0.1 s cycle times are sums of floats
        assert 60.0 - 1e-9 <= p["catch_s"] <= 60.0 + 15.0 / p["speed_rpm"] + 0.2
        assert p["weight_source"] == "scale"
    cal = store.calibration(s["calibration_version"])
    assert cal.kind == "discharge" and cal.active
    assert ctx.calibration.discharge.cn_g_min_per_rpm == pytest.approx(s["coef_n"])
    assert ctx.machine.gate_mm == 10.0 and ctx.bench.settings.gate_mm == 10.0  # restored
    assert store.result("R-1").passed


def test_flowmeter_accuracy_shows_the_two_percent(make, store):
    # noise-free: the saturated point's speed is the bench's static speed at 5 V
    proc, ctx = make("flowmeter-accuracy",
                     settings=GranularBenchSettings(hopper_kg=5000.0, **noise.OFF))
    run(proc, ctx)
    assert proc.state == "done", proc.message
    s = proc.summary()
    assert [p["speed"] for p in s["points"]] == [3, 11, 19, 27, 35, 43, 50, 58]
    for p in s["points"]:
        # |G4 - 1.02 G4| / (1.02 G4) = 1.96 %, with edge-aligned counts within ~0.4 %
        assert p["error_pct"] == pytest.approx(100 * (1 - 1 / BIAS), abs=0.4), p
    assert s["error_mean_pct"] == pytest.approx(1.96, abs=0.15)
    assert s["error_min_pct"] <= s["error_mean_pct"] <= s["error_max_pct"]
    first, last = s["points"][0], s["points"][-1]
    assert "lowest reachable" in first["note"] and first["speed_rpm"] == pytest.approx(3.25,
                                                                                      abs=0.1)
    assert "not reachable on this bench" in last["note"]
    assert last["speed_rpm"] == pytest.approx(15.71 * 0.985 * 5 - 20.32, abs=0.1)
    assert s["passed"] and store.result("R-1").passed


def test_constant_speed_full_test_is_fast_and_shows_theta_98(make, store):
    proc, ctx = make("constant-speed")
    t0 = time.perf_counter()
    run(proc, ctx)
    wall_s = time.perf_counter() - t0
    assert proc.state == "done", proc.message
    assert wall_s < 20.0, f"full constant-speed test took {wall_s:.1f} s of wall time"
    s = proc.summary()
    assert len(s["points"]) == 6 * 3 * 3
    assert s["theta_mean_pct"] == pytest.approx(98.0, abs=0.3)
    assert 97.0 < s["theta_min_pct"] <= s["theta_max_pct"] < 99.0
    assert s["cv_pct"] < 1.0 and s["passed"] and not s["reasons"]
    assert len(s["settings"]) == 18 and all(x["n"] == 3 for x in s["settings"])
    assert s["limits"]["cv_max_pct"] == 7.8 and "NY/T 1003" in s["limits"]["cv_max_source"]
    for p in proc.points:
        assert p["catch_s"] == pytest.approx(60.0)  # no edge alignment: exactly 1 min
        assert p["target_g"] == pytest.approx(p["target_g_min"])
    rates = {(p["speed_kmh"], p["target_g_min"]): p["rate_kg_ha"] for p in proc.points}
    # Q = 0.6 q / (k_v V B): the rate falls with speed so the flow stays on target
    assert rates[(2.0, 251.0)] == pytest.approx(rates[(1.0, 251.0)] / 2)
    assert rates[(1.0, 251.0)] == pytest.approx(0.6 * 251.0 / (1.05 * 1.0 * 0.6))
    assert store.result("R-1").passed
    assert ctx.catches == 54


def test_constant_speed_fails_below_the_theta_limit(make):
    proc, ctx = make("constant-speed", {"speeds_kmh": [3], "targets_g_min": [719],
                                        "repetitions": 2, "catch_s": 10,
                                        "theta_min_pct": 99.0})
    run(proc, ctx)
    s = proc.summary()
    assert proc.state == "done" and not s["passed"]
    assert any("theta below 99 %" in r for r in s["reasons"])


def test_single_repetition_cannot_judge_the_cv(make):
    proc, ctx = make("constant-speed", {"speeds_kmh": [3], "targets_g_min": [251],
                                        "repetitions": 1, "catch_s": 10})
    run(proc, ctx)
    assert not proc.summary()["passed"]
    assert any("at least 2 repetitions" in r for r in proc.summary()["reasons"])


def test_unreachable_targets_are_refused_at_startup(make):
    proc, ctx = make("constant-speed", {"targets_g_min": [2000]})
    with pytest.raises(ValueError, match=r"targets_g_min: target 2000.0 g/min"):
        proc.startup(ctx)
    proc, ctx = make("calibrate-discharge", {"speeds_rpm": [11, 70]}, run_id="R-2")
    with pytest.raises(ValueError, match=r"speeds_rpm: speeds_rpm value 70 r/min needs"):
        proc.startup(ctx)
    proc, ctx = make("constant-speed", {"speeds_kmh": [0.2, 3]}, run_id="R-3")
    with pytest.raises(ValueError, match=r"speeds_kmh values must be >= machine.min_speed_kmh"):
        proc.startup(ctx)
    assert proc.state == "failed" and ctx.mode == ("stop",)  # nothing was commanded


def test_the_fake_implements_the_protocol(make):
    _, ctx = make("constant-speed")
    assert isinstance(ctx, ProcedureContext)
    assert isinstance(ctx.request_weight(), WeightRequest)
