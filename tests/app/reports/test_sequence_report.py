"""The sequence report: its steps with the metrics (measured and true) in a table per step
kind, the plots of the run with the steps shaded, a partial report of an aborted run."""

from __future__ import annotations

import json

from app.reports import render

OPTIONS = {"source": "s.toml", "steps": [
    {"speed_rpm": 30.0, "hold_s": 2.0, "label": "up"},
    {"voltage_v": 3.0, "hold_s": 2.0},
    {"rate_kg_ha": 200.0, "hold_s": 2.0, "speed_trace": {
        "source": "tr.csv", "t_s": [0.0, 2.0], "speed_kmh": [3.0, 5.0]}},
]}
RUN = {"id": "sequence-1", "kind": "sequence", "rig": "granular", "status": "aborted",
       "meta": {"procedure_options": OPTIONS, "gate_mm": 10.0}}


def _point(index: int, kind: str, target: float, unit: str, metrics: dict, t0: float) -> dict:
    return {"point_key": f"step:{index}", "repetition": 1, "data": {
        "type": "sequence_step", "index": index, "kind": kind, "label": "", "target": target,
        "unit": unit, "hold_s": 2.0, "initial_rpm": 0.0, "initial_m3_h": None,
        "target_speed_rpm": 30.0 if kind == "speed_rpm" else None, "step_start_s": t0,
        "step_end_s": t0 + 2.0, "metrics": metrics}}


POINTS = [
    _point(1, "speed_rpm", 30.0, "r/min", {
        "rise_time_s": 0.58, "settling_time_s": 0.8, "overshoot_pct": 0.43,
        "steady_state_error": 0.083, "iae": 11.2, "j": 15.9,
        "truth": {"rise_time_s": 0.61, "settling_time_s": 0.9, "overshoot_pct": 0.5,
                  "steady_state_error": 0.07, "iae": 10.0, "j": 14.0}}, 0.0),
    _point(2, "voltage_v", 3.0, "V", {"speed_mean_rpm": 26.43, "speed_std_rpm": 0.185,
                                      "samples": 11}, 2.0),
]
ROWS = [{"t_s": 0.1 * k, "shaft_speed_rpm": min(30.0, 3.0 * k), "true_shaft_speed_rpm": 29.0,
         "target_speed_rpm": 30.0, "speed_kmh": 0.0, "procedure_record": None}
        for k in range(41)]


def test_steps_tables_and_plots():
    md = render(RUN, POINTS, None, ({}, [], ROWS), "md")
    assert "| 1 |  | 30 | r/min | speed\\_rpm | 2 | 0.00 | 30.00 |" in md
    assert "## Step responses (shaft speed toward the target speed)" in md
    assert "| 1 |  | 30 | r/min | 0.58 | 0.80 | 0.43 | +0.083 | 11.2 | 15.9 | 0.61 | 0.90 |" in md
    assert "## Voltage holds (speed over the hold's second half)" in md
    assert "| 2 |  | 3 | V | 26.430 | 0.185 | – | – |" in md
    assert "Speed-trace tracking" not in md  # step 3 never ran
    assert "1 step(s) not done" in md and "| Steps done | 2 |  |" in md
    html = render(RUN, POINTS, None, ({}, [], ROWS), "html")
    assert "Sequence: shaft speed against time (steps shaded)" in html
    # ours and the generic whole-run shaft speed; no ground-speed chart: the trace step
    # (step 3) never ran
    assert html.count("<svg") == 2 and "Ground speed fed to auto mode" not in html
    data = json.loads(render(RUN, POINTS, None, None, "json"))
    assert data["summary"]["steps_planned"] == 3 and len(data["summary"]["steps"]) == 2
