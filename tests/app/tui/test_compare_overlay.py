"""F5 with compare-bench: its options as fields (the controllers a comma list of names)
and the overlay of the controllers' responses to the latest case."""

from __future__ import annotations

from app.tui.procedures.model import (
    OPTION_FIELDS,
    build_options,
    check_option,
    table_columns,
    table_row,
)
from app.tui.procedures.overlay import overlay_rows, render_overlay


def _row(controller: str, target: float, values: list[float], truth: bool = True) -> dict:
    t = [0.5 * i for i in range(len(values))]
    return {"type": "compare_step", "controller": controller, "target": target,
            "case": f"{target:g} r/min", "unit": "r/min", "unreachable": None,
            "metrics": {"rise_time_s": 1.0, "settling_time_s": 2.0, "overshoot_pct": 3.0,
                        "itae": 40.0},
            "truth_metrics": {"rise_time_s": 1.5, "settling_time_s": 2.5,
                              "overshoot_pct": 1.0, "itae": 20.0} if truth else None,
            "trace": {"t_s": t, "measured": values,
                      "truth": values if truth else [None] * len(values)}}


def test_the_options_are_fields_checked_with_the_engines_rules():
    spec = {s.key: s for s in OPTION_FIELDS["compare-bench"]}
    assert build_options("compare-bench", {"controllers": "pid, predictive",
                                           "speeds_rpm": "50, 6.5", "speed_hold_s": "10"}) == {
        "controllers": ["pid", "predictive"], "speeds_rpm": [50.0, 6.5], "speed_hold_s": 10.0}
    assert build_options("compare-bench", {"controllers": ""}) == {"controllers": []}
    assert "options.controllers: must name" in check_option("compare-bench",
                                                            spec["controllers"], "fuzzy")
    assert "options.speed_hold_s: must be within [2, 600] s" in check_option(
        "compare-bench", spec["speed_hold_s"], "1")


def test_the_table_shows_the_truths_metrics_or_why_a_case_did_not_run():
    assert [c[0] for c in table_columns("compare-bench")][:3] == ["row", "rep", "case"]
    assert table_row("compare-bench", _row("pid", 50.0, [0.0, 50.0])) == [
        "50 r/min", "1.50", "2.5", "1.0", "20", "on the truth"]
    assert table_row("compare-bench", _row("pid", 50.0, [0.0, 50.0], truth=False))[-1] == \
        "measured"
    gone = {**_row("pid", 3.0, [0.0]), "unreachable": "3 r/min needs 1.48 V",
            "metrics": None, "truth_metrics": None, "trace": None}
    assert table_row("compare-bench", gone) == ["3 r/min", "—", "—", "—", "—",
                                                "unreachable: 3 r/min needs 1.48 V"]


def test_the_overlay_draws_every_controller_of_the_latest_case():
    rows = [_row("pid", 50.0, [0.0, 25.0, 50.0, 50.0]),
            _row("pid", 6.5, [0.0, 3.0, 6.5, 6.5]),
            _row("predictive", 6.5, [0.0, 6.0, 6.5, 6.5])]
    latest = overlay_rows(rows)
    assert [r["controller"] for r in latest] == ["pid", "predictive"]
    text = render_overlay(latest, 60, 10)
    lines = text.plain.split("\n")
    assert len(lines) == 10
    assert lines[-2].startswith("0 s") and lines[-2].rstrip().endswith("1.5 s")
    assert "step to 6.5 r/min (truth)" in lines[-2]
    assert lines[-1] == "━ pid  ━ predictive  ┄ target"
    styles = {span.style for span in text.spans}
    assert {"cyan", "magenta"} <= styles  # one colour per controller
    assert any(ch != " " and 0x2800 <= ord(ch) <= 0x28FF for ch in "".join(lines[:-2]))
    assert render_overlay([], 60, 10).plain == "responses: no step done yet"
