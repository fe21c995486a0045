"""Sequence files: the steps parsed, every bad key / number / trace refused with the step,
the key and the range; reachability named per step; the metrics on hand-made series."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from app.config import Config
from app.engine.procedures import options_for
from app.engine.procedures.sequence_files import load_sequence_file
from app.engine.procedures.sequence_metrics import (
    hold_metrics,
    step_response_metrics,
    tracking_metrics,
)
from app.engine.procedures.sequence_steps import check_reachable, parse_steps
from control.calibration import PAPER_CALIBRATION

DOCS = Path(__file__).parents[3] / "docs" / "sequences"


def write(tmp_path: Path, toml: str, csv: str | None = None, name: str = "trace.csv") -> Path:
    if csv is not None:
        (tmp_path / name).write_text(csv, encoding="utf-8")
    p = tmp_path / "seq.toml"
    p.write_text(toml, encoding="utf-8")
    return p


def test_the_example_files_parse():
    steps = parse_steps(load_sequence_file(DOCS / "steps.toml")["steps"])
    assert [(s.index, s.kind, s.value, s.hold_s) for s in steps] == [
        (1, "speed_rpm", 30.0, 20.0), (2, "rate_kg_h", 100.0, 20.0), (3, "voltage_v", 3.0, 10.0),
        (4, "wait", None, None), (5, "rate_kg_ha", 200.0, 20.0)]
    assert steps[4].speed_kmh == 4.0 and steps[3].prompt.startswith("check the hopper")
    opts = load_sequence_file(DOCS / "field-pass.toml")
    trace = parse_steps(opts["steps"])[1].trace
    assert trace is not None and trace.source == "tractor-speed.csv"
    assert trace.duration_s == 72.0 and parse_steps(opts["steps"])[1].hold_s == 72.0
    assert trace.speed_at(0.0) == 3.0 and trace.speed_at(2.0) == pytest.approx(3.1)
    assert trace.speed_at(500.0) == 3.0  # the last speed after the end


def test_options_round_trip_and_the_trace_travels_inline(tmp_path):
    p = write(tmp_path, '[[step]]\nrate_kg_ha = 150\nspeed_trace = "trace.csv"\nhold_s = 3\n'
              '[[step]]\nwait = "operator"\n',
              "\ufefft_s,speed_kmh\n10,2\n\n12,4\n14,4\n")  # a BOM and a blank line
    opts = load_sequence_file(p)
    assert opts["steps"][0]["speed_trace"] == {"source": "trace.csv", "t_s": [10.0, 12.0, 14.0],
                                               "speed_kmh": [2.0, 4.0, 4.0]}
    parsed = options_for("sequence", opts)
    assert options_for("sequence", parsed.to_dict()) == parsed
    assert parsed.steps[0].trace.speed_at(1.0) == 3.0  # t from the trace's first sample


@pytest.mark.parametrize(("toml", "message"), [
    ("[[step]]\nspeed_rpm = 30\nhold_s = 10\n[[step]]\nspeed_rpm = 20\nhold_s = 5\n"
     "[[step]]\nspeed_rpm = 20\nhold_s = 0\n",
     "step 3: hold_s must be within [0.5, 3600] s, got 0"),
    ("[[step]]\nspeed_rpm = 30\n", "step 1: hold_s is missing"),
    ("[[step]]\nspeed_rpm = nan\nhold_s = 10\n",
     "step 1: speed_rpm must be within [0.1, 500] r/min, got nan"),
    ("[[step]]\nrate_kg_h = inf\nhold_s = 10\n", "step 1: rate_kg_h must be within [0.1, 10000]"),
    ("[[step]]\nvoltage_v = -1\nhold_s = 10\n", "step 1: voltage_v must be within [0, 10] V"),
    ("[[step]]\nvoltage_v = true\nhold_s = 10\n", "got True (not a number)"),
    ("[[step]]\nspeed_rpm = \"30\"\nhold_s = 10\n", "got '30' (not a number)"),
    ("[[step]]\nspeed_rpm = 30\nvoltage_v = 2\nhold_s = 10\n",
     "step 1: needs exactly one of rate_kg_h, speed_rpm, voltage_v, rate_kg_ha, flow_m3_h or "
     "wait = \"operator\", got speed_rpm, voltage_v"),
    ("[[step]]\nhold_s = 10\n", "got none"),
    ("[[step]]\nspeed_rpm = 30\nhold_s = 10\ngain = 2\n",
     "step 1: gain is not allowed in a speed_rpm step (allowed: hold_s, label, speed_rpm)"),
    ("[[step]]\nspeed_rpm = 30\nhold_s = 10\nspeed_kmh = 2\n", "speed_kmh is not allowed"),
    ("[[step]]\nrate_kg_ha = 200\nhold_s = 10\n",
     "step 1: rate_kg_ha needs exactly one of speed_kmh or speed_trace"),
    ("[[step]]\nrate_kg_ha = 200\nspeed_kmh = 31\nhold_s = 10\n",
     "step 1: speed_kmh must be within [0.1, 30] km/h, got 31"),
    ("[[step]]\nwait = \"operator\"\nhold_s = 3\n[[step]]\nspeed_rpm = 3\nhold_s = 1\n",
     "step 1: hold_s is not allowed in a wait step"),
    ("[[step]]\nwait = \"coffee\"\n", "step 1: wait must be 'operator', got 'coffee'"),
    ("[[step]]\nwait = \"operator\"\n", "at least one target step"),
    ("[[step]]\nspeed_rpm = 30\nhold_s = 10\nlabel = 3\n", "step 1: label must be text"),
    ("title = \"x\"\n[[step]]\nspeed_rpm = 30\nhold_s = 10\n",
     "title is not allowed at the top level"),
    ("[step]\nspeed_rpm = 30\n", "needs [[step]] tables"),
    ("[[step]\n", "is not valid TOML"),
    ("".join("[[step]]\nspeed_rpm = 30\nhold_s = 1\n" for _ in range(201)),
     "a sequence needs 1 to 200 steps, got 201"),
])
def test_bad_files_are_refused_with_the_step_and_the_key(tmp_path, toml, message):
    with pytest.raises(ValueError) as err:
        load_sequence_file(write(tmp_path, toml))
    assert message in str(err.value)


@pytest.mark.parametrize(("csv", "extra", "message"), [
    ("t_s,speed_kmh\n0,3\n1,3\n", "hold_s = 2\n",
     "step 1: hold_s must be within [0.5, 1] s (the speed trace's length), got 2"),
    ("t_s,speed_kmh\n0,3\n2,3\n2,4\n", "", "step 1: speed_trace row 3: t_s must increase, "
     "got 2 s after 2 s"),
    ("t_s,speed_kmh\n0,3\n2,40\n", "",
     "step 1: speed_trace row 2: speed_kmh must be within [0, 30] km/h, got 40"),
    ("t_s,speed_kmh\n0,3\n2,-1\n", "", "speed_kmh must be within [0, 30] km/h, got -1"),
    ("t_s,speed_kmh\n0,3\n0.2,3\n", "", "speed_trace must last at least 0.5 s, got 0.2 s"),
    ("time,speed\n0,3\n2,3\n", "", "trace.csv: line 1: the header must be t_s,speed_kmh"),
    ("t_s,speed_kmh\n0,3\n2,3,5\n", "", "trace.csv: line 3: 3 field(s), the header has 2"),
    ("t_s,speed_kmh\n0,3\n2,fast\n", "", "trace.csv: line 3: speed_kmh must be a number, "
     "got 'fast'"),
    ("t_s,speed_kmh\n0,3\n2,nan\n", "", "trace.csv: line 3: speed_kmh must be finite"),
    ("t_s,speed_kmh\n0,3\n", "", "trace.csv: needs at least 2 rows"),
    ("", "", "trace.csv: empty"),
    ("t_s,speed_kmh\n" + "".join(f"{i},3\n" for i in range(1001)), "",
     "trace.csv: 1001 rows, at most 1000"),
])
def test_bad_speed_traces_are_refused(tmp_path, csv, extra, message):
    toml = f'[[step]]\nrate_kg_ha = 200\nspeed_trace = "trace.csv"\n{extra}'
    with pytest.raises(ValueError) as err:
        load_sequence_file(write(tmp_path, toml, csv))
    assert message in str(err.value)


def test_a_missing_trace_file_and_a_trace_path_over_the_socket(tmp_path):
    with pytest.raises(ValueError, match="step 1: speed_trace: cannot read .*nope.csv"):
        load_sequence_file(write(tmp_path, '[[step]]\nrate_kg_ha = 2\nspeed_trace = "nope.csv"\n'))
    with pytest.raises(ValueError, match="step 1: speed_trace 'x.csv' is a file"):
        options_for("sequence", {"steps": [{"rate_kg_ha": 200, "speed_trace": "x.csv"}]})
    with pytest.raises(ValueError, match=r"options.gain is not an option of sequence"):
        options_for("sequence", {"steps": [{"speed_rpm": 3, "hold_s": 1}], "gain": 1})
    rows = {"source": "t", "t_s": [float(i) for i in range(1000)], "speed_kmh": [3.0] * 1000}
    step = {"rate_kg_ha": 200, "speed_trace": rows}
    with pytest.raises(ValueError, match="the speed traces hold 3000 rows together"):
        options_for("sequence", {"steps": [step, step, step]})


def _reach(steps: list[dict]) -> None:
    cfg = Config()
    check_reachable(parse_steps(steps), PAPER_CALIBRATION, cfg.machine)


def test_unreachable_targets_are_named_by_step():
    # PAPER_CALIBRATION: 15.71 r/min/V - 20.32, 1.5 V stop, 5 V max -> [3.245, 58.23] r/min
    _reach([{"speed_rpm": 58, "hold_s": 1}, {"voltage_v": 5, "hold_s": 1}])
    with pytest.raises(ValueError, match=r"step 2: speed_rpm 80 r/min cannot be reached: "
                                         r"target 80 r/min needs 80.0 r/min"):
        _reach([{"speed_rpm": 30, "hold_s": 1}, {"speed_rpm": 80, "hold_s": 1}])
    with pytest.raises(ValueError, match=r"step 1: voltage_v 6 V: voltage_v must be within "
                                         r"\[0, 5\] V"):
        _reach([{"voltage_v": 6, "hold_s": 1}])
    with pytest.raises(ValueError, match=r"step 1: rate_kg_h 500 kg/h cannot be reached"):
        _reach([{"rate_kg_h": 500, "hold_s": 1}])
    with pytest.raises(ValueError, match=r"step 1: rate_kg_ha 200 kg/ha at 0.3 km/h: speed_kmh "
                                         r"must be >= machine.min_speed_kmh = 0.5 km/h"):
        _reach([{"rate_kg_ha": 200, "speed_kmh": 0.3, "hold_s": 1}])
    trace = {"source": "t.csv", "t_s": [0, 5, 10], "speed_kmh": [0.0, 4.0, 25.0]}
    with pytest.raises(ValueError, match=r"step 1: rate_kg_ha 200 kg/ha on the speed trace "
                                         r"t.csv cannot be reached"):  # 25 km/h: too much
        _reach([{"rate_kg_ha": 200, "speed_trace": trace}])
    _reach([{"rate_kg_ha": 200, "speed_trace": {**trace, "speed_kmh": [0.0, 3.0, 7.0]}}])
    with pytest.raises(ValueError, match=r"step 1: flow_m3_h 0.5 m\^3/h: a flow_m3_h step "
                                         r"runs on the liquid rig, this bench is the granular"):
        _reach([{"flow_m3_h": 0.5, "hold_s": 1}])


def test_hold_metrics_on_the_second_half():
    m = hold_metrics([0, 1, 2, 3, 4], [0, 0, 10, 12, 14])
    assert m["speed_mean_rpm"] == 12.0 and m["samples"] == 3
    assert m["speed_std_rpm"] == pytest.approx(math.sqrt(8 / 3), rel=1e-12)


def test_tracking_counts_from_the_first_time_within_5_percent_and_skips_standstill():
    # target flow 100 g/min per km/h, flow 10 g/min per r/min: errors -100, -10, +4, (stopped)
    m = tracking_metrics([0, 1, 2, 3, 4], [0, 9, 10.4, 9.8, 0], [1, 1, 1, 1, 0.2],
                         lambda v: 100.0 * v, lambda n: 10.0 * n, 0.5)
    assert m["lag_s"] == 2.0 and m["samples"] == 2  # +4 % and -2 %
    assert m["mean_error_pct"] == pytest.approx(1.0, abs=1e-9)
    assert m["mean_abs_error_pct"] == pytest.approx(3.0, abs=1e-9)
    assert m["max_abs_error_pct"] == pytest.approx(4.0, abs=1e-9)
    assert m["stopped_s"] == 1.0
    never = tracking_metrics([0, 1], [0, 1], [1, 1], lambda v: 100.0, lambda n: 10.0 * n, 0.5)
    assert never["lag_s"] is None and never["max_abs_error_pct"] == 100.0


def test_a_repeated_target_is_no_step_but_keeps_its_errors():
    m = step_response_metrics([0, 1, 2], [30.0, 30.0, 29.0], 30.0, 30.0)
    assert m["rise_time_s"] is None and m["j"] is None and m["overshoot_pct"] is None
    assert m["steady_state_error"] == 1.0 and m["iae"] == pytest.approx(0.5)
    step = step_response_metrics([0, 1, 2, 3], [0.0, 20.0, 31.0, 30.0], 30.0, 0.0)
    assert step["overshoot_pct"] == pytest.approx(100 / 30, rel=1e-9)
    assert step["peak_time_s"] == 2.0 and step["j"] is not None
