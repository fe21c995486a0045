"""The Hall-predictive controller: observer, control law and the sensor-faithful loop.

Golden values are hand-derived where a formula is checked (the boost mismatch, the
step bound); closed-loop checks run the compiled kernel on plants of the narrow grid and
assert the issue's criteria on the true speed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from control import hall_kernel as hk
from control import hall_sim as hs
from control.calibration import PAPER_CALIBRATION as CAL
from control.calibration import OutOfRange
from control.hall_control import (
    HALL_DEFAULT,
    HallController,
    HallReading,
    model_vector,
    segment_params,
)
from control.robust_tuning import (
    RobustSpec,
    boost_mismatch_pct,
    ff_mismatch_pct,
    step_bound_s,
    tune_robust_segmented,
)
from control.schedule import PAPER_TABLE2

MODEL = model_vector(CAL)


def gains_for(target_rpm: float) -> np.ndarray:
    seg = HALL_DEFAULT.segments[HALL_DEFAULT.index_for(
        CAL.check_reachable_speed(target_rpm).voltage_v)]
    return np.array(segment_params(seg))


def test_controller_refuses_unreachable_targets_and_plain_schedules():
    c = HallController(HALL_DEFAULT)
    with pytest.raises(OutOfRange, match="r/min"):
        c.set_target_rpm(70.0)
    with pytest.raises(ValueError, match="correction gain"):
        HallController(PAPER_TABLE2)
    with pytest.raises(ValueError, match="target_rpm must be set"):
        c.cycle(HallReading(0, 0, 0, 0), hk.MODE_CLOSED)


def test_prediction_follows_the_model_exactly_between_edges():
    """No edge yet: the prediction is the calibration's first-order lag under the held
    voltage (exact ZOH), 5 V from rest -> n_max (1 - e^-t)."""
    c = HallController(HALL_DEFAULT)
    c.cycle(HallReading(0, 0, 0, 0), hk.MODE_OPEN, open_voltage_v=5.0)
    for k in range(1, 6):
        c.cycle(HallReading(100 * k, 0, 0, 0), hk.MODE_OPEN, open_voltage_v=5.0)
    n_max = 15.71 * 5.0 - 20.32
    assert c.predicted_rpm == pytest.approx(n_max * (1 - math.exp(-0.5)), rel=1e-12)


def test_a_missing_edge_slows_a_model_that_runs_ahead():
    """The model says 58 r/min, the shaft gives no edge for 1 s: it turned less than a
    quarter turn, so the mean speed is below 15 r/min and the bias goes negative."""
    c = HallController(HALL_DEFAULT)
    for k in range(40):
        c.cycle(HallReading(100 * k, 0, 0, 0), hk.MODE_OPEN, open_voltage_v=5.0)
    assert c.bias_rpm < -10.0
    assert c.predicted_rpm < 0.6 * (15.71 * 5.0 - 20.32)


def test_edge_corrections_remove_a_gain_error():
    """Plant gain -5 %, dead zone +0.05 V: the feed-forward is 6.5 % short at 19 r/min;
    the edges bring the true speed within 0.5 % (mean of the last 30 % of the window)."""
    plant = hs.HallPlant(0.95, 0.05, 1.0, phase=0.3)
    _, n, _, m = hs.simulate_hall(MODEL, plant, gains_for(19.0), hs.HallCase(19.0, 20.0))
    assert abs(m[2]) <= 0.5  # steady error %
    assert m[3] <= 1.0  # tail peak-to-peak %
    assert n[-1] == pytest.approx(19.0, rel=0.01)


@pytest.mark.parametrize("target", [50.0, 35.0, 19.0, 6.5])
def test_nominal_plant_settles_at_the_minimum_time_bound(target):
    """With the calibration right the prediction is the truth: settling (2 %) within
    bound + 0.3 s, overshoot <= 2 %, steady error <= 0.5 % on the true speed."""
    case = RobustSpec().case(target, CAL)
    _, _, _, m = hs.simulate_hall(MODEL, hs.HallPlant(phase=0.25), gains_for(target), case)
    assert m[0] <= step_bound_s(0.0, target, CAL) + 0.3
    assert m[1] <= 2.0 and abs(m[2]) <= 0.5


def test_kernel_population_equals_single_runs():
    plants = hs.plant_grid(5, 0.05, 20)[:3]
    x = np.array([gains_for(19.0), [0.3, 0.1, 0.0, 0.5]])
    case = hs.HallCase(19.0, 8.0)
    pop = hs.population_metrics(MODEL, plants, x, case)
    for i in range(2):
        for p, plant in enumerate(plants):
            _, _, _, m = hs.simulate_hall(MODEL, plant, x[i], case)
            np.testing.assert_array_equal(pop[i, p], m)


def test_open_loop_allowances_by_hand():
    """Gain +5 %, dead zone -0.05 V at 6.5 r/min: u_ff = 26.82/15.71 = 1.7072 V; the plant
    gives 1.05 * 15.71 * (1.7072 - 1.2935 + 0.05) = 7.649 -> 17.7 % (the issue's 17.6)."""
    p = hs.HallPlant(1.05, -0.05, 1.0)
    assert ff_mismatch_pct(p, 6.5, CAL) == pytest.approx(17.68, abs=0.02)
    # Lag -20 % at 35 r/min from rest: the model reaches 35 at t = -ln(1 - 35/58.23) =
    # 0.9188 s; the plant (n_max 61.97 r/min, T 0.8 s) is at 61.97 (1 - e^-1.1485) =
    # 42.31 -> 20.9 % past.
    fast = hs.HallPlant(1.05, -0.05, 0.8)
    assert boost_mismatch_pct(fast, 35.0, CAL) == pytest.approx(20.9, abs=0.1)


def test_step_bound_by_hand():
    # 50 -> 19 r/min at 0 V: 50 e^-t = 19 + 0.02 * 31 -> t = ln(50 / 19.62) = 0.935 -> 1.0 s.
    assert step_bound_s(50.0, 19.0, CAL) == pytest.approx(1.0)
    # 19 -> 35 at 5 V (n_max 58.23): t = ln((58.23 - 19) / (58.23 - 34.68)) = 0.510 -> 0.6.
    assert step_bound_s(19.0, 35.0, CAL) == pytest.approx(0.6)


def test_builtin_schedule_is_what_the_robust_tuner_gives_with_seed_8():
    """HALL_DEFAULT is reproducible: the robust PSO-GA with seed 8 gives it (4 decimals)."""
    tuned = tune_robust_segmented(8)
    for got, want in zip(tuned.schedule.segments, HALL_DEFAULT.segments, strict=True):
        assert (got.low, got.high, got.reference_rpm) == (want.low, want.high,
                                                          want.reference_rpm)
        np.testing.assert_allclose(
            [got.gains.kp, got.gains.ki_per_s, got.gains.kd_s, got.correction],
            [want.gains.kp, want.gains.ki_per_s, want.gains.kd_s, want.correction],
            atol=5e-5)


# ------------------------------------------------------------------ the magnet ring
OFFSETS = (0.004, -0.006, 0.002, -0.001)  # magnet m sits at (m + OFFSETS[m % 4]) / 4 rev


def _edges(speed_rpm: float, t0_s: float, t1_s: float, first: int) -> list[tuple[int, float]]:
    """(count, time) of every edge of a shaft turning at ``speed_rpm`` from ``t0_s`` (at
    magnet ``first - 1``) until ``t1_s``."""
    out, m = [], first
    rev_s = 60.0 / speed_rpm
    while True:
        t = t0_s + (m - first + 1 + OFFSETS[m % 4] - OFFSETS[(first - 1) % 4]) / 4 * rev_s
        if t > t1_s:
            return out
        out.append((m, t))
        m += 1


def _feed(c: HallController, edges: list[tuple[int, float]], t_end_s: float
          ) -> list[tuple[float, ...]]:
    """Read the registers every 100 ms (open loop, the edges' times in 0.1 ms ticks as
    the PLC stamps them) up to ``t_end_s``; the learnt spacing after every read."""
    raw, last, count, k, seen = [], 0, 0, 0, []
    while 100 * k <= t_end_s * 1000:
        clock = 100 * k
        while last < len(edges) and edges[last][1] * 1000 <= clock:
            count, t = edges[last]
            raw.append(int(round(t * 1e4)))
            last += 1
        period = raw[-1] - raw[-2] if len(raw) >= 2 else 0
        c.cycle(HallReading(clock, count, period, raw[-1] if raw else 0), hk.MODE_OPEN,
                open_voltage_v=3.0)
        seen.append(c.spacing_errors)
        k += 1
    return seen


def test_spacing_errors_are_learnt_on_a_steady_shaft_and_survive_a_standstill():
    """Gap ending at magnet m: (1 + off_m - off_{m-1}) / 4 of a turn -> its error is
    off_m - off_{m-1}; a steady shaft teaches it to the PLC's 0.1 ms stamps (3e-4 of a
    spacing at 30 r/min). After a 5 s standstill the first period spans the stop: it must
    teach nothing."""
    want = [OFFSETS[k] - OFFSETS[(k - 1) % 4] for k in range(4)]
    run1 = _edges(30.0, 0.0, 40.0, 1)
    stop_s = run1[-1][1]
    run2 = _edges(30.0, stop_s + 5.0, stop_s + 45.0, run1[-1][0] + 1)
    c = HallController(HALL_DEFAULT)
    _feed(c, run1, stop_s + 4.9)
    np.testing.assert_allclose(c.spacing_errors, want, atol=3e-4)
    c = HallController(HALL_DEFAULT)
    seen = np.array(_feed(c, run1 + run2, stop_s + 45.0))
    after = seen[int((stop_s + 4.9) * 10):]
    assert np.max(np.abs(after - want)) < 5e-4
    np.testing.assert_allclose(c.spacing_errors, want, atol=3e-4)


def test_the_ring_no_longer_moves_the_voltage_on_the_wide_grid():
    """Gain +20 %, dead zone -0.2 V, lag -20 %, the ring's errors of the simulated bench's
    seed: phase 1 passed the ring's +-0.5 % per edge on to the voltage (1.2 % peak to peak
    of speed at 35 r/min); with the learnt spacing the tail is under 1 %."""
    rng = np.random.default_rng([1, 4])
    offsets = tuple(float(x) for x in rng.normal(0.0, 0.005, 4))
    plant = hs.HallPlant(1.2, -0.2, 0.8, offsets)
    _, n, _, m = hs.simulate_hall(MODEL, plant, gains_for(35.0),
                                  hs.HallCase(35.0, horizon_s=30.0))
    assert m[3] <= 1.0, m
    assert abs(m[2]) <= 0.5, m


def test_a_saturated_rise_lands_the_model_on_the_target():
    """Rest -> 35 r/min on the nominal plant: full voltage, then one cycle at a voltage
    between the feed-forward and 5 V that lands the model on the target, then holding;
    the overshoot of the truth stays within the DA's and the ring's resolution."""
    _, n, u, m = hs.simulate_hall(MODEL, hs.HallPlant(), gains_for(35.0),
                                  hs.HallCase(35.0, horizon_s=10.0))
    ff = CAL.voltage_for_speed_v(35.0)
    boost = int(np.argmax(u < 5.0))
    assert boost > 0 and ff + 0.05 < u[boost] < 5.0
    assert m[1] <= 0.5, m


def test_what_was_learnt_at_one_speed_carries_to_another_as_a_gain():
    """Plant g1.05 dz+0.05 lag1.2 (the narrow grid's corner the bias-and-lag observer
    missed): after running at 50 and 35 r/min the observer starts 19 r/min with what it
    learnt there. Carried as a bias (sigma_gain 0) it raises the feed-forward by the
    whole error seen at 35-50 r/min and the start overshoots past its allowance
    (2.66 %: 2 % + the feed-forward mismatch); carried mostly as a gain error it scales
    with n(Vc) and the start lands within 1 %."""
    plant = hs.HallPlant(1.05, 0.05, 1.2, phase=0.5)
    targets = np.concatenate([np.zeros(60), np.full(80, 50.0), np.zeros(60),
                              np.full(95, 35.0), np.zeros(60), np.full(300, 19.0)])
    gains = np.array([gains_for(50.0)] * 140 + [gains_for(35.0)] * 155
                     + [gains_for(19.0)] * 360)
    overshoot = {}
    for sigma_gain in (0.0, 0.1):
        n, _ = hs.simulate_sequence(model_vector(CAL, sigma_gain=sigma_gain), plant, gains,
                                    targets)
        m = np.empty(hs.N_METRICS)
        hk.sim_metrics(n[-300:], 19.0, 0.0, 0.1, m)
        assert abs(m[2]) <= 0.5  # steady error either way
        overshoot[sigma_gain] = m[1]
    allowance = 2.0 + ff_mismatch_pct(plant, 19.0, CAL)
    assert allowance == pytest.approx(2.66, abs=0.01)
    assert overshoot[0.0] > allowance
    assert overshoot[0.1] <= 1.0


def test_a_steady_excess_is_shared_between_bias_and_gain():
    """Open loop at 3 V (n(Vc) = 26.82 r/min) on a shaft turning 10 % faster: the
    prediction converges to the measured speed and the excess (2.68 r/min) is shared by
    the least-norm split, bias : gain x n = sd^2 : sk^2 n^2 = 9 : 7.188 (3 r/min, 10 %
    priors), so both estimates are positive and together explain it."""
    c = HallController(HALL_DEFAULT)
    n_model = CAL.speed.slope_rpm_per_v * 3.0 + CAL.speed.intercept_rpm
    _feed(c, _edges(1.10 * n_model, 0.0, 40.0, 1), 40.0)
    excess = 0.10 * n_model
    assert c.predicted_rpm == pytest.approx(1.10 * n_model, rel=0.005)
    assert c.gain_error > 0.0 and c.bias_rpm > 0.0
    assert c.gain_error * n_model + c.bias_rpm == pytest.approx(excess, rel=0.005)
    assert c.gain_error * n_model / c.bias_rpm == pytest.approx(7.188 / 9.0, rel=0.01)
    assert model_vector(CAL, gain_max=0.05)[hk.M_GMAX] == 0.05
    with pytest.raises(ValueError, match="sigma_gain"):
        model_vector(CAL, sigma_gain=-1.0)
