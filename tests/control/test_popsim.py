"""Population simulator: equal to the runtime loop step by step; in-kernel fitness terms."""

import numpy as np
import pytest

from control.calibration import OutOfRange
from control.granular import GranularController, simulate_granular
from control.metrics import granular_fitness_j, step_metrics
from control.pid import PIDGains
from control.popsim import (
    FITNESS_NAMES,
    TERM_NAMES,
    ClosedLoop,
    FitnessSpec,
    PopulationObjective,
    population_fitness,
    simulate_population,
)

TARGETS = (50.0, 35.0, 19.0, 6.5, 58.0, 3.3)


def _gains(seed: int, n: int = 24) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    kp, ki, kd = rng.uniform(0, 2, n), rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    kd[: n // 3] = 0.0  # PI controllers too
    ki[n // 3: n // 2] = 0.0
    kp[-1], ki[-1], kd[-1] = 2.0, 1.0, 1.0  # the box corner: hard saturation
    return kp, ki, kd


def _runtime(kp, ki, kd, target, ff, horizon=4.0, speed0=0.0):
    ctl = GranularController(PIDGains(kp, ki, kd), feedforward=ff)
    return simulate_granular(ctl, target, horizon_s=horizon, speed0_rpm=speed0)


@pytest.mark.parametrize("feedforward", [True, False])
@pytest.mark.parametrize("target", TARGETS)
def test_kernel_equals_runtime_controller_step_by_step(target, feedforward):
    kp, ki, kd = _gains(int(target * 10) + feedforward)
    loop = ClosedLoop(target, horizon_s=4.0, feedforward=feedforward)
    run = simulate_population(loop, kp, ki, kd)
    saturated = 0
    for i in range(kp.size):
        ref = _runtime(kp[i], ki[i], kd[i], target, feedforward)
        np.testing.assert_allclose(run.speed_rpm[i], ref.speed_rpm, rtol=0, atol=1e-12)
        np.testing.assert_allclose(run.voltage_v[i], ref.voltage_v, rtol=0, atol=1e-12)
        saturated += np.any(ref.voltage_v == 5.0) and np.any(ref.voltage_v == 0.0)
    np.testing.assert_array_equal(run.t_s, ref.t_s)
    assert saturated > 0  # both clamp limits were exercised


def test_kernel_equals_runtime_from_a_nonzero_start_and_downward_step():
    kp, ki, kd = _gains(7, n=8)
    for speed0, target in ((20.0, 40.0), (50.0, 10.0)):
        loop = ClosedLoop(target, horizon_s=3.0, speed0_rpm=speed0)
        run = simulate_population(loop, kp, ki, kd)
        fit, terms = population_fitness(loop, kp, ki, kd)
        for i in range(kp.size):
            ref = _runtime(kp[i], ki[i], kd[i], target, True, 3.0, speed0)
            np.testing.assert_allclose(run.speed_rpm[i], ref.speed_rpm, rtol=0, atol=1e-12)
            j = granular_fitness_j(ref.t_s, ref.speed_rpm, target)
            assert fit[i] == pytest.approx(j, rel=1e-12)
            m = step_metrics(ref.t_s, ref.speed_rpm, target)
            assert terms[i, 4] == pytest.approx(m.overshoot_pct, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("feedforward", [True, False])
def test_in_kernel_j_and_terms_equal_metrics(feedforward):
    kp, ki, kd = _gains(11, n=30)
    unsettled = 0
    for target in TARGETS:
        loop = ClosedLoop(target, horizon_s=5.0, feedforward=feedforward)
        fit, terms = population_fitness(loop, kp, ki, kd, "j")
        for i in range(kp.size):
            ref = _runtime(kp[i], ki[i], kd[i], target, feedforward, 5.0)
            j = granular_fitness_j(ref.t_s, ref.speed_rpm, target)
            assert fit[i] == pytest.approx(j, rel=1e-12, abs=1e-12)
            m = step_metrics(ref.t_s, ref.speed_rpm, target)
            row = dict(zip(TERM_NAMES, terms[i], strict=True))
            assert row["itse"] == pytest.approx(m.itse, rel=1e-12)
            assert row["itae"] == pytest.approx(m.itae, rel=1e-12)
            assert row["iae"] == pytest.approx(m.iae, rel=1e-12)
            assert row["overshoot_pct"] == pytest.approx(m.overshoot_pct, rel=1e-12, abs=1e-12)
            if m.settling_time_s is None:
                unsettled += 1
                assert np.isnan(row["settling_time_s"])
            else:
                assert row["settling_time_s"] == pytest.approx(m.settling_time_s, abs=1e-12)
    assert unsettled > 0  # the finite penalty path was exercised


def test_custom_weights_and_penalty_follow_metrics():
    kp, ki, kd = _gains(3, n=10)
    spec = FitnessSpec("j", weights=(0.5, 0.0, 1.0), unsettled_penalty_s=7.0)
    loop = ClosedLoop(19.0, horizon_s=3.0, feedforward=False)
    fit, _ = population_fitness(loop, kp, ki, kd, spec)
    for i in range(kp.size):
        ref = _runtime(kp[i], ki[i], kd[i], 19.0, False, 3.0)
        j = granular_fitness_j(ref.t_s, ref.speed_rpm, 19.0, w1=0.5, w2=0.0, w3=1.0,
                               unsettled_penalty_s=7.0)
        assert fit[i] == pytest.approx(j, rel=1e-12)


def test_time_optimal_is_lexicographic_settling_then_itae():
    kp, ki, kd = _gains(5, n=40)
    loop = ClosedLoop(35.0, horizon_s=5.0)
    fit, terms = population_fitness(loop, kp, ki, kd, "time-optimal")
    settle = np.where(np.isnan(terms[:, 3]), 10.0, terms[:, 3])  # 2 x horizon
    penalty = np.maximum(0.0, terms[:, 4] - 2.0)
    tie = fit - settle - penalty
    assert np.all((tie >= 0.0) & (tie < loop.sample_time_s))
    q = terms[:, 1] / 35.0
    np.testing.assert_allclose(tie, 0.1 * q / (1 + q), rtol=1e-12)


def test_itae_fitness_is_the_itae_term():
    kp, ki, kd = _gains(9, n=6)
    loop = ClosedLoop(50.0)
    fit, terms = population_fitness(loop, kp, ki, kd, "itae")
    np.testing.assert_array_equal(fit, terms[:, 1])


def test_objective_matches_population_fitness_and_counts():
    kp, ki, kd = _gains(2, n=12)
    loop = ClosedLoop(19.0)
    obj = PopulationObjective(loop, "time-optimal")
    np.testing.assert_array_equal(obj(np.column_stack([kp, ki, kd])),
                                  population_fitness(loop, kp, ki, kd, "time-optimal")[0])
    assert obj.evaluations == 12 and obj.spec.name == "time-optimal"


def test_bad_inputs_raise_value_errors_naming_the_argument():
    with pytest.raises(OutOfRange):
        ClosedLoop(64.7)
    with pytest.raises(OutOfRange):
        ClosedLoop(3.0)
    with pytest.raises(ValueError, match="horizon_s"):
        ClosedLoop(35.0, horizon_s=-1.0)
    with pytest.raises(ValueError, match="sample_time_s"):
        ClosedLoop(35.0, sample_time_s=0.0)
    with pytest.raises(ValueError, match="fitness"):
        FitnessSpec("ise")
    loop = ClosedLoop(35.0)
    with pytest.raises(ValueError, match="kp"):
        population_fitness(loop, [-1.0], [0.0], [0.0])
    with pytest.raises(ValueError, match="equal length"):
        simulate_population(loop, [1.0, 2.0], [0.0], [0.0])
    obj = PopulationObjective(loop)
    with pytest.raises(ValueError, match="shape"):
        obj(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="finite"):
        obj(np.array([[np.nan, 0.0, 0.0]]))
    assert FITNESS_NAMES[0] == "j"
