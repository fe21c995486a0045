"""The simulated bench's fault arguments: every one checked by name and range before any
is applied (issue 11)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from devices.sim.bench import SimulatedBench
from devices.sim.faults import FAULT_RANGES, FLAG_FAULTS, TEXT_FAULTS, check_faults

NAMES = (*FAULT_RANGES, *FLAG_FAULTS, *TEXT_FAULTS)
ANY_VALUE = (st.none() | st.booleans() | st.integers(-10**9, 10**9) | st.text(max_size=4)
             | st.floats(allow_nan=True, allow_infinity=True) | st.lists(st.integers(),
                                                                           max_size=2))


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(NAMES), ANY_VALUE)
def test_a_fault_is_accepted_only_with_its_type_and_range(name, value):
    try:
        out = check_faults({name: value})[name]
    except ValueError as exc:
        assert str(exc).startswith(f"{name} must be ") and "\n" not in str(exc)
        return
    if name in FAULT_RANGES:
        lo, hi, _ = FAULT_RANGES[name]
        assert not isinstance(value, bool) and math.isfinite(out) and lo <= out <= hi
    elif name in FLAG_FAULTS:
        assert out is value and isinstance(value, bool)
    else:
        assert value is None or (isinstance(value, str) and len(value) == 2)


def test_unknown_faults_are_refused_with_the_known_names():
    with pytest.raises(ValueError, match=r"^unknown fault 'wheel_3_stuck'; known: "
                                         r"drop_probability, corrupt_probability"):
        check_faults({"wheel_3_stuck": True})


@pytest.fixture
def sim():
    bench = SimulatedBench("granular", now_s=lambda: 0.0)
    yield bench
    bench.stop()


@pytest.mark.parametrize("faults", [
    {"wheel_1_slip": 0.5, "drop_probability": 0.2, "outage_s": "abc"},
    {"hopper_empty": True, "wheel_1_stuck": True, "scale_error_reply": "XX"},
])
def test_bench_applies_nothing_unless_every_fault_is_valid(sim, faults):
    with pytest.raises(ValueError):
        sim.set_faults(**faults)
    assert sim.describe_faults() == {"modbus_outage": False, "sensors": {
        "wheel_1_stuck": False, "wheel_2_stuck": False, "shaft_stuck": False,
        "wheel_1_slip": 1.0}}
    assert sim.modbus_faults.apply(b"\x01")[0] == b"\x01"  # no drop, no corruption


def test_bench_applies_valid_faults(sim):
    now = sim.set_faults(wheel_1_slip=0.5, shaft_stuck=True, outage_s=60)
    assert now == {"modbus_outage": True, "sensors": {
        "wheel_1_stuck": False, "wheel_2_stuck": False, "shaft_stuck": True,
        "wheel_1_slip": 0.5}}
