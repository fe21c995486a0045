"""Liquid back end of simulate / tune / compare: JSON-ready dicts, one-line ValueErrors."""

import json

import pytest

from app.commands import _liquid
from control.cohen_coon import PAPER_COHEN_COON, cohen_coon
from control.liquid_loop import settling_bound_s

METRIC_KEYS = {"rise_time_s", "peak_time_s", "settling_time_s", "overshoot_pct",
               "steady_state_error", "iae", "itae", "itse", "j"}
FAST = {"iterations": 40, "population": 20}


def test_simulate_pid_defaults_to_cohen_coon_from_the_formula():
    out = _liquid.simulate("pid", 0.6)
    json.dumps(out)
    assert out["rig"] == "liquid" and out["controller"] == "pid" and out["target"] == 0.6
    assert out["sample_time_s"] == 0.1 and out["horizon_s"] == 60.0
    assert set(out["metrics"]) == METRIC_KEYS
    assert out["gains"] == pytest.approx(cohen_coon().gains.as_dict())
    assert out["bound_s"] == pytest.approx(settling_bound_s(0.6))
    traj = out["trajectory"]
    assert set(traj) == {"t_s", "measured", "output"}
    assert len(traj["t_s"]) == len(traj["measured"]) == len(traj["output"]) == 601
    assert out["metrics"]["j"] > out["metrics"]["itae"] > 0


def test_simulate_pid_with_explicit_gains():
    out = _liquid.simulate("pid", 0.3, kp=PAPER_COHEN_COON.kp, ki=PAPER_COHEN_COON.ki_per_s,
                           kd=PAPER_COHEN_COON.kd_s, horizon_s=100.0)
    assert out["gains"] == PAPER_COHEN_COON.as_dict()
    assert out["metrics"]["settling_time_s"] is None  # the printed preset never settles
    assert _liquid.simulate("pid", 0.3, kp=0.4)["gains"] == {"kp": 0.4, "ki_per_s": 0.0,
                                                              "kd_s": 0.0}


@pytest.mark.parametrize("controller", ["bp-pid", "ba-bp-pid"])
def test_simulate_bp_controllers(controller):
    out = _liquid.simulate(controller, 0.8, seed=3, horizon_s=50.0, **FAST)
    json.dumps(out)
    assert set(out["metrics"]) == METRIC_KEYS
    assert len(out["trajectory"]["t_s"]) == 501
    assert out == _liquid.simulate(controller, 0.8, seed=3, horizon_s=50.0, **FAST)


def test_tune_cohen_coon():
    out = _liquid.tune("cohen-coon", seed=0)
    json.dumps(out)
    assert out["formula"]["kp"] == pytest.approx(1.057, abs=5e-4)
    assert out["formula"]["ki_per_s"] == pytest.approx(0.110, abs=5e-4)
    assert out["formula"]["kd_s"] == pytest.approx(1.773, abs=5e-4)
    assert out["paper_preset"]["kp"] == 1.71
    assert out["ultimate_gain"] < out["paper_preset"]["kp"]


def test_tune_ba_bp_is_seeded():
    a = _liquid.tune("ba-bp", seed=7, **FAST)
    json.dumps(a)
    assert len(a["convergence"]) == FAST["iterations"] + 1
    assert a["itae"] == a["convergence"][-1]
    assert a["targets_m3_h"] == [0.3, 0.6, 0.8]
    assert len(a["weights"]["w2"]) == 5 and len(a["weights"]["w3"][0]) == 5
    _liquid._tuned.cache_clear()
    assert _liquid.tune("ba-bp", seed=7, **FAST) == a


def test_compare_rows_and_ba_wins_on_itae():
    out = _liquid.compare(seed=0, **FAST)
    json.dumps(out)
    rows = out["rows"]
    assert [(r["controller"], r["target"]) for r in rows] == [
        (c, t) for c in ("pid", "pid-positional", "bp-pid", "ba-bp-pid")
        for t in (0.3, 0.6, 0.8)]
    by = {(r["controller"], r["target"]): r for r in rows}
    for t in (0.3, 0.6, 0.8):
        ba = by["ba-bp-pid", t]
        assert ba["metrics"]["j"] < by["pid", t]["metrics"]["j"]
        assert ba["metrics"]["j"] < by["bp-pid", t]["metrics"]["j"]
        s = ba["metrics"]["settling_time_s"]
        assert ba["settling_over_bound"] == (None if s is None else s / ba["bound_s"])


@pytest.mark.parametrize("call, name", [
    (lambda: _liquid.simulate("lqr", 0.6), "controller"),
    (lambda: _liquid.simulate("pid", 0.0), "target_m3_h"),
    (lambda: _liquid.simulate("pid", 1.0), "target_m3_h"),
    (lambda: _liquid.simulate("pid", 1.3), "target_m3_h"),
    (lambda: _liquid.simulate("pid", 0.6, horizon_s=-1.0), "horizon_s"),
    (lambda: _liquid.simulate("pid", 0.6, kp=-1.0), "kp"),
    (lambda: _liquid.simulate("bp-pid", 0.6, kd=1.0), "kd"),
    (lambda: _liquid.simulate("bp-pid", 0.6, seed=-2), "seed"),
    (lambda: _liquid.tune("ziegler", seed=0), "method"),
    (lambda: _liquid.tune("ba-bp", seed=0, iterations=-1), "iterations"),
    (lambda: _liquid.compare(seed=0, horizon_s=-3.0), "horizon_s"),
])
def test_bad_input_is_a_one_line_value_error_naming_the_argument(call, name):
    with pytest.raises(ValueError, match=name) as err:
        call()
    assert "\n" not in str(err.value)


def test_pid_positional_is_the_positional_loop_with_cohen_coon_gains():
    from control.cohen_coon import cohen_coon_for
    from control.liquid_loop import simulate_positional_pid
    from control.plants import LiquidLine

    out = _liquid.simulate("pid-positional", 0.6)
    direct = simulate_positional_pid(cohen_coon_for(LiquidLine()).gains, 0.6, horizon_s=60.0)
    assert out["metrics"]["j"] == pytest.approx(direct.itae, rel=1e-12)
    assert out["derivative_on"] == "measurement" and out["anti_windup"] == "conditional"
    assert out["trajectory"]["output"][0] == pytest.approx(direct.output_m3_h[0])
    # explicit gains apply to it as to 'pid'
    assert _liquid.simulate("pid-positional", 0.3, kp=0.4)["gains"]["kp"] == 0.4


def test_cli_simulate_and_compare_take_pid_positional(capsys):
    from app.cli import main

    assert main(["simulate", "--rig", "liquid", "--controller", "pid-positional",
                 "--target", "0.6", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["controller"] == "pid-positional"
    assert "positional PID" in out["controller_name"]
    assert out["metrics"] == _liquid.simulate("pid-positional", 0.6)["metrics"]
    assert main(["simulate", "--rig", "liquid", "--controller", "bp-pid", "--target", "0.6",
                 "--kp", "1"]) == 2
    assert "'pid' and 'pid-positional'" in capsys.readouterr().err
