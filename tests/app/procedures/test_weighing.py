"""Weight validation (pure) and the weighing step inside a procedure."""

from __future__ import annotations

import math

import pytest

from app.engine.procedures import ConfirmRequired, validate_weight
from app.engine.procedures.weighing import parse_weight_input
from devices.sim import noise
from devices.sim.physics import GranularBenchSettings
from tests.app.procedures.fake_ctx import auto_operator, run

ONE_RUN = {"speeds_rpm": [11], "catch_s": 10}


def _weighed(store):
    return [p for p in store.points("R-1") if not p.point_key.endswith(":catch")]


@pytest.mark.parametrize("value, message", [
    ("abc", "weighed_g must be a number of g, got 'abc'"),
    ("", "must be a number"),
    (None, "must be a number"),
    ([250], "must be a number"),
    (True, "must be a number"),
    ("251,3", "decimal point"),
    (math.nan, "finite"),
    ("inf", "finite"),
    (0, "weighed_g must be > 0 g, got 0 g"),
    (-5, "must be > 0 g, got -5 g"),
    ("-0.1", "must be > 0"),
    (7000, r"within \(0, 6200\] g \(the scale's capacity\), got 7000 g"),
])
def test_bad_weights_are_refused_with_the_field_named(value, message):
    with pytest.raises(ValueError, match=message):
        validate_weight(value, "g", 250.0, 6200.0)


def test_units_theta_and_error():
    check = validate_weight(" 0.2485 ", "kg", 250.0, 6200.0)
    assert check.mass_g == pytest.approx(248.5) and check.warning is None
    assert check.theta_pct == pytest.approx(99.4)
    assert check.error_pct == pytest.approx(1.5 / 248.5 * 100)
    with pytest.raises(ValueError, match="unit must be 'g' or 'kg', got 'lb'"):
        validate_weight(1, "lb")
    with pytest.raises(ValueError, match="capacity"):
        validate_weight(6.3, "kg", None, 6200.0)
    assert validate_weight(10, "g").theta_pct is None  # no expectation: no ratio check


def test_plus_minus_fifty_percent_needs_a_confirmation():
    assert validate_weight(374, "g", 250.0).warning is None
    low, high = validate_weight(120, "g", 250.0), validate_weight(0.251, "g", 250.0)
    assert "-52 % off the expected 250.0 g" in low.warning
    assert "check the unit (g or kg)" in high.warning
    with pytest.raises(ConfirmRequired, match="send again with confirm") as exc:
        parse_weight_input({"value": 120}, 250.0, None)
    assert exc.value.check.mass_g == 120
    assert parse_weight_input({"value": 120, "confirm": True}, 250.0, None).mass_g == 120
    with pytest.raises(ValueError, match="unknown field 'grams'"):
        parse_weight_input({"grams": 1}, 250.0, None)
    with pytest.raises(ValueError, match="needs 'value'"):
        parse_weight_input({}, 250.0, None)
    with pytest.raises(ValueError, match="confirm must be true or false"):
        parse_weight_input({"value": 1, "confirm": "yes"}, 250.0, None)


def test_without_a_scale_the_weight_is_typed_and_committed_at_once(make, store):
    proc, ctx = make("flowmeter-accuracy", ONE_RUN, scale_mode="none")
    run(proc, ctx, until=lambda p, c: p.state == "waiting_input")
    req = proc.awaiting
    assert req.accepts == ("weight",) and req.point_key == "n:11" and req.expected_g > 0
    assert ctx.mode[0] == "speed"  # the motor keeps turning while the operator types
    for bad in ({"value": "x"}, {"value": 0}, {"value": -1}, {"value": 7000}):
        with pytest.raises(ValueError):
            proc.submit_input("weight", bad)
    with pytest.raises(ConfirmRequired):
        proc.submit_input("weight", {"value": req.expected_g * 2})
    with pytest.raises(ValueError, match="point_key 'n:27' is not the one"):
        proc.submit_input("weight", {"value": 1, "point_key": "n:27"})
    assert _weighed(store) == [] and proc.state == "waiting_input"
    assert [p.point_key for p in store.points("R-1")] == ["n:11:catch"]  # committed already
    mass_kg = round(ctx.bench.catch_g / 1000.0, 4)
    point = proc.submit_input("weight", {"value": mass_kg, "unit": "kg", "point_key": "n:11",
                                         "repetition": 1})
    assert point["weighed_g"] == pytest.approx(mass_kg * 1000) and point["weight_source"] == "typed"
    assert [p.data for p in _weighed(store)] == [point]  # stored before the next cycle
    run(proc, ctx)
    assert proc.state == "done"


def test_unstable_readings_are_never_final(make, store):
    proc, ctx = make("flowmeter-accuracy", {**ONE_RUN, "scale_timeout_s": 3},
                     scale_mode="unstable")
    run(proc, ctx, until=lambda p, c: p.state == "waiting_input")
    assert _weighed(store) == [] and ctx.requests > 5  # kept polling
    assert "no stable reading within 3 s" in proc.awaiting.prompt
    proc.submit_input("weight", {"value": round(ctx.bench.catch_g, 1)})
    run(proc, ctx)
    assert proc.points[0]["weight_source"] == "typed"


def test_scale_errors_fall_back_to_a_typed_weight(make):
    proc, ctx = make("flowmeter-accuracy", {**ONE_RUN, "scale_timeout_s": 2},
                     scale_mode="error")
    run(proc, ctx, until=lambda p, c: p.state == "waiting_input")
    assert "scale error" in proc.awaiting.prompt
    assert any(e.kind == "warning" and "type the weight" in e.message for e in ctx.events)


def test_a_suspicious_scale_reading_needs_a_confirm(make):
    proc, ctx = make("flowmeter-accuracy", ONE_RUN)
    ctx.scale_offset_g = 500.0  # e.g. the container was not tared
    run(proc, ctx, until=lambda p, c: p.state == "waiting_input")
    req = proc.awaiting
    assert set(req.accepts) == {"confirm", "weight"}
    assert req.proposed["mass_g"] > 500 and "off the expected" in req.proposed["warning"]
    proc.submit_input("confirm", {})
    run(proc, ctx)
    p = proc.points[0]
    assert p["weight_source"] == "scale" and "off the expected" in p["weight_warning"]
    assert p["error_pct"] > 50


def test_a_typed_weight_during_polling_wins(make):
    proc, ctx = make("flowmeter-accuracy", ONE_RUN, scale_delay_cycles=50)
    run(proc, ctx, until=lambda p, c: p.awaiting is not None and not p.awaiting.required)
    assert proc.state == "running"  # polling, the typed weight is optional
    point = proc.submit_input("weight", {"value": round(ctx.bench.catch_g, 2)})
    run(proc, ctx)
    assert point["weight_source"] == "typed" and len(proc.points) == 1


def test_manual_bench_confirms_gate_and_container(make):
    # Noise-free: the catch's length (confirmed by hand, whole 0.1 s cycles) and its
    # 8 pulses are what the 0.6 % below was set on.
    proc, ctx = make("flowmeter-accuracy", {**ONE_RUN, "gate_mm": 20}, manual=True,
                     settings=GranularBenchSettings(hopper_kg=5000.0, **noise.OFF))
    prompts = []

    def operator(p, c):
        prompts.append(p.awaiting.prompt)
        if "Set the gate" in p.awaiting.prompt:
            assert c.mode == ("stop",)  # motor stopped before hands go near the gate
            c.bench.settings.gate_mm = 20.0
        auto_operator()(p, c)

    run(proc, ctx, operator=operator)
    assert proc.state == "done"
    assert [x.split(":")[0].split(".")[0] for x in prompts] == [
        "Motor stopped", "run 1/1 (11 r/min)", "run 1/1 (11 r/min)"]
    assert "place the empty container" in prompts[1] and "remove the container" in prompts[2]
    p = proc.points[0]
    assert p["error_pct"] == pytest.approx(1.96, abs=0.6)
    assert any("set it back to the configured 10 mm" in e.message for e in ctx.events)
