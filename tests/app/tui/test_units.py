"""Unit tests of the TUI's pure parts: field validation, schedule files, the braille
plot, the state mirror and the status line (frozen telemetry dicts, no app)."""

from __future__ import annotations

import math

import pytest

from app.commands.tune import toml_with_header
from app.tui.fields import (
    ALL_FIELDS,
    MACHINE_FIELDS,
    ParamValidator,
    check_schedule,
    describe_schedule_change,
    diff_section,
    load_schedule_file,
    parse_value,
)
from app.tui.plot import Series, nice_range, render_plot
from app.tui.state import TREND_WINDOW_S, BenchState, fmt
from app.tui.widgets import short_run_id, status_text
from control.schedule import PAPER_TABLE2
from tests.app.tui.fakes import frozen_telemetry

GATE = next(f for f in MACHINE_FIELDS if f.key == "gate_mm")
MOTORS = next(f for f in MACHINE_FIELDS if f.key == "motors")


def test_every_field_states_its_range_from_the_config():
    for spec in ALL_FIELDS:
        assert spec.allowed.startswith("["), spec.path
    assert GATE.allowed == "[1, 100] mm"


@pytest.mark.parametrize(("spec", "text", "value", "message"), [
    (GATE, "12", 12.0, None),
    (GATE, " 12.5 ", 12.5, None),
    (GATE, "200", None, "machine.gate_mm must be within [1, 100] mm, got 200.0"),
    (GATE, "abc", None, "machine.gate_mm must be a number within [1, 100] mm, got 'abc'"),
    (GATE, "nan", None, "machine.gate_mm must be a finite number within [1, 100] mm"),
    (MOTORS, "2.5", None, "machine.motors must be a whole number within [1, 16], got '2.5'"),
    (MOTORS, "3", 3, None),
])
def test_parse_value_accepts_the_range_and_names_it_when_not(spec, text, value, message):
    got, error = parse_value(spec, text)
    assert got == value
    if message is None:
        assert error is None
    else:
        assert error.startswith(message)
        result = ParamValidator(spec).validate(text)
        assert not result.is_valid and result.failure_descriptions[0] == error


def test_diff_section_ignores_float_noise_and_lists_real_changes():
    assert diff_section("machine", {"gate_mm": 10.0, "motors": 2},
                        {"gate_mm": 10.0 + 1e-15, "motors": 2}) == []
    assert diff_section("machine", {"gate_mm": 10.0}, {"gate_mm": 12.0}) == [
        ("machine.gate_mm", 10.0, 12.0)]


def test_schedule_file_from_tune_out_loads_and_bad_ones_name_the_problem(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(toml_with_header(PAPER_TABLE2.to_dict(), "tune --out"))
    assert load_schedule_file(path) == PAPER_TABLE2.to_dict()
    gap = {"key": "voltage_v", "segments": [{"low": 1.5, "high": 2.0, "kp": 1.0},
                                            {"low": 2.5, "high": 5.0, "kp": 1.0}]}
    assert "gap between 2 and 2.5 V" in check_schedule(gap)
    path.write_text("segments = 3\n")
    with pytest.raises(ValueError, match="segments must be a non-empty list"):
        load_schedule_file(path)
    with pytest.raises(ValueError, match="cannot read"):
        load_schedule_file(tmp_path / "missing.toml")
    path.write_text("key = \n")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_schedule_file(path)


def test_schedule_change_lines_name_the_changed_rows():
    old = PAPER_TABLE2.to_dict()
    new = {"key": "voltage_v", "segments": [dict(r) for r in old["segments"]]}
    new["segments"][0]["kp"] = 0.5
    lines = describe_schedule_change(old, new)
    assert lines == ["schedule segment 1: [1.5, 2] V: kp 0.5, ki 0.93/s, kd 0.1 s"]


def test_plot_has_the_requested_size_axis_labels_and_legend():
    times = [float(t) for t in range(61)]
    target = [100.0] * 61
    actual = [100.0 * (1 - math.exp(-t / 5)) for t in times]
    text = render_plot(times, [Series(target, "target", "yellow", dashed=True),
                               Series(actual, "actual", "cyan")], 40, 7, 60.0, unit="g/min")
    lines = text.plain.split("\n")
    assert len(lines) == 7 and all(len(line) == 40 for line in lines)
    assert lines[0].startswith("   108│") and lines[5].startswith("     0│")
    assert "┄target" in lines[-1] and "━actual" in lines[-1] and "now" in lines[-1]
    assert any(0x2800 < ord(c) <= 0x28FF for c in lines[0])  # the target line is drawn


def test_plot_without_data_and_flat_data_keep_a_range():
    assert nice_range(5.0, 5.0) == (4.0, 6.0)
    assert nice_range(0.0, 10.0) == (0.0, 10.8)
    text = render_plot([], [Series([], "v", "red")], 20, 4, 60.0)
    assert len(text.plain.split("\n")) == 4


def test_state_keeps_60_s_of_history_and_restarts_with_the_engine_clock():
    state = BenchState()
    frames = frozen_telemetry(frames=200)  # 100 s at 0.5 s
    for frame in frames:
        state.update_telemetry(frame)
    t, target, actual, drive = state.trend()
    assert t[-1] - t[0] <= TREND_WINDOW_S and len(t) == 121
    assert target[-1] == frames[-1]["target_flow_g_min"] and len(drive) == len(actual)
    state.update_telemetry({**frames[0], "t_s": 1.0})
    assert len(state.history) == 1  # a restarted engine: the old trend is dropped


def test_state_alarm_events_acknowledgement_and_ui_entries():
    state = BenchState()
    state.apply_status({"alarms": [{"id": 1, "code": "STALL", "message": "no pulse",
                                    "severity": "stop", "acknowledged": False}]})
    state.apply_event("alarm", {"id": 2, "code": "OFF_RATE", "message": "12 % low",
                                "severity": "warning", "acknowledged": False})
    assert [a.code for a in state.sorted_alarms()] == ["OFF_RATE", "STALL"]
    state.apply_event("alarm_acknowledged", {"id": 2})
    assert [a.code for a in state.sorted_alarms()] == ["STALL", "OFF_RATE"]
    ui = state.add_ui_alarm("LINK", "set_mode: engine not reachable")
    # the status bar counts every open row: STALL and the UI's own LINK entry
    assert ui.key == "ui:1" and state.alarms_active == 2
    assert state.alarm_counts() == (2, 1)
    state.add_refusal("set_mode: rate_kg_h must be within [0, 400] kg/h, got 4000")
    assert state.alarm_counts() == (2, 1) and len(state.refusals) == 1  # not an alarm
    state.apply_event("mode_changed", {"mode": "manual", "run_id": "manual-x"})
    assert state.mode == "manual" and state.running and state.get("run_id") == "manual-x"


def test_status_line_fits_80_columns_and_reads_without_colour():
    state = BenchState(connected=True, client_id=3, controller=12)
    frame = frozen_telemetry(frames=1)[0]
    state.update_telemetry({**frame, "mode": "procedure", "alarms_active": 12,
                            "run_id": "procedure-20261212-081500-ab12"})
    state.status = {"simulated": True}
    text = status_text(state, 80).plain
    assert len(text) <= 80
    for word in ("PROCEDURE", "ALARMS 12", "run 081500-ab12", "ctl #12"):
        assert word in text
    state.connected = False
    state.connection_note = "LOST, retry 3 in 1 s"
    assert "eng LOST, retry 3 in 1 s" in status_text(state, 80).plain


def test_short_run_id_and_fmt():
    assert short_run_id("manual-20261212-081500-ab12") == "081500-ab12"
    assert short_run_id(12) == "12" and short_run_id(None) == "—"
    assert fmt(None) == "—" and fmt(float("nan")) == "—" and fmt(True) == "—"
    assert fmt(3.14159, ".2f", "V") == "3.14 V"


def test_palette_entries_read_as_words_not_internal_names():
    """Issue 12, item 5: no command or config key names (set_mode, rate_step_pct)."""
    import re
    from types import SimpleNamespace

    from app.tui.palette import entries

    names = ("switch_mode", "action_stop_bench", "run_flow", "start_auto", "bump_rate",
             "acknowledge_all", "action_take_control", "action_quit")
    fake_app = SimpleNamespace(**{n: (lambda *a, **k: None) for n in names})
    listed = list(entries(fake_app))
    assert len(listed) > 15
    for name, help_text, _ in listed:
        assert not re.search(r"\b[a-z]+_[a-z_]+\b", f"{name} {help_text}"), (name, help_text)


def test_status_line_says_the_time_scale_and_still_fits():
    """Issue 12, item 1: a bench not in real time says so on every screen, in 80 columns."""
    state = BenchState(connected=True, client_id=3, controller=3)
    frame = frozen_telemetry(frames=1)[0]
    for scale, held, word in (("max", False, "×max"), ("max", True, "×max ‖"),
                              (10.0, False, "×10"), (1.0, False, None)):
        state.update_telemetry({**frame, "mode": "procedure", "time_scale": scale,
                                "clock_held": held, "alarms_active": 0,
                                "run_id": "constant-speed-20261212-081500-ab12"})
        state.status = {"simulated": True}
        text = status_text(state, 80).plain
        assert len(text) <= 80 and "ctl you" in text, text
        assert (word in text) if word else "×" not in text, text
    wide = status_text(state, 120).plain
    state.update_telemetry({**frame, "time_scale": "max", "clock_held": True})
    assert "×max paused" in status_text(state, 120).plain and "×" not in wide


def test_speed_calibration_points_show_voltage_and_speed_not_empty_masses():
    """Issue 12, item 7: the calibrate-speed table has Vc and n, not empty G1/G2/θ."""
    from app.tui.procedures.model import table_columns, table_row

    labels = [c[0] for c in table_columns("calibrate-speed")]
    assert "Vc [V]" in labels and "n [r/min]" in labels and "G1 [g]" not in labels
    assert table_row("calibrate-speed", {"voltage_v": 3.0, "speed_rpm": 26.81,
                                         "source": "hall"})[:3] == ["3.00", "26.81", "hall"]
    stop = table_row("calibrate-speed", {"type": "stop", "voltage_v": 1.45, "turned": False,
                                         "pulses": 0})
    assert stop[0] == "1.45" and "stood still" in stop[3]
    assert [c[0] for c in table_columns("constant-speed")][2:5] == ["G1 [g]", "G2 [g]", "θ %"]


def test_every_parameter_field_takes_range_and_unit_from_its_config_field():
    """The Parameters page writes no range or unit of its own (app.bounds): each comes
    from the config field's bound, and the hint is the one the config's message gives."""
    from app.bounds import bound_of
    from app.tui.fields import ALL_FIELDS, SECTION_CLASSES, check_value

    for spec in ALL_FIELDS:
        b = bound_of(SECTION_CLASSES[spec.section], spec.key)
        assert b is not None, spec.path
        assert (spec.allowed, spec.unit, spec.integer) == (b.text, b.unit, b.integer)
        message = check_value(spec, b.hi + 1) or ""
        assert f"must be within {spec.allowed}, got" in message, message


def test_every_numeric_option_field_reads_its_range_and_unit_from_the_options_class():
    """F5's option fields: the hint is the options field's bound (no probing), and the
    unit shown beside the field is the bound's."""
    from app.bounds import bound_of
    from app.engine.procedures import PROCEDURES
    from app.tui.procedures.model import OPTION_FIELDS, allowed_range

    for name, specs in OPTION_FIELDS.items():
        # The class: a sequence's options have no defaults to build (its steps are a file).
        defaults = PROCEDURES[name].options_type
        for spec in specs:
            if spec.kind not in ("number", "int", "list"):
                continue
            b = bound_of(defaults, spec.key)
            assert b is not None, (name, spec.key)
            assert allowed_range(name, spec) == b.text
            assert spec.unit == b.unit, (name, spec.key, spec.unit, b.unit)
