"""The ``compare-bench`` arithmetic (metrics of a row, the verdict) against hand-computed
values, and its report: golden Markdown/HTML of a synthetic liquid run, one overlay plot
and one paper-layout table per setpoint.

Regenerate the golden files after an intended change with
``FERTIBENCH_REGEN_SAMPLES=1 .venv/bin/pytest tests/app/reports/test_compare_report.py``.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from app.engine.procedures import options_for, run_meta
from app.engine.procedures.compare_summary import (
    CRITERION,
    decimate,
    row_metrics,
    summarize_compare,
    verdict,
)
from app.reports import render

SAMPLES = Path(__file__).parent / "samples"
REGENERATE = os.environ.get("FERTIBENCH_REGEN_SAMPLES") == "1"


def test_row_metrics_of_a_ramp_are_the_hand_computed_ones():
    # y = r * min(t / 2, 1) sampled every 0.1 s for 10 s: 10 % at 0.2 s, 90 % at 1.8 s;
    # in the 2 % band from t = 1.96 s, i.e. the 2.0 s sample; the first maximum at 2.0 s;
    # ITAE = r * int_0^2 t (1 - t/2) dt = r * 2/3, by the trapezoid rule (h = 0.1 s) on
    # this parabola r * (2/3 + (b - a) h^2 f''/12) = r * (2/3 - 0.01/6) = 33.25 exactly.
    t = np.round(np.arange(0.0, 10.0 + 1e-9, 0.1), 10)
    r = 50.0
    m = row_metrics(t, r * np.minimum(t / 2.0, 1.0), r, "granular", 0.02)
    assert m["rise_time_s"] == pytest.approx(1.6, abs=1e-9)
    assert m["peak_time_s"] == pytest.approx(2.0, abs=1e-9)
    assert m["settling_time_s"] == pytest.approx(2.0, abs=1e-9)
    assert m["overshoot_pct"] == 0.0 and m["steady_state_error"] == pytest.approx(0.0)
    assert m["itae"] == pytest.approx(r * (2.0 / 3.0 - 0.01 / 6.0), abs=1e-9)
    assert m["iae"] == pytest.approx(r * 1.0, rel=1e-9)  # int_0^2 (1 - t/2) dt = 1
    # the liquid rig's j is the paper's rectangle-sum ITAE (L31): itae + |e_N| N T^2 / 2
    liq = row_metrics(t, 0.6 * np.minimum(t / 2.0, 1.0), 0.6, "liquid", 0.02)
    assert liq["j"] == pytest.approx(liq["itae"], abs=1e-9)  # e_N = 0 here


def _row(controller: str, target: float, itae: float | None, settles: bool,
         truth: bool = True) -> dict:
    m = None if itae is None else {"itae": itae, "settling_time_s": 3.0 if settles else None}
    return {"controller": controller, "target": target, "metrics": m,
            "truth_metrics": m if truth else None}


def test_verdict_ranks_settled_before_unsettled_then_by_itae():
    rows = [_row("a", 50.0, 5.0, True), _row("b", 50.0, 3.0, False), _row("c", 50.0, 4.0, True),
            _row("a", 6.5, 1.0, True), _row("b", 6.5, 2.0, True), _row("c", 6.5, None, False),
            _row("a", 3.0, None, False), _row("b", 3.0, None, False),
            _row("c", 3.0, None, False)]
    v = verdict(rows, ["a", "b", "c"], [50.0, 6.5, 3.0], "granular")
    assert [c["ranking"] for c in v["per_case"]] == [["c", "a", "b"], ["a", "b"], []]
    assert [c["best"] for c in v["per_case"]] == ["c", "a", None]
    # a and c win one case each; a's mean rank (2 + 1) / 2 = 1.5 beats c's 1 / 1? no:
    # c ran one case at rank 1 (mean 1.0), a two at ranks 2 and 1 (mean 1.5): c wins
    assert v["wins"] == {"a": 1, "b": 0, "c": 1} and v["overall"] == "c"
    assert v["criterion"] == CRITERION and v["per_case"][0]["basis"] == "truth"
    measured_only = verdict([_row("a", 1.0, 2.0, True, truth=False)], ["a"], [1.0], "liquid")
    assert measured_only["per_case"][0]["basis"] == "measured"


# ----------------------------------------------------------------------- the report
_LAGS = {"pid": 9.0, "bp-pid": 14.0, "ba-bp-pid": 5.0}  # synthetic closed-loop lags [s]


def _response(t: np.ndarray, target: float, lag_s: float, overshoot: float) -> np.ndarray:
    """Dead time 6 s, then a lag with a decaying overshoot bump (synthetic)."""
    s = np.clip(t - 6.0, 0.0, None)
    return target * (1.0 - np.exp(-s / lag_s) + overshoot * (s / lag_s) * np.exp(-s / lag_s))


def liquid_run() -> tuple[dict, list[dict]]:
    options = options_for("compare-bench", {"flow_hold_s": 60.0,
                                            "controllers": ["pid", "bp-pid", "ba-bp-pid"]})
    meta = {**run_meta("compare-bench", options), "software_version": "0.1.0",
            "bench": "bench-1"}
    run = {"id": "C-1", "kind": "compare-bench", "rig": "liquid",
           "started_at": "2025-03-01T08:00:00+00:00", "ended_at": "2025-03-01T08:20:00+00:00",
           "status": "completed", "config_hash": "cfg-sample", "calibration_version": None,
           "seed": 1, "operator": "A. Tester *lead*", "material": "<b>water</b> | 1 %",
           "meta": meta, "log_path": None}
    t = np.round(np.arange(0.0, 60.0 + 1e-9, 0.5), 10)
    points = []
    for c, lag in _LAGS.items():
        for target in (0.3, 0.6, 0.8):
            truth = _response(t, target, lag, 0.3 if c == "pid" else 0.0)
            measured = truth + 0.001 * np.cos(t)  # a deterministic "meter noise"
            data = {"type": "compare_step", "controller": c, "case": f"{target:g} m³/h",
                    "target": target, "unit": "m³/h", "kind": c, "schedule_preset": None,
                    "unreachable": None,
                    "metrics": row_metrics(t, measured, target, "liquid", 0.02),
                    "truth_metrics": row_metrics(t, truth, target, "liquid", 0.02),
                    "controller_record": {"kind": c, "side": "pc"}, "t0_s": 0.0,
                    "hold_s": 60.0, "initial_truth": 0.0,
                    "trace": {"t_s": decimate(t, 2, 3), "measured": decimate(measured, 2),
                              "truth": decimate(truth, 2)}}
            points.append({"point_key": f"cmp:{c}:{target:g}", "repetition": 1,
                           "data": data})
    return run, points


def _digits(text: str) -> str:
    return re.sub(r"-?\d+\.\d+(?:[eE][-+]?\d+)?", lambda m: f"{float(m.group()):.10g}", text)


@pytest.mark.parametrize("fmt", ["md", "html"])
def test_liquid_report_matches_its_golden_file(fmt):
    run, points = liquid_run()
    summary = summarize_compare([p["data"] for p in points], ("pid", "bp-pid", "ba-bp-pid"),
                                (0.3, 0.6, 0.8), "liquid", 0.02)
    text = render(run, points, {"summary": summary, "passed": summary["passed"]}, None, fmt)
    path = SAMPLES / f"compare-bench-liquid.{fmt}"
    if REGENERATE:
        path.write_text(text, encoding="utf-8", newline="")
    assert _digits(path.read_text(encoding="utf-8")) == _digits(text), (
        f"{path.name} differs; regenerate if intended (module doc)")


def test_liquid_report_has_the_papers_layout_and_an_overlay_per_setpoint():
    run, points = liquid_run()
    md = render(run, points, None, None, "md")
    for target, table in ((0.3, 2), (0.6, 3), (0.8, 4)):
        assert f"## Step 0 → {target:g} m³/h (L Table {table} layout)" in md
    # the fastest synthetic lag without overshoot wins every setpoint
    assert "| 0.3 m³/h | ba-bp-pid | truth | ba-bp-pid, pid, bp-pid |" in md
    assert "| Overall best | ba-bp-pid |  |" in md and "τ = 6 s" in md and "11 s" in md
    html = render(run, points, None, None, "html")
    charts = re.findall(r"<svg.*?</svg>", html, re.S)
    assert len(charts) == 3 and all("responses overlaid" in c for c in charts)
    # per chart: 3 controllers x (truth solid + measured dashed), and the target line
    assert [c.count("<polyline") for c in charts] == [6, 6, 6]
    assert [c.count('stroke-dasharray="5 4"') for c in charts] == [3, 3, 3]
    assert "&lt;b&gt;water&lt;/b&gt;" in html and "<b>water" not in html
    # the stored result renders the same tables as the recomputed summary
    opts = options_for("compare-bench", run["meta"]["procedure_options"])
    summary = summarize_compare([p["data"] for p in points], ("pid", "bp-pid", "ba-bp-pid"),
                                (0.3, 0.6, 0.8), "liquid", 0.02)
    stored = render({**run}, points, {"summary": summary, "passed": True}, None, "md")
    assert stored.split("## Summary")[1] == md.split("## Summary")[1]
    assert opts.flow_hold_s == 60.0 and not math.isnan(summary["rows"][0]["metrics"]["itae"])
