"""Plants against their analytic solutions (exact ZOH => equal to float precision)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.plants import GranularMotor, LiquidLine, fopdt_step_response

MOTOR = GranularMotor()


def test_static_map_matches_paper_fit_and_dead_zone():
    assert MOTOR.static_speed_rpm(5.0) == pytest.approx(58.23, abs=1e-9)
    # DOMAIN §4: 1.5 V gives 3.245 r/min (the paper measured 3), below it nothing turns.
    assert MOTOR.static_speed_rpm(1.5) == pytest.approx(15.71 * 1.5 - 20.32)
    assert MOTOR.static_speed_rpm(1.49) == 0.0
    assert MOTOR.static_speed_rpm(0.0) == 0.0
    assert MOTOR.max_speed_rpm == pytest.approx(58.23)


@pytest.mark.parametrize("dt_s", [0.001, 0.01, 0.1, 0.37, 1.0])
@pytest.mark.parametrize("voltage_v", [5.0, 3.2, 1.5])
def test_motor_step_equals_analytic_at_any_dt(dt_s, voltage_v):
    n, t = 0.0, 0.0
    horizon = 5.0
    while t < horizon - 1e-12:
        n = MOTOR.step(n, voltage_v, dt_s)
        t += dt_s
        exact = MOTOR.step_response_rpm(voltage_v, t)
        assert n == pytest.approx(exact, rel=1e-12, abs=1e-9)


def test_motor_coasts_down_to_zero_below_stop_voltage():
    n = MOTOR.step(40.0, 1.0, 1.0)
    assert n == pytest.approx(40.0 * math.exp(-1.0))


@pytest.mark.parametrize("bad", [-0.1, 5.01, float("nan")])
def test_motor_rejects_voltage_outside_physical_range(bad):
    with pytest.raises(ValueError, match="voltage_v"):
        MOTOR.step(0.0, bad, 0.1)


@pytest.mark.parametrize("dt", [0.0, -0.1, float("nan")])
def test_motor_rejects_bad_dt(dt):
    with pytest.raises(ValueError, match="dt_s"):
        MOTOR.step(0.0, 2.0, dt)


def test_motor_rejects_bad_parameters():
    with pytest.raises(ValueError, match="lag_s"):
        GranularMotor(lag_s=0)
    with pytest.raises(ValueError, match="stop_voltage_v"):
        GranularMotor(stop_voltage_v=6.0)
    with pytest.raises(ValueError, match="speed_rpm"):
        MOTOR.step(-1.0, 2.0, 0.1)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(0, 5), min_size=1, max_size=20),
    st.lists(st.floats(0, 60), min_size=1, max_size=20),
    st.floats(1e-3, 2.0),
)
def test_population_step_equals_single_steps(volts, speeds, dt):
    m = min(len(volts), len(speeds))
    u, n = np.array(volts[:m]), np.array(speeds[:m])
    pop = MOTOR.step(n, u, dt)
    single = [MOTOR.step(float(n[i]), float(u[i]), dt) for i in range(m)]
    np.testing.assert_allclose(pop, single, rtol=0, atol=0)


LINE = LiquidLine()


@pytest.mark.parametrize("dt_s", [0.1, 0.25, 0.7, 1.0, 1.3])
def test_liquid_step_matches_analytic_including_fractional_delay(dt_s):
    # tau = 6 s is not a whole number of 0.7 s or 1.3 s steps: the straddling step is split.
    sim = LINE.simulator()
    t = 0.0
    for _ in range(int(30 / dt_s)):
        y = sim.step(0.6, dt_s)
        t += dt_s
        exact = fopdt_step_response(t, 1.0, 6.0, 3.63, amplitude=0.6)
        assert y == pytest.approx(float(exact), abs=1e-12)


def test_liquid_non_integer_delay_and_variable_dt():
    line = LiquidLine(delay_s=2.35)
    sim = line.simulator()
    rng = np.random.default_rng(1)
    t = 0.0
    for _ in range(60):
        dt = float(rng.uniform(0.05, 0.5))
        y = sim.step(0.8, dt)
        t += dt
        assert y == pytest.approx(float(fopdt_step_response(t, 1, 2.35, 3.63, 0.8)), abs=1e-12)


def test_liquid_population_equals_singles_and_respects_history():
    rng = np.random.default_rng(0)
    pop = LINE.simulator(population=4)
    singles = [LINE.simulator() for _ in range(4)]
    for _ in range(100):
        u = rng.uniform(0, 1, size=4)
        yp = pop.step(u, 0.1)
        ys = [s.step(float(u[i]), 0.1) for i, s in enumerate(singles)]
        np.testing.assert_allclose(yp, ys, atol=1e-15)


def test_liquid_rejects_command_beyond_pump_limit():
    sim = LINE.simulator()
    with pytest.raises(ValueError, match="command_m3_h"):
        sim.step(1.2, 0.1)
    with pytest.raises(ValueError, match="dt_s"):
        sim.step(0.5, -1)
    with pytest.raises(ValueError, match="delay_s"):
        LiquidLine(delay_s=-1)
