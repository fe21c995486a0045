"""Sampled liquid line and PID loop: exact against LiquidLineSim, kernel == reference."""

import math

import numpy as np
import pytest

from control.cohen_coon import cohen_coon
from control.liquid_loop import (
    DelayLine,
    check_target,
    discretise,
    horizon_steps,
    pid_population,
    settling_bound_s,
    settling_over_bound,
    simulate_pid,
    simulate_pid_fast,
)
from control.pid import PIDGains
from control.plants import LiquidLine, fopdt_step_response


@pytest.mark.parametrize("delay, ts, d, f", [(6.0, 0.1, 60, 0.0), (6.05, 0.1, 60, 0.5),
                                             (0.0, 0.1, 0, 0.0), (0.04, 0.1, 0, 0.4),
                                             (6.0, 1.0, 6, 0.0), (6.0, 0.07, 85, 6 / 0.07 - 85)])
def test_delay_split(delay, ts, d, f):
    line = discretise(LiquidLine(delay_s=delay), ts)
    assert line.delay_steps == d
    assert line.delay_fraction == pytest.approx(f, abs=1e-12)
    assert line.decay_first == pytest.approx(math.exp(-f * ts / 3.63))
    assert line.decay_rest == pytest.approx(math.exp(-(1 - f) * ts / 3.63))


@pytest.mark.parametrize("delay, ts", [(6.0, 0.1), (6.05, 0.1), (0.0, 0.1), (0.04, 0.1),
                                       (5.97, 0.07), (6.0, 1.0), (2.5, 0.4)])
def test_delay_line_equals_liquid_line_sim(delay, ts):
    plant = LiquidLine(gain=0.9, delay_s=delay, lag_s=3.63)
    u = np.random.default_rng(7).uniform(0.0, 1.0, size=300)
    line, sim = DelayLine(plant, ts), plant.simulator()
    for uk in u:
        assert line.step(uk) == pytest.approx(sim.step(uk, ts), rel=1e-12, abs=1e-13)


@pytest.mark.parametrize("delay", [6.0, 6.05])
def test_open_loop_step_is_the_analytic_response(delay):
    plant = LiquidLine(delay_s=delay)
    line = DelayLine(plant, 0.1)
    y = [line.step(0.7) for _ in range(200)]
    t = 0.1 * np.arange(1, 201)
    np.testing.assert_allclose(y, fopdt_step_response(t, 1.0, delay, 3.63, 0.7), atol=1e-12)


def test_delay_line_rejects_commands_outside_the_pump_range():
    with pytest.raises(ValueError, match="command_m3_h"):
        DelayLine(LiquidLine(), 0.1).step(1.2)


GAINS = [cohen_coon().gains, PIDGains(0.6, 0.12, 0.5), PIDGains(1.71, 0.18, 2.86),
         PIDGains(0.3, 0.0, 0.0)]


@pytest.mark.parametrize("plant", [LiquidLine(), LiquidLine(delay_s=5.96, lag_s=2.0)])
def test_pid_kernel_equals_python_reference_step_by_step(plant):
    targets = np.array([0.3, 0.6, 0.8, 0.45])
    g = np.array([[x.kp, x.ki_per_s, x.kd_s] for x in GAINS])
    y, u = pid_population(g, targets, plant=plant, horizon_s=40.0)
    for p, gains in enumerate(GAINS):
        ref = simulate_pid(gains, targets[p], plant=plant, horizon_s=40.0)
        np.testing.assert_allclose(y[p], ref.measured_m3_h, rtol=0, atol=1e-13)
        np.testing.assert_allclose(u[p], ref.output_m3_h, rtol=0, atol=1e-13)
    fast = simulate_pid_fast(GAINS[0], 0.3, plant=plant, horizon_s=40.0)
    np.testing.assert_allclose(fast.measured_m3_h, y[0], atol=0)


def test_pid_loop_timing_and_clamp():
    res = simulate_pid(cohen_coon().gains, 0.6, horizon_s=50.0)
    assert res.t_s.shape == (501,) and res.t_s[-1] == pytest.approx(50.0)
    assert res.measured_m3_h[0] == 0.0
    assert res.output_m3_h.min() >= 0.0 and res.output_m3_h.max() <= 1.0
    # dead time: nothing reaches the flowmeter before tau = 6 s
    assert np.all(res.measured_m3_h[res.t_s <= 6.0 + 1e-9] == 0.0)
    assert res.measured_m3_h[61] > 0.0


def test_settling_bound_formula_and_ratio():
    b = settling_bound_s(0.6)
    assert b == pytest.approx(6.0 + 3.63 * math.log(1.0 / (1.0 - 0.98 * 0.6 / 1.0)))
    # full pump from rest reaches the 2 % band exactly at the bound
    assert fopdt_step_response(b, 1.0, 6.0, 3.63, 1.0) == pytest.approx(0.98 * 0.6)
    assert settling_bound_s(0.3) < b < settling_bound_s(0.8)
    res = simulate_pid(cohen_coon().gains, 0.6, horizon_s=60.0)
    ratio = settling_over_bound(res)
    assert ratio is not None and ratio > 1.0
    short = simulate_pid(cohen_coon().gains, 0.6, horizon_s=10.0)
    assert settling_over_bound(short) is None


@pytest.mark.parametrize("bad", [0.0, 1.0, -0.1, 1.5, float("nan")])
def test_targets_outside_the_pump_range_are_rejected(bad):
    with pytest.raises(ValueError, match="target_m3_h"):
        check_target(bad, LiquidLine())
    with pytest.raises(ValueError, match="target_m3_h"):
        simulate_pid(cohen_coon().gains, bad)


@pytest.mark.parametrize("horizon", [-1.0, 0.0, 0.1, 50.05])
def test_bad_horizon(horizon):
    with pytest.raises(ValueError, match="horizon_s"):
        horizon_steps(horizon, 0.1)


def test_population_input_checks():
    with pytest.raises(ValueError, match="gains_per_s"):
        pid_population(np.ones((2, 2)), np.array([0.3, 0.6]))
    with pytest.raises(ValueError, match="targets_m3_h"):
        pid_population(np.ones((2, 3)), np.array([0.3]))
