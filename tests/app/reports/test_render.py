"""Report content, escaping, determinism and the four formats."""

from __future__ import annotations

import csv
import io
import json
import re

import pytest

from app.engine.procedures import create, options_for, run_meta
from app.engine.recorder import read_cycle_log
from app.reports import FORMATS, render
from tests.app.procedures.fake_ctx import FakeContext, run
from tests.app.reports.conftest import MATERIAL, SAMPLES

KINDS = list(SAMPLES)


def _render(sample, fmt, with_log=True):
    log = read_cycle_log(sample.log_path) if with_log else None
    return render(*sample.inputs(), log, fmt)


@pytest.mark.parametrize("kind", KINDS)
def test_html_is_one_escaped_printable_file(samples, kind):
    html = _render(samples[kind], "html")
    assert html.startswith("<!DOCTYPE html>") and html.endswith("</html>\n")
    assert "<script" not in html.lower()  # the material is text, and there are no scripts
    assert "&lt;script&gt;alert(1)&lt;/script&gt; &amp; &quot;urea&quot; | 46 %" in html
    assert "@media print" in html and "Content-Security-Policy" in html
    assert not re.search(r"\b(src|href)=", html)  # nothing loaded from anywhere
    for text in ("granular", "cfg-sample", "0.1.0", samples[kind].run_id, "2025-03-01T08:",
                 "A. Tester *lead*", "PASSED", "completed"):
        assert text in html, text
    assert "NOT PASSED" not in html
    assert html.count("<svg") >= 3 and html.count("<svg") == html.count("</svg>")


def test_procedure_specific_content(samples):
    speed = _render(samples["calibrate-speed"], "html")
    assert "Stop-threshold search" in speed and "15.47" in speed and "Stop voltage" in speed
    assert "fit n = 15.47" in speed and "Residuals of the n(Vc) fit" in speed
    discharge = _render(samples["calibrate-discharge"], "html")
    assert "standard error" in discharge and "gate 30 mm" in discharge
    flow = _render(samples["flowmeter-accuracy"], "html")
    assert "lowest reachable" in flow and "not reachable on this bench" in flow
    assert "Hall-derived (measured) against weighed mass" in flow
    assert "n:27 #1: flow during the catch" in flow
    const = _render(samples["constant-speed"], "html")
    assert "θ" in const and "NY/T 1003 default" in const and "Repetition statistics" in const


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("fmt", FORMATS)
def test_output_is_deterministic(samples, kind, fmt):
    assert _render(samples[kind], fmt) == _render(samples[kind], fmt)


def test_markdown_escapes_table_breakers_and_html(samples):
    md = _render(samples["flowmeter-accuracy"], "md")
    assert "&lt;script&gt;alert(1)&lt;/script&gt; &amp; \"urea\" \\| 46 %" in md
    assert "A. Tester \\*lead\\*" in md
    assert "<script" not in md
    assert re.search(r"\| Mean error \| [12]\.\d\d \| % \|", md)
    rows = [line for line in md.splitlines() if line.startswith("| 27 |")]
    # the run (ten columns) and its repetition statistics (six): nothing split a cell
    assert sorted(line.count(" | ") for line in rows) == [5, 9]


def test_csv_has_a_comment_header_then_one_row_per_point(samples):
    text = _render(samples["constant-speed"], "csv")
    comments = [x for x in text.splitlines() if x.startswith("#")]
    assert "# Verdict: PASSED" in comments
    assert any(re.match(r"# Mean θ: 9[78]\.\d\d %", c) for c in comments)
    rows = list(csv.DictReader(io.StringIO("\n".join(
        x for x in text.splitlines() if not x.startswith("#")))))
    assert len(rows) == 4 and {r["target_g_min"] for r in rows} == {"719.0"}
    assert all(95.0 < float(r["theta_pct"]) < 100.0 for r in rows)


@pytest.mark.parametrize("kind, keys", [
    ("calibrate-speed", {"slope", "intercept", "r2", "stop_voltage_v", "points", "residuals"}),
    ("calibrate-discharge", {"intercept", "coef_n", "coef_l", "r2", "std_errors"}),
    ("flowmeter-accuracy", {"points", "error_max_pct", "error_mean_pct", "error_min_pct"}),
    ("constant-speed", {"points", "theta_mean_pct", "theta_min_pct", "theta_max_pct", "cv_pct",
                        "passed"}),
])
def test_json_carries_the_summary_keys(samples, kind, keys):
    doc = json.loads(_render(samples[kind], "json"))
    assert doc["format"] == "fertibench-report" and doc["procedure"] == kind
    assert keys <= set(doc["summary"])
    assert doc["header"]["Material"] == MATERIAL  # raw in JSON: escaping is the viewer's job
    assert doc["verdict"] == {"passed": True, "partial": False, "reasons": []}
    assert len(doc["points"]) == len(samples[kind].store.points(samples[kind].run_id))


def test_flowmeter_points_in_the_summary(samples):
    pts = json.loads(_render(samples["flowmeter-accuracy"], "json"))["summary"]["points"]
    assert [p["speed"] for p in pts] == [3, 27, 58]
    assert {"speed", "measured_g", "weighed_g", "error_pct"} <= set(pts[0])


def test_report_without_log_has_no_traces(samples):
    with_log = _render(samples["flowmeter-accuracy"], "html")
    without = _render(samples["flowmeter-accuracy"], "html", with_log=False)
    assert without.count("<svg") == 2 < with_log.count("<svg")


def test_partial_report_of_an_aborted_run(store_and_dir):
    store, _ = store_and_dir
    kind = "constant-speed"
    store.create_run("A-1", kind, rig="granular", config_hash="c",
                     meta=run_meta(kind, options_for(kind, SAMPLES[kind])))
    proc = create(kind, store, "A-1")
    ctx = FakeContext(store)
    run(proc, ctx, until=lambda p, c: len(p.points) == 1)
    proc.abort()
    proc.shutdown(ctx, "aborted")
    store.end_run("A-1", proc.run_status)
    html = render(store.run("A-1"), store.points("A-1"), store.result("A-1"), None, "html")
    assert "No stored result" in html and "NOT PASSED" in html and "aborted" in html
    assert "3 of 4 run(s) missing" in html
    md = render(store.run("A-1"), store.points("A-1"), None, None, "md")
    assert "**NOT PASSED**" in md


def test_bad_format_and_kind(samples, store_and_dir):
    with pytest.raises(ValueError, match="format must be one of html, md, csv, json"):
        render(*samples["constant-speed"].inputs(), None, "pdf")
    store, _ = store_and_dir
    store.create_run("M-1", "manual", rig="granular", config_hash="c")
    with pytest.raises(ValueError, match="reports exist for calibrate-speed"):
        render(store.run("M-1"), [], None, None, "html")


@pytest.fixture
def store_and_dir(tmp_path):
    from app.engine.store import Store

    with Store(tmp_path / "db.sqlite") as s:
        yield s, tmp_path
