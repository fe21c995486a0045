"""render_from_log: the cycle log alone rebuilds the report the store gives."""

from __future__ import annotations

import json

import pytest

from app.engine.recorder import Column, CycleRecorder, read_cycle_log
from app.reports import render, render_from_log
from tests.app.reports.conftest import SAMPLES


@pytest.mark.parametrize("kind", list(SAMPLES))
def test_round_trip_matches_the_store(samples, kind):
    sample = samples[kind]
    from_store = json.loads(render(*sample.inputs(), read_cycle_log(sample.log_path), "json"))
    from_log = json.loads(render_from_log(sample.log_path, "json"))
    for key in ("summary", "tables", "points", "verdict", "procedure", "summary_items"):
        assert from_log[key] == from_store[key], key
    differs = {k for k in from_store["header"] if from_store["header"][k] != from_log["header"][k]}
    assert differs == {"Ended (UTC)"}  # the log never learns when the run was closed
    html = render_from_log(sample.log_path, "html")
    assert html.count("<svg") == render(*sample.inputs(), read_cycle_log(sample.log_path),
                                        "html").count("<svg")
    assert "&lt;script&gt;" in html and "<script" not in html


def test_logs_without_procedure_meta_are_refused(tmp_path):
    meta = {"started_at": "2025-03-01T08:00:00+00:00", "config_hash": "c",
            "calibration_version": None, "seed": None}
    path = tmp_path / "plain.csv"
    with CycleRecorder(path, [Column("t_s", "s", "time")], "R-9", meta, now_s=lambda: 0.0) as r:
        r.append({"t_s": 0.0})
    with pytest.raises(ValueError, match="no 'kind'"):
        render_from_log(path)
    path2 = tmp_path / "norecord.csv"
    with CycleRecorder(path2, [Column("t_s", "s", "time")], "R-9",
                       {**meta, "kind": "constant-speed"}, now_s=lambda: 0.0) as r:
        r.append({"t_s": 0.0})
    with pytest.raises(ValueError, match="no 'procedure_record' column"):
        render_from_log(path2)
    bad = tmp_path / "bad.csv"
    bad.write_text("hello\n")
    with pytest.raises(ValueError, match="not a fertibench cycle log"):
        render_from_log(bad)


def test_a_log_of_an_unfinished_run_renders_partial(samples, tmp_path):
    sample = samples["constant-speed"]
    meta, columns, rows = read_cycle_log(sample.log_path)
    cut = []
    for r in rows:  # the same log, as if the engine died before the result was stored
        records = [x for x in json.loads(r["procedure_record"] or "[]") if "result" not in x]
        cut.append({**r, "procedure_record": json.dumps(records) if records else None})
    run_id = meta.pop("run_id")
    path = tmp_path / "partial.csv"
    with CycleRecorder(path, columns, run_id, meta, now_s=lambda: 0.0) as rec:
        for r in cut:
            rec.append(r)
    doc = json.loads(render_from_log(path, "json"))
    assert doc["verdict"]["partial"] and not doc["verdict"]["passed"]
    assert doc["header"]["Status"] == "incomplete"
    assert doc["summary"]["theta_mean_pct"] == pytest.approx(
        json.loads(render_from_log(sample.log_path, "json"))["summary"]["theta_mean_pct"])
