"""``fertibench compare-bench``: the JSON shape through an engine at --time-scale max, and
every bad input refused on one line naming the option (or field) and its range, before
an engine is started."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from app.engine.paths import read_running
from app.engine.procedures import options_for
from app.engine.procedures.compare_summary import METRIC_KEYS


def test_json_rows_name_controller_case_and_both_metrics(env, capsys):
    code = main(["compare-bench", "--controllers", "predictive,pid", "--targets", "35",
                 "--hold-s", "6", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["status"] == "completed"
    assert set(out) == {"run_id", "status", "rig", "unit", "rows", "verdict"}
    assert out["rig"] == "granular" and out["unit"] == "r/min"
    assert [(r["controller"], r["case"]) for r in out["rows"]] == [
        ("predictive", "35 r/min"), ("pid", "35 r/min")]
    for r in out["rows"]:
        assert set(r) >= {"controller", "case", "metrics", "truth_metrics", "unreachable"}
        assert list(r["metrics"]) == list(METRIC_KEYS) == list(r["truth_metrics"])
        assert r["unreachable"] is None
    assert out["verdict"]["per_case"][0]["case"] == "35 r/min"
    assert out["verdict"]["overall"] in ("predictive", "pid")
    assert read_running("default") is None  # the engine it started is gone
    code = main(["report", out["run_id"], "--format", "json"])
    report = json.loads(capsys.readouterr().out)
    assert code == 0 and report["procedure"] == "compare-bench"


def one_line_error(capsys, *argv: str) -> str:
    code = main(list(argv))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


@pytest.mark.parametrize(("argv", "says"), [
    (["--controllers", "fuzzy"], "--controllers must name pid, paper-table2, predictive on "
                                 "the granular rig, got 'fuzzy'"),
    (["--controllers", "bp-pid"], "--controllers must name pid, paper-table2, predictive"),
    (["--controllers", "pid,pid"], "--controllers must not repeat a name"),
    (["--controllers", "pid,"], "--controllers must be a comma-separated list"),
    (["--targets", "0.2"], "--targets values must be within [0.5, 100] r/min on the "
                           "granular rig, got '0.2'"),
    (["--targets", "nan"], "--targets values must be within [0.5, 100] r/min"),
    (["--targets", "35,35"], "--targets must list 1 to 12 distinct values"),
    (["--hold-s", "1"], "--hold-s must be within [2, 600] s on the granular rig, got '1'"),
    (["--hold-s", "inf"], "--hold-s must be within [2, 600] s"),
    (["--rig", "liquid", "--hold-s", "5"], "--hold-s must be within [10, 1200] s on the "
                                           "liquid rig, got '5'"),
    (["--rig", "liquid", "--targets", "1.0"], "--targets values must be within [0.01, 1) "
                                              "m³/h (below the pump limit) on the liquid rig"),
    (["--rig", "liquid", "--controllers", "predictive"], "--controllers must name pid, "
                                                         "pid-positional, bp-pid, ba-bp-pid on "
                                                         "the liquid rig"),
    (["--time-scale", "50"], "--time-scale"),
])
def test_bad_input_names_the_option_and_range(env, capsys, argv, says):
    assert says in one_line_error(capsys, "compare-bench", *argv)
    assert read_running("default") is None


def test_rig_disagreeing_with_the_config_is_refused(env, capsys, tmp_path):
    cfg = tmp_path / "granular.toml"
    cfg.write_text('[bench]\nrig = "granular"\n')
    line = one_line_error(capsys, "compare-bench", "--config", str(cfg), "--rig", "liquid")
    assert "--rig liquid: the config" in line and "granular rig (bench.rig)" in line


@pytest.mark.parametrize(("options", "says"), [
    ({"speed_hold_s": 1.0}, "options.speed_hold_s: must be within [2, 600] s, got 1.0"),
    ({"flow_hold_s": 2000}, "options.flow_hold_s: must be within [10, 1200] s, got 2000"),
    ({"rest_s": 0.5}, "options.rest_s: must be within [1, 120] s, got 0.5"),
    ({"band_pct": 20}, "options.band_pct: must be within [0.5, 10] %, got 20"),
    ({"speeds_rpm": [50, 200]}, "options.speeds_rpm: values must be within [0.5, 100] r/min, "
                                "got 200.0 at index 1"),
    ({"flows_m3_h": []}, "options.flows_m3_h: must list 1 to 12 values, got 0"),
    ({"controllers": ["pid", "x"]}, "options.controllers: must name ba-bp-pid, bp-pid, "
                                    "paper-table2, pid, pid-positional, predictive, got 'x' "
                                    "at index 1"),
    ({"controllers": "pid"}, "options.controllers: must be an array, got 'pid'"),
    ({"rest_s": 30, "rest_timeout_s": 20}, "options.rest_timeout_s: must be >= rest_s = 30 s, "
                                           "got 20"),
    ({"hold": 3}, "options.hold: unknown key"),
])
def test_procedure_options_name_the_field(options, says):
    with pytest.raises(ValueError) as exc:
        options_for("compare-bench", options)
    assert says in str(exc.value)
