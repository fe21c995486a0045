import math
import time

import pytest

from app.engine.clock import (
    Clock,
    FakeClock,
    RealClock,
    ScaledClock,
    SteppedClock,
    make_clock,
)


def test_real_clock_is_monotonic_and_sleeps_until_deadline():
    clock = RealClock()
    assert isinstance(clock, Clock) and not clock.is_simulated
    t0 = clock.now_s()
    clock.sleep_until(t0 + 0.02)
    elapsed_s = clock.now_s() - t0
    assert 0.02 <= elapsed_s < 0.2
    before = time.monotonic()
    clock.sleep_until(t0 - 1.0)  # past: returns at once
    assert time.monotonic() - before < 0.01


def test_scaled_clock_runs_faster_and_sleeps_the_scaled_interval():
    clock = ScaledClock(10.0)
    assert clock.is_simulated and isinstance(clock, Clock)
    assert 0.0 <= clock.now_s() < 0.5  # starts at start_s = 0
    real0 = time.monotonic()
    clock.sleep_until(clock.now_s() + 0.5)  # 0.5 simulated s = 0.05 real s
    real_s = time.monotonic() - real0
    assert 0.045 <= real_s < 0.3
    assert clock.now_s() >= 0.5


@pytest.mark.parametrize("bad", [0, -1, math.nan, math.inf, "x", True])
def test_scaled_clock_rejects_bad_scale(bad):
    with pytest.raises(ValueError, match="scale"):
        ScaledClock(bad)


def test_stepped_clock_jumps_and_notifies_listeners():
    clock = SteppedClock()
    assert clock.is_simulated and isinstance(clock, Clock) and FakeClock is SteppedClock
    seen = []
    clock.add_listener(seen.append)
    real0 = time.monotonic()
    clock.sleep_until(5.0)
    assert time.monotonic() - real0 < 0.01
    assert clock.now_s() == 5.0 and seen == [5.0]
    clock.sleep_until(3.0)  # the past: no move, no notification
    assert clock.now_s() == 5.0 and seen == [5.0]
    clock.advance(0.25)
    assert clock.now_s() == 5.25 and seen == [5.0, 5.25]
    clock.advance(0.0)
    assert seen == [5.0, 5.25]
    clock.remove_listener(seen.append)
    clock.advance(1.0)
    assert seen == [5.0, 5.25]


def test_stepped_clock_errors():
    clock = SteppedClock()
    with pytest.raises(ValueError, match="dt_s"):
        clock.advance(-0.1)
    with pytest.raises(ValueError, match="t_s"):
        clock.sleep_until(math.nan)
    with pytest.raises(TypeError, match="on_advance"):
        clock.add_listener(42)
    with pytest.raises(ValueError, match="not registered"):
        clock.remove_listener(print)
    clock.add_listener(lambda t_s: clock.sleep_until(t_s + 1.0))
    with pytest.raises(RuntimeError, match="listener"):
        clock.advance(1.0)


def test_make_clock_choices():
    assert isinstance(make_clock(None, simulated=False), RealClock)
    assert isinstance(make_clock(1, simulated=False), RealClock)
    assert isinstance(make_clock(1.0, simulated=True), RealClock)
    assert isinstance(make_clock("max", simulated=True), SteppedClock)
    assert isinstance(make_clock("MAX", simulated=True), SteppedClock)
    scaled = make_clock(2.5, simulated=True)
    assert isinstance(scaled, ScaledClock) and scaled.scale == 2.5
    assert make_clock("0.5", simulated=True).scale == 0.5


@pytest.mark.parametrize("scale", [2.0, 0.5, "max"])
def test_make_clock_refuses_time_scale_on_real_devices(scale):
    with pytest.raises(ValueError, match="Real devices always run in real time"):
        make_clock(scale, simulated=False)


@pytest.mark.parametrize("bad", [0, -2, math.nan, math.inf, "fast", True, [1], 1e9, "1e9", 0.05,
                                 100.5, "0"])
def test_make_clock_rejects_bad_time_scale(bad):
    with pytest.raises(ValueError, match="time_scale"):
        make_clock(bad, simulated=True)


def test_make_clock_rejects_non_bool_simulated():
    with pytest.raises(ValueError, match="simulated"):
        make_clock(None, simulated="yes")
