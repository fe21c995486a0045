"""Each procedure end to end, headless, on the simulated bench through the engine.

The simulator's known bias (speed gain x 0.985, discharge +2 %) must show up in the
calibrations and in theta / the measured-vs-weighed error.
"""

from __future__ import annotations

import json

import pytest

from app.cli import main
from app.commands.procedure import read_weights


def run_json(capsys, *args) -> tuple[int, dict]:
    code = main(["procedure", *args, "--json"])
    return code, json.loads(capsys.readouterr().out)


def test_calibrate_speed_finds_the_simulators_slope(env, capsys):
    code, out = run_json(capsys, "calibrate-speed")
    assert code == 0 and out["status"] == "completed"
    assert out["slope"] == pytest.approx(15.71 * 0.985, rel=0.003)
    # The simulator's gain factor scales n(Vc) about its zero-speed voltage (the
    # intercept scales too: config.SimulatorSection).
    assert out["intercept"] == pytest.approx(-20.32 * 0.985, abs=0.3)
    assert out["r2"] > 0.999 and out["stop_voltage_v"] == pytest.approx(1.5, abs=0.06)


def test_calibrate_discharge_sees_the_plus_two_percent(env, capsys):
    code, out = run_json(capsys, "calibrate-discharge", "--yes", "--options",
                         '{"speeds_rpm": [11, 27, 43], "gates_mm": [10, 30], "catch_s": 30}')
    assert code == 0
    assert out["coef_n"] == pytest.approx(26.0226 * 1.02, rel=0.01)
    assert out["coef_l"] == pytest.approx(1.1075 * 1.02, rel=0.05)
    assert out["r2"] > 0.999 and set(out) >= {"intercept", "coef_n", "coef_l", "r2"}


def test_flowmeter_accuracy_shows_the_bias_as_error(env, capsys):
    code, out = run_json(capsys, "flowmeter-accuracy", "--options",
                         '{"speeds_rpm": [3, 19, 43], "catch_s": 30}')
    assert code == 0
    assert [round(p["speed"]) for p in out["points"]][1:] == [19, 43]
    for p in out["points"]:
        assert set(p) >= {"speed", "measured_g", "weighed_g", "error_pct"}
        # +2 % true discharge; at 3.25 r/min a 30 s catch holds ~7 pulses: looser.
        assert p["error_pct"] == pytest.approx(2.0, abs=0.5)
    assert out["error_mean_pct"] == pytest.approx(2.0, abs=0.3)
    assert out["error_max_pct"] >= out["error_mean_pct"]


def test_constant_speed_theta_reflects_the_bias(env, capsys):
    code, out = run_json(capsys, "constant-speed", "--repetitions", "2", "--options",
                         '{"speeds_kmh": [1, 6], "targets_g_min": [251, 1110], "catch_s": 30}')
    assert code == 0 and out["passed"] is True
    assert len(out["points"]) == 2 * 2 * 2
    for p in out["points"]:
        assert set(p) >= {"speed_kmh", "target_g", "weighed_g", "theta_pct", "repetition"}
        assert p["theta_pct"] == pytest.approx(98.0, abs=0.5)
    assert out["theta_min_pct"] <= out["theta_mean_pct"] <= out["theta_max_pct"]
    assert 0 <= out["cv_pct"] < 7.8


def test_typed_weights_from_csv(env, capsys, tmp_path):
    weights = tmp_path / "w.csv"
    weights.write_text("weighed_g\n1000\n")
    code, out = run_json(capsys, "constant-speed", "--repetitions", "1", "--weights",
                         str(weights), "--yes", "--options",
                         '{"speeds_kmh": [3], "targets_g_min": [1110], "catch_s": 60}')
    assert out["points"][0]["weighed_g"] == 1000.0
    assert out["points"][0]["theta_pct"] == pytest.approx(100 * (1 - 110 / 1110), abs=0.1)
    assert code == 1 and out["passed"] is False  # 90 % < 95 %


@pytest.mark.parametrize(("text", "message"), [
    ("mass\n3\n", "needs a header with a weighed_g column"),
    ("weighed_g\nabc\n", r"line 2: weighed_g must be a number within \(0, 100000\] g"),
    ("weighed_g\n-5\n", r"line 2: weighed_g must be a number within \(0, 100000\] g, got '-5'"),
])
def test_bad_weights_file(tmp_path, text, message):
    path = tmp_path / "w.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        read_weights(str(path))


def test_bad_option_is_a_one_line_error(env, capsys):
    assert main(["procedure", "constant-speed", "--options", '{"catch_s": 0}']) == 2
    err = capsys.readouterr().err.strip()
    assert "catch_s" in err and "\n" not in err
