"""Flowmeter-accuracy repetition statistics per speed (issue 12, item 7): mean, SD and CV
of the weighed discharge, by hand calculation."""

from __future__ import annotations

import pytest

from app.engine.procedures.flowmeter import FlowmeterAccuracyOptions, summarize_flowmeter


def point(speed: float, rep: int, weighed_g: float, error_pct: float) -> dict:
    return {"type": "flowmeter", "speed": speed, "speed_rpm": speed, "repetition": rep,
            "measured_g": weighed_g, "weighed_g": weighed_g, "error_pct": error_pct,
            "note": None, "catch_s": 30.0}


def test_per_speed_mean_sd_and_cv():
    opts = FlowmeterAccuracyOptions(speeds_rpm=(11.0, 19.0), repetitions=3)
    pts = [point(11.0, 1, 100.0, 1.0), point(11.0, 2, 102.0, 2.0), point(11.0, 3, 104.0, 3.0),
           point(19.0, 1, 200.0, 0.5)]
    s = summarize_flowmeter(pts, opts)
    first, second = s["speeds"]
    # q = 2 m (30 s catches): 200, 204, 208 g/min; sample SD 4, CV 4/204
    assert first["speed"] == 11.0 and first["n"] == 3
    assert first["flow_mean_g_min"] == pytest.approx(204.0)
    assert first["flow_sd_g_min"] == pytest.approx(4.0)
    assert first["flow_cv_pct"] == pytest.approx(400.0 / 204.0)
    assert first["error_mean_pct"] == pytest.approx(2.0)
    assert second["n"] == 1 and second["flow_sd_g_min"] is None and second["flow_cv_pct"] is None
