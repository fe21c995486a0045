"""simulate / tune / compare: JSON contracts, files they write, and one-line errors."""

import csv
import json
import tomllib

import pytest

from app.cli import main
from control.granular import GranularController, minimum_time_bound_s, simulate_granular
from control.metrics import step_metrics
from control.schedule import GainSchedule

METRIC_KEYS = {"rise_time_s", "peak_time_s", "settling_time_s", "overshoot_pct",
               "steady_state_error", "iae", "itae", "itse", "j"}
SIMULATE_KEYS = {"metrics", "bound_s", "rig", "controller", "controller_name", "sensor",
                 "target", "sample_time_s", "horizon_s"}
FAST = ["--generations", "10", "--population", "12", "--iterations", "5",
        "--particles", "4"]


def run_json(capsys, *argv):
    code = main([*argv, "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    return json.loads(out.out)


def run_error(capsys, *argv) -> str:
    code = main(list(argv))
    out = capsys.readouterr()
    assert code == 2
    lines = out.err.strip().splitlines()
    assert len(lines) == 1, out.err
    return lines[0]


# ----------------------------------------------------------------------------- simulate
def test_simulate_defaults_to_what_the_engine_runs(capsys):
    """No --controller: the predictive controller on the Hall sensor model, named."""
    data = run_json(capsys, "simulate", "--target", "35")
    assert set(data) == SIMULATE_KEYS
    assert set(data["metrics"]) == METRIC_KEYS
    assert data["rig"] == "granular" and data["controller"] == "predictive"
    assert data["sensor"] == "hall" and "HALL_DEFAULT" in data["controller_name"]
    assert data["target"] == 35.0 and data["sample_time_s"] == 0.1
    assert data["bound_s"] == pytest.approx(0.9)
    assert data["metrics"]["settling_time_s"] <= 0.9 + 0.3 + 1e-9


def test_simulate_predictive_on_another_plant_and_bad_plants(capsys):
    slow = run_json(capsys, "simulate", "--target", "19", "--plant-gain", "0.95",
                    "--plant-lag", "1.2", "--horizon-s", "20")
    assert abs(slow["metrics"]["steady_state_error"]) < 0.1
    line = run_error(capsys, "simulate", "--target", "19", "--plant-gain", "3")
    assert "--plant-gain must be within [0.5, 1.5]" in line
    line = run_error(capsys, "simulate", "--target", "19", "--controller", "pid",
                      "--plant-lag", "2")
    assert "--plant-lag applies to --controller predictive" in line


def test_simulate_granular_pid_is_named_ideal_sensor(capsys):
    data = run_json(capsys, "simulate", "--target", "35", "--controller", "pid")
    assert data["controller"] == "pid" and data["sensor"] == "ideal"
    assert data["controller_name"] == "pid kp 0.55, ki 0.3/s, kd 0 s, feed-forward, " \
        "ideal sensor"
    assert data["metrics"]["settling_time_s"] <= 0.9 + 0.2 + 1e-9  # DEFAULT_GAINS, FF on


def test_simulate_pid_gains_feedforward_and_csv(capsys, tmp_path):
    path = tmp_path / "traj.csv"
    data = run_json(capsys, "simulate", "--target", "19", "--controller", "pid",
                    "--kp", "1", "--ki", "0.1",
                    "--kd", "0.1", "--no-feedforward", "--horizon-s", "3",
                    "--sample-time-s", "0.05", "--csv", str(path))
    assert data["horizon_s"] == 3.0 and data["sample_time_s"] == 0.05
    rows = list(csv.reader(path.open()))
    assert rows[0] == ["t_s", "target", "measured", "output"]
    assert len(rows) == 1 + 61
    assert float(rows[1][2]) == 0.0 and float(rows[1][1]) == 19.0
    assert 0.0 <= min(float(r[3]) for r in rows[1:]) <= max(float(r[3]) for r in rows[1:]) <= 5


def test_simulate_segmented_defaults_to_paper_table2(capsys):
    data = run_json(capsys, "simulate", "--controller", "segmented", "--target", "6.5",
                    "--no-feedforward")
    assert data["controller"] == "segmented"
    assert data["metrics"]["settling_time_s"] is None  # DOMAIN §4: Table 2 never settles


# ----------------------------------------------------------------------------- tune
@pytest.mark.parametrize("method", ["ga", "pso", "pso-ga"])
def test_tune_single_set_json_and_reproducible(capsys, method):
    a = run_json(capsys, "tune", "--method", method, "--seed", "3", *FAST)
    b = run_json(capsys, "tune", "--method", method, "--seed", "3", *FAST)
    assert a["gains"] == b["gains"] and set(a["gains"]) == {"kp", "ki_per_s", "kd_s"}
    assert {"rig", "method", "seed", "fitness", "feedforward", "target", "gains",
            "fitness_value", "metrics", "bound_s", "evaluations"} <= set(a)
    assert a["fitness"] == "j" and a["feedforward"] is False and a["target"] == 50.0
    assert set(a["metrics"]) == METRIC_KEYS


def test_tune_segmented_out_round_trips_through_simulate(capsys, tmp_path):
    out = tmp_path / "schedule.toml"
    data = run_json(capsys, "tune", "--method", "segmented", "--seed", "7", "--out", str(out),
                    "--runs", "1", *FAST)
    assert data["fitness"] == "j" and data["feedforward"] is True
    assert [s["reference_rpm"] for s in data["segments"]] == [50.0, 35.0, 19.0, 6.5]
    assert data["segments"][-1]["speed_low_rpm"] == pytest.approx(15.71 * 1.5 - 20.32)
    schedule = GainSchedule.from_dict(tomllib.loads(out.read_text()))
    assert schedule == GainSchedule.from_dict(data["schedule"])
    sim = run_json(capsys, "simulate", "--controller", "segmented", "--schedule", str(out),
                   "--target", "19")
    res = simulate_granular(GranularController(schedule), 19.0, horizon_s=10.0)
    assert sim["metrics"]["itae"] == pytest.approx(
        step_metrics(res.t_s, res.speed_rpm, 19.0).itae)


def test_tune_segmented_paper_settings_meet_the_bound(capsys):
    data = run_json(capsys, "tune", "--method", "segmented", "--seed", "11")
    for s in data["segments"]:
        m = s["metrics"]
        assert s["bound_s"] == pytest.approx(minimum_time_bound_s(s["reference_rpm"]))
        assert m["settling_time_s"] <= s["bound_s"] + 0.2 + 1e-9
        assert m["overshoot_pct"] <= 2.0


def test_tune_single_set_out_is_a_one_segment_schedule(capsys, tmp_path):
    out = tmp_path / "pid.toml"
    data = run_json(capsys, "tune", "--method", "pso", "--seed", "2", "--out", str(out), *FAST)
    schedule = GainSchedule.from_dict(tomllib.loads(out.read_text()))
    assert (schedule.low, schedule.high) == (1.5, 5.0)
    assert schedule.segments[0].gains.as_dict() == data["gains"]
    sim = run_json(capsys, "simulate", "--controller", "segmented", "--schedule", str(out),
                   "--target", "50", "--no-feedforward")
    assert sim["metrics"]["itae"] == pytest.approx(data["metrics"]["itae"])


def test_tune_rastrigin_summary(capsys):
    data = run_json(capsys, "tune", "--rastrigin", "--seed", "0")
    assert set(data["methods"]) == {"ga", "pso", "pso-ga"}
    for m in data["methods"].values():
        assert set(m) == {"final_error", "iterations_to_threshold", "curve"}
        assert len(m["curve"]) == 101
    assert data["methods"]["pso-ga"]["final_error"] < 1e-6


def test_tune_human_output_is_printed(capsys):
    assert main(["tune", "--method", "ga", "--seed", "1", *FAST]) == 0
    assert "kp =" in capsys.readouterr().out


# ----------------------------------------------------------------------------- compare
def test_compare_granular_rows_contract(capsys, tmp_path):
    path = tmp_path / "rows.csv"
    data = run_json(capsys, "compare", "--seed", "0", "--csv", str(path))
    assert set(data) == {"rows"}
    names = ["pid", "ga-pid", "pso-pid", "pso-ga-pid", "segmented", "paper-table2"]
    assert [r["controller"] for r in data["rows"]] == [n for n in names for _ in range(4)]
    for r in data["rows"]:
        assert set(r) == {"controller", "target", "metrics", "bound_s"}
        assert set(r["metrics"]) == METRIC_KEYS
    seg = [r for r in data["rows"] if r["controller"] == "segmented"]
    assert all(r["metrics"]["settling_time_s"] <= r["bound_s"] + 0.2 + 1e-9 for r in seg)
    rows = list(csv.reader(path.open()))
    assert rows[0][:2] == ["controller", "target"] and len(rows) == 25


# ----------------------------------------------------------------------------- errors
@pytest.mark.parametrize(("argv", "needle"), [
    (["tune", "--method", "anneal", "--seed", "1"], "--method"),
    (["tune", "--method", "ga", "--seed", "1", "--fitness", "ise"], "--fitness"),
    (["tune", "--method", "ga", "--seed", "1", "--horizon-s", "-1"], "--horizon-s"),
    (["tune", "--rig", "liquid", "--method", "ga", "--seed", "1"], "--method"),
    (["tune", "--seed", "1"], "--method"),
    (["tune", "--seed", "-1", "--method", "ga"], "--seed"),
    (["tune", "--rastrigin", "--seed", "1", "--out", "x.toml"], "--out"),
    (["tune", "--method", "segmented", "--seed", "1", "--target", "50"], "--target"),
    (["simulate", "--target", "35", "--horizon-s", "-2"], "--horizon-s"),
    (["simulate", "--target", "35", "--horizon-s", "1e12"], "--horizon-s must be within"),
    (["simulate", "--target", "35", "--controller", "pid", "--horizon-s", "1e12"],
     "--horizon-s must be within (0, 3600] s"),
    (["simulate", "--target", "35", "--controller", "pid", "--sample-time-s", "1e-9"],
     "--sample-time-s must be within [0.01, 1] s"),
    (["simulate", "--target", "64.7"], "64.7"),
    (["simulate", "--target", "3"], "stop voltage"),
    (["simulate", "--target", "35", "--controller", "bp-pid"], "liquid"),
    (["simulate", "--target", "35", "--controller", "fuzzy"], "--controller"),
    (["simulate", "--target", "35", "--rig", "air"], "--rig"),
    (["simulate", "--target", "35", "--controller", "segmented", "--kp", "1"], "--kp"),
    (["simulate", "--target", "35", "--controller", "segmented", "--schedule",
      "/nonexistent/s.toml"], "--schedule"),
    (["compare", "--rig", "air"], "--rig"),
])
def test_bad_arguments_give_one_line_and_exit_2(capsys, argv, needle):
    assert needle in run_error(capsys, *argv)


def test_bad_schedule_file_is_one_line(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('key = "voltage_v"\n[[segments]]\nlow = 2.0\nhigh = 1.0\nkp = 1.0\n')
    msg = run_error(capsys, "simulate", "--controller", "segmented", "--schedule", str(bad),
                    "--target", "19")
    assert "low must be < high" in msg


# ----------------------------------------------------------------------------- liquid
def test_simulate_liquid_dispatch_contract(capsys, tmp_path):
    path = tmp_path / "liquid.csv"
    data = run_json(capsys, "simulate", "--rig", "liquid", "--target", "0.6", "--csv",
                    str(path))
    assert SIMULATE_KEYS <= set(data) and METRIC_KEYS <= set(data["metrics"])
    assert data["rig"] == "liquid" and "trajectory" not in data
    rows = list(csv.reader(path.open()))
    assert rows[0] == ["t_s", "target", "measured", "output"] and float(rows[1][1]) == 0.6


def test_tune_liquid_cohen_coon_dispatch(capsys):
    data = run_json(capsys, "tune", "--rig", "liquid", "--method", "cohen-coon", "--seed", "0")
    assert data["rig"] == "liquid" and data["method"] == "cohen-coon"
    assert "granular rig only" in run_error(capsys, "tune", "--rig", "liquid", "--method",
                                            "cohen-coon", "--seed", "0", "--fitness", "j")


# ------------------------------------------------------------------ robust tuning, versions
def test_tune_robust_save_shows_the_diff_and_activates_only_when_asked(capsys, tmp_path,
                                                                        monkeypatch):
    from app.engine.schedules import active_schedule
    from app.engine.store import Store
    from control.hall_control import HALL_DEFAULT

    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(tmp_path / "run"))
    saved = run_json(capsys, "tune", "--method", "robust", "--seed", "3", "--save", *FAST)
    assert saved["method"] == "robust" and saved["active"] is False
    assert saved["diff_against"] == "built-in" and saved["diff"]
    assert all(set(r) == {"segment", "field", "old", "new"} for r in saved["diff"])
    assert {sg["paper_j"] > 0 for sg in saved["segments"]} == {True}
    version = saved["saved_version"]
    with Store(tmp_path / "data" / "fertibench.sqlite") as store:
        assert active_schedule(store) == (None, HALL_DEFAULT)  # saved, not live
    listed = run_json(capsys, "schedule", "list")
    assert listed["live"] == "built-in" and listed["versions"][0]["version"] == version
    msg = run_error(capsys, "schedule", "activate", str(version))
    assert "--yes" in msg  # never live without a confirmation
    done = run_json(capsys, "schedule", "activate", str(version), "--yes")
    assert done["active"] is True
    with Store(tmp_path / "data" / "fertibench.sqlite") as store:
        live_version, live = active_schedule(store)
    assert live_version == version
    assert live == GainSchedule.from_dict(saved["schedule"])
    assert "no schedule version 99" in run_error(capsys, "schedule", "show", "99")
    assert "--save/--activate apply to --method robust" in run_error(
        capsys, "tune", "--method", "pso", "--seed", "1", "--save", *FAST)


def test_seed_is_needed_by_searches_not_by_the_cohen_coon_formula(capsys):
    out = run_json(capsys, "tune", "--rig", "liquid", "--method", "cohen-coon")
    assert out["method"] == "cohen-coon" and out["formula"]["kp"] > 0
    message = run_error(capsys, "tune", "--method", "segmented")
    assert "--seed is required" in message and "cohen-coon" in message
