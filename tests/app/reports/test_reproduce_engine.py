"""``reproduce --engine``: compare-bench's rows become the granular section's table of
the paper's controllers through the engine (values as the rows give them)."""

from __future__ import annotations

from app.commands.reproduce import with_engine_table
from app.reports.paper_engine import ENGINE_COLUMNS, engine_table
from app.reports.reproduce import PaperTable, Reproduction, Section

ROWS = [
    {"controller": "paper-table2", "target": 6.5, "unreachable": None,
     "truth_metrics": {"settling_time_s": None, "overshoot_pct": 512.9,
                       "steady_state_error": -11.02, "itae": 1850.04}},
    {"controller": "predictive", "target": 50.0, "unreachable": None,
     "truth_metrics": {"settling_time_s": 1.9, "overshoot_pct": 0.4,
                       "steady_state_error": 0.0041, "itae": 33.51}},
    {"controller": "pid", "target": 3.0, "unreachable": "3 r/min needs 1.484 V < 1.5 V",
     "truth_metrics": None},
]


def test_engine_table_rows():
    t = engine_table(ROWS)
    assert t.id == "granular-engine" and tuple(t.columns) == ENGINE_COLUMNS
    assert t.rows[0][:6] == ["paper-table2", "6.5", "not within the hold", "512.90", "-11.020",
                             "1850.0"]
    assert t.rows[1][:6] == ["predictive", "50", "1.9 s", "0.40", "0.004", "33.5"]
    assert t.rows[2][2] == "unreachable" and "1.484 V" in t.rows[2][6]


def test_the_table_joins_the_granular_section_only():
    empty = PaperTable("x", "x", [["a", "b", "c", "d", "e"]])
    rep = Reproduction(0, [Section("granular", "G", [], [empty], []),
                           Section("liquid", "L", [], [empty], [])], [], {})
    out = with_engine_table(rep, ROWS)
    assert [t.id for t in out.sections[0].tables] == ["x", "granular-engine"]
    assert [t.id for t in out.sections[1].tables] == ["x"]
