"""``fertibench sequence``: the example files end to end on the simulated bench, the JSON
shape, an operator wait without --yes aborting and --resume finishing the run, the report,
and bad files refused (exit 2) before an engine is started."""

from __future__ import annotations

import json
from pathlib import Path

from app.cli import main

DOCS = Path(__file__).parents[2] / "docs" / "sequences"


def run_json(capsys, *args) -> tuple[int, dict]:
    code = main(["sequence", *args, "--json"])
    return code, json.loads(capsys.readouterr().out)


def test_field_pass_json_shape_and_report(env, capsys):
    code, out = run_json(capsys, "run", str(DOCS / "field-pass.toml"))
    assert code == 0 and out["status"] == "completed" and out["run_id"].startswith("sequence-")
    assert [(s["index"], s["kind"]) for s in out["steps"]] == [(1, "rate_kg_ha"),
                                                               (2, "rate_kg_ha")]
    assert {"rise_time_s", "settling_time_s", "overshoot_pct", "steady_state_error", "iae",
            "itae", "itse", "j", "truth"} <= set(out["steps"][0]["metrics"])
    trace = out["steps"][1]["metrics"]
    assert {"lag_s", "mean_error_pct", "mean_abs_error_pct", "max_abs_error_pct"} <= set(trace)
    assert trace["truth"]["max_abs_error_pct"] < 5.0  # 72 s pass, 3 -> 7.1 -> 3 km/h
    assert main(["report", out["run_id"], "--format", "html", "--out",
                 str(env / "r.html")]) == 0
    html = (env / "r.html").read_text(encoding="utf-8")
    assert html.count("<svg") >= 2 and "Speed-trace tracking" in html
    assert "Ground speed fed to auto mode" in html and "recorded pass" in html


def test_operator_wait_needs_yes_and_resume_finishes(env, capsys):
    code, out = run_json(capsys, "run", str(DOCS / "steps.toml"))
    assert code == 1 and out["status"] == "aborted"
    assert "re-run with --yes" in out["problem"]
    assert [s["index"] for s in out["steps"]] == [1, 2, 3]  # stored up to the wait
    first = out["steps"]
    code, again = run_json(capsys, "run", "--resume", out["run_id"], "--yes")
    assert code == 0 and again["status"] == "completed" and again["run_id"] == out["run_id"]
    assert [(s["index"], s["kind"]) for s in again["steps"]] == [
        (1, "speed_rpm"), (2, "rate_kg_h"), (3, "voltage_v"), (4, "wait"), (5, "rate_kg_ha")]
    assert again["steps"][:3] == first  # not run again


def test_check_and_bad_input(env, tmp_path, capsys):
    assert main(["sequence", "check", str(DOCS / "steps.toml")]) == 0
    assert "5 step(s), valid" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text("[[step]]\nspeed_rpm = 30\nhold_s = 0\n", encoding="utf-8")
    for action in ("check", "run"):
        assert main(["sequence", action, str(bad)]) == 2
        err = capsys.readouterr().err
        assert "step 1: hold_s must be within [0.5, 3600] s, got 0" in err
    assert main(["sequence", "run"]) == 2
    assert "needs FILE (or --resume RUN_ID)" in capsys.readouterr().err
    assert main(["sequence", "run", "--resume", "nope-1"]) == 2
    assert "unknown run id 'nope-1'" in capsys.readouterr().err
