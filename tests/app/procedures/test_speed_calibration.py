"""calibrate-speed end to end on the simulated bench (gain 0.985 on the n(Vc) slope)."""

from __future__ import annotations

import pytest

from app.engine.procedures import CalibrateSpeedOptions, options_for
from control.calibration import PAPER_SPEED_FIT
from tests.app.procedures.fake_ctx import auto_operator, run

SIM_SLOPE = PAPER_SPEED_FIT.slope_rpm_per_v * 0.985


def test_finds_the_bench_bias_and_the_stop_voltage(make, store):
    proc, ctx = make("calibrate-speed")
    run(proc, ctx)
    assert proc.state == "done" and proc.run_status == "completed"
    s = proc.summary()
    assert s["slope"] == pytest.approx(SIM_SLOPE, rel=1e-3)
    assert s["intercept"] == pytest.approx(PAPER_SPEED_FIT.intercept_rpm, abs=0.05)
    assert s["r2"] > 0.9999
    assert s["stop_voltage_v"] == pytest.approx(1.5)
    assert [p["turned"] for p in s["stop_search"]] == [True] * 7 + [False]
    assert len(s["points"]) == 8 and all(p["settled"] for p in s["points"])
    assert len(s["residuals"]) == 8 and not s["outliers"] and not s["problems"]
    # saved as a new version, activated only through the confirm step (auto-confirmed)
    cal = store.calibration(s["calibration_version"])
    assert cal.kind == "speed" and cal.active and s["activated"]
    assert cal.coefficients["slope_rpm_per_v"] == pytest.approx(SIM_SLOPE, rel=1e-3)
    assert cal.data["run_id"] == "R-1"
    assert ctx.calibration.speed.slope_rpm_per_v == pytest.approx(SIM_SLOPE, rel=1e-3)
    result = store.result("R-1")
    assert result.passed and {"slope", "intercept", "r2", "stop_voltage_v"} <= set(result.summary)
    assert ctx.mode == ("stop",)  # shutdown stops the motor
    kinds = {e.kind for e in ctx.events}
    assert {"state", "step", "progress", "point", "input", "result"} <= kinds
    assert proc.progress.fraction == 1.0


def test_activation_waits_for_the_confirm_and_can_be_declined(make, store):
    proc, ctx = make("calibrate-speed", {"stop_search": False})
    run(proc, ctx, until=lambda p, c: p.awaiting is not None and "activate" in p.awaiting.accepts)
    req = proc.awaiting
    version = req.proposed["version"]
    assert not store.calibration(version).active  # saved, not yet live
    rows = {r["name"]: r for r in req.proposed["coefficients"]}
    assert rows["slope_rpm_per_v"]["old"] == pytest.approx(15.71)
    assert rows["slope_rpm_per_v"]["change_pct"] == pytest.approx(-1.5, abs=0.1)
    assert req.proposed["new"]["voltage_v"] > req.proposed["old"]["voltage_v"]
    with pytest.raises(ValueError, match="activate must be true or false"):
        proc.submit_input("activate", {"activate": "yes"})
    proc.submit_input("activate", {"activate": False})
    run(proc, ctx)
    assert proc.state == "done"
    assert not store.calibration(version).active
    assert ctx.calibration.speed.slope_rpm_per_v == pytest.approx(15.71)
    assert proc.summary()["activated"] is False
    assert proc.summary()["stop_voltage_v"] is None


def test_tachometer_outlier_needs_an_override_with_a_reason(make, store):
    def tach(proc, ctx):
        req = proc.awaiting
        hall = float(req.prompt.split("Hall says ")[1].split(" r/min")[0])
        return hall + 6.0 if req.point_key == "vc:3.000" else round(hall, 1)

    proc, ctx = make("calibrate-speed", {"speed_source": "tachometer", "stop_search": False})
    run(proc, ctx, operator=auto_operator(tach=tach),
        until=lambda p, c: p.awaiting is not None and "override" in p.awaiting.accepts)
    assert proc.state == "waiting_input"
    problems = proc.awaiting.proposed["problems"]
    assert any("R²" in p for p in problems) and any("3 V" in p for p in problems)
    assert not store.calibrations("speed")  # nothing saved without the override
    for bad in ({"reason": ""}, {"reason": "   "}, {}, {"reason": "a\nb"}, {"why": "x"}):
        with pytest.raises(ValueError, match="reason|unknown field"):
            proc.submit_input("override", bad)
    with pytest.raises(ValueError, match="not expected now"):
        proc.submit_input("weight", {"value": 1})
    proc.submit_input("override", {"reason": "tachometer slipped at 3 V, accepted for now"})
    run(proc, ctx)
    assert proc.state == "done" and not proc.passed()
    cal = store.calibrations("speed")[0]
    assert cal.override_reason == "tachometer slipped at 3 V, accepted for now"
    pts = proc.points
    assert {p["source"] for p in pts} == {"tachometer"}
    assert all(abs(p["hall_speed_rpm"] - p["speed_rpm"]) < 0.1 for p in pts
               if p["voltage_v"] != 3.0)
    assert store.result("R-1").passed is False


def test_tachometer_reading_is_validated(make):
    proc, ctx = make("calibrate-speed", {"speed_source": "tachometer", "voltages_v": [5, 4, 3],
                                         "stop_search": False})
    run(proc, ctx, until=lambda p, c: p.state == "waiting_input")
    for bad, msg in (("fast", "speed_rpm must be a number"), (-1, "within"), (True, "number"),
                     (float("nan"), "within")):
        with pytest.raises(ValueError, match=msg):
            proc.submit_input("tachometer", {"speed_rpm": bad})
    point = proc.submit_input("tachometer", {"speed_rpm": "57.0"})
    assert point["speed_rpm"] == 57.0 and point["source"] == "tachometer"


def test_options_are_validated_strictly(make):
    with pytest.raises(ValueError, match=r"options\.foo: unknown key"):
        options_for("calibrate-speed", {"foo": 1})
    with pytest.raises(ValueError, match=r"voltages_v values must be within \[0.1, 10\] V"):
        CalibrateSpeedOptions(voltages_v=(5.0, 11.0, 3.0))
    with pytest.raises(ValueError, match="must not repeat"):
        CalibrateSpeedOptions(voltages_v=(5.0, 5.0, 3.0))
    with pytest.raises(ValueError, match="settle_band_pct"):
        options_for("calibrate-speed", {"settle_band_pct": 0})
    with pytest.raises(ValueError, match="speed_source"):
        options_for("calibrate-speed", {"speed_source": "laser"})
    proc, ctx = make("calibrate-speed", {"voltages_v": [5.5, 4, 3]})
    with pytest.raises(ValueError, match=r"voltages_v must be within \[0.1, 5\] V"):
        proc.startup(ctx)
    assert proc.state == "failed"
