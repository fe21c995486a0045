"""The activate request carries the fit the TUI draws (``proposed["fit"]``): the measured
points with their fitted values and residuals, as plain JSON values."""

from __future__ import annotations

import json

import pytest

from tests.app.procedures.fake_ctx import run


def _activate_request(proc, ctx):
    run(proc, ctx, until=lambda p, c: p.awaiting is not None and "activate" in p.awaiting.accepts)
    return proc.awaiting


def test_speed_calibration_sends_its_points_fit_and_residuals(make):
    proc, ctx = make("calibrate-speed", {"stop_search": False})
    fit = _activate_request(proc, ctx).proposed["fit"]
    assert json.loads(json.dumps(fit)) == fit  # plain values only
    assert fit["x"] == {"label": "control voltage Vc", "unit": "V"}
    assert fit["y"] == {"label": "shaft speed n", "unit": "r/min"}
    assert fit["group"] is None
    s = proc.summary()
    assert fit["r2"] == pytest.approx(s["r2"])
    assert [(p["x"], p["y"], p["fitted"], p["residual"]) for p in fit["points"]] == [
        (r["voltage_v"], r["speed_rpm"], r["fitted_rpm"], r["residual_rpm"])
        for r in s["points"]]
    for p in fit["points"]:
        assert p["y"] - p["fitted"] == pytest.approx(p["residual"], abs=1e-9)
        assert p["y"] == pytest.approx(s["slope"] * p["x"] + s["intercept"] + p["residual"])
        assert p["outlier"] is False and p["group"] is None


def test_discharge_calibration_sends_a_group_per_gate(make):
    proc, ctx = make("calibrate-discharge", {"speeds_rpm": [11, 30, 50], "gates_mm": [10, 30],
                                             "catch_s": 10}, machine=None)
    fit = _activate_request(proc, ctx).proposed["fit"]
    assert json.loads(json.dumps(fit)) == fit
    assert fit["x"] == {"label": "shaft speed n", "unit": "r/min"}
    assert fit["y"] == {"label": "discharge q", "unit": "g/min"}
    assert fit["group"] == {"label": "gate L", "unit": "mm"}
    assert [p["group"] for p in fit["points"]] == [10.0] * 3 + [30.0] * 3
    s = proc.summary()
    for p, point in zip(fit["points"], proc.points, strict=True):
        assert p["x"] == point["speed_rpm"] and p["y"] == point["flow_g_min"]
        assert p["fitted"] == pytest.approx(s["intercept"] + s["coef_n"] * p["x"]
                                            + s["coef_l"] * p["group"])
