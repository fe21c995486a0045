"""calibration_diff, stored coefficient round trip, outlier flags, events."""

from __future__ import annotations

import dataclasses
import json

import pytest

from app.engine.procedures import ProcedureEvent, apply_coefficients, calibration_diff
from app.engine.procedures.calibration_save import flag_outliers
from control.calibration import PAPER_CALIBRATION, DischargeFit, fit_speed_voltage

BIASED = dataclasses.replace(PAPER_CALIBRATION, discharge=DischargeFit(
    -28.909 * 1.02, 26.0226 * 1.02, 1.1075 * 1.02, 0.999))


def test_diff_shows_old_new_and_the_meaning_at_the_target():
    d = calibration_diff(PAPER_CALIBRATION, BIASED, 719.0, 10.0)
    rows = {r["name"]: r for r in d["coefficients"]}
    assert rows["cn_g_min_per_rpm"]["change_pct"] == pytest.approx(2.0)
    assert rows["slope_rpm_per_v"]["change"] == 0.0
    assert d["at"] == {"flow_g_min": 719.0, "gate_mm": 10.0}
    assert d["old"]["reachable"] and d["new"]["reachable"]
    assert d["new"]["speed_rpm"] < d["old"]["speed_rpm"]  # more per turn: turn slower
    # the old settings on a rig the new calibration describes deliver ~2 % too much
    assert d["delivered_error_pct"] == pytest.approx(2.0, abs=0.05)
    assert d["range"]["new"]["max_flow_g_min"] > d["range"]["old"]["max_flow_g_min"]
    json.dumps(d, allow_nan=False)


def test_diff_reports_an_unreachable_target_and_refuses_bad_input():
    d = calibration_diff(PAPER_CALIBRATION, BIASED, 2000.0, 10.0)
    assert not d["old"]["reachable"] and "needs" in d["old"]["reason"]
    with pytest.raises(ValueError, match="at_flow_g_min must be > 0 g/min"):
        calibration_diff(PAPER_CALIBRATION, BIASED, 0, 10.0)
    with pytest.raises(ValueError, match="gate_mm must be > 0 mm"):
        calibration_diff(PAPER_CALIBRATION, BIASED, 100, -1)
    with pytest.raises(ValueError, match="new must be a Calibration"):
        calibration_diff(PAPER_CALIBRATION, {"slope": 1}, 100, 10)


def test_apply_coefficients_round_trip():
    cal = apply_coefficients(PAPER_CALIBRATION, "speed", {
        "slope_rpm_per_v": 15.47, "intercept_rpm": -20.3, "r2": 0.9999, "stop_voltage_v": 1.5},
        version="7")
    assert cal.speed.slope_rpm_per_v == 15.47 and cal.version == "7"
    assert cal.discharge == PAPER_CALIBRATION.discharge
    with pytest.raises(ValueError, match="coefficient cl_g_min_per_mm must be a number"):
        apply_coefficients(PAPER_CALIBRATION, "discharge", {"c0_g_min": 1, "cn_g_min_per_rpm": 2,
                                                            "r2": 1})
    with pytest.raises(ValueError, match="kind must be"):
        apply_coefficients(PAPER_CALIBRATION, "gate", {})


def test_external_studentised_residuals_flag_a_single_gross_outlier():
    v = [5.0, 4.5, 4.0, 3.5, 3.0, 2.5, 2.0, 1.5]
    n = [15.47 * x - 20.32 for x in v]
    n[4] += 6.0
    fit = fit_speed_voltage(v, n).fit
    assert max(abs(r) for r in fit.standardised_residuals) < 2.5  # internal: capped at sqrt(6)
    t, flags = flag_outliers(fit, 2.5, 0.5)
    assert flags == [False] * 4 + [True] + [False] * 3
    assert flag_outliers(fit, 2.5, 10.0)[1] == [False] * 8  # residual below the floor


def test_event_log_record_is_json_for_points_and_results_only():
    e = ProcedureEvent("R-1", "constant-speed", "point", "running", "x", 0.5, "stored",
                       {"point_key": "k", "repetition": 1, "data": {"a": 1.5}})
    assert json.loads(e.log_record()) == {"point": {"point_key": "k", "repetition": 1,
                                                    "data": {"a": 1.5}}}
    assert ProcedureEvent("R-1", "x", "progress", "running", "", 0.1).log_record() is None
    assert e.to_dict()["kind"] == "point"
