"""GA, PSO, PSO-GA, the PID tuners and the segmented schedule."""

import numpy as np
import pytest

from control.ga import best_distinct, ga
from control.granular import GranularController, minimum_time_bound_s, simulate_granular
from control.metrics import step_metrics
from control.pso import pso, pso_ga
from control.schedule import SEGMENT_REFERENCE_RPM, GainSchedule
from control.tuning import (
    PAPER_GAIN_BOUNDS,
    RASTRIGIN_BOUNDS,
    SearchSettings,
    rastrigin,
    rastrigin_check,
    tune_pid,
    tune_segmented,
)


def sphere(x):
    return np.sum((x - 0.3) ** 2, axis=1)


class Recorder:
    """An objective that remembers every point it was asked for."""

    def __init__(self, f):
        self.f, self.points = f, []

    def __call__(self, x):
        self.points.append(x.copy())
        return self.f(x)


# ----------------------------------------------------------------------------- Rastrigin
def test_rastrigin_is_g16():
    z = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, -0.5]])
    expected = [20 + a * a + b * b - 10 * (np.cos(2 * np.pi * a) + np.cos(2 * np.pi * b))
                for a, b in z]
    np.testing.assert_allclose(rastrigin(z), expected, atol=1e-12)
    assert rastrigin(z)[0] == 0.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rastrigin_check_pso_and_hybrid_reach_optimum_ga_near(seed):
    curves = rastrigin_check(seed)
    assert curves["pso"].final_error < 1e-6
    assert curves["pso-ga"].final_error < 1e-6
    assert curves["ga"].final_error < 0.5  # GA alone gets close, not below 1e-6
    for c in curves.values():
        assert c.history.size == 101
        assert np.all(np.diff(c.history) <= 0.0)  # best-so-far curves
    hybrid, plain = curves["pso-ga"].iterations_to_threshold, curves["pso"].iterations_to_threshold
    assert hybrid is not None and plain is not None
    assert hybrid < plain  # seeded by the GA, the swarm converges sooner


def test_rastrigin_check_is_reproducible():
    a, b = rastrigin_check(4), rastrigin_check(4)
    for name in a:
        np.testing.assert_array_equal(a[name].history, b[name].history)


# ----------------------------------------------------------------------------- GA / PSO
def test_ga_respects_bounds_elitism_and_counts_evaluations():
    rec = Recorder(sphere)
    res = ga(rec, [(0, 1), (0, 2), (-1, 1)], np.random.default_rng(0), population=20,
             generations=30)
    pts = np.concatenate(rec.points)
    assert pts.shape[0] == res.evaluations == 20 + 30 * 19
    assert np.all(pts >= [0, 0, -1]) and np.all(pts <= [1, 2, 1])
    assert np.all(np.diff(res.history) <= 0) and res.history[-1] == res.best_value
    assert res.best_value < 1e-2
    # the hall of fame: best first, distinct rows
    assert np.all(np.diff(res.top_values) >= 0) and len({tuple(r) for r in res.top_x}) == 10


def test_ga_clipping_lands_exactly_on_bounds():
    # Optimum outside the box: the clipped mutation reaches the bound exactly.
    res = ga(lambda x: np.sum((x + 1.0) ** 2, axis=1), [(0, 1), (0, 1)],
             np.random.default_rng(1), population=20, generations=50)
    assert np.all(res.best_x == 0.0)


def test_pso_bounds_zero_velocity_and_seeding():
    rec = Recorder(sphere)
    seeds = np.full((4, 3), 0.9)
    res = pso(rec, [(0, 1)] * 3, np.random.default_rng(0), iterations=20, init_x=seeds,
              init_values=sphere(seeds))
    assert res.evaluations == 4 * 20  # the seeds' values were given, not re-evaluated
    pts = np.concatenate(rec.points)
    assert np.all((pts >= 0) & (pts <= 1))
    # Identical seeds at zero velocity with pbest = gbest: the swarm cannot move.
    np.testing.assert_array_equal(pts, 0.9)


def test_pso_ga_seeds_the_swarm_with_the_ga_best_distinct():
    res = pso_ga(sphere, [(0, 1)] * 3, np.random.default_rng(3), population=20,
                 generations=20, iterations=10)
    assert res.ga.top_x.shape == (10, 3)
    assert res.pso.history[0] == res.ga.best_value  # PSO starts from the GA's best
    assert res.best_value <= res.ga.best_value
    assert res.evaluations == res.ga.evaluations + 10 * 10


def test_best_distinct_drops_duplicates():
    x = np.array([[1.0, 2.0], [0.0, 0.0], [1.0, 2.0], [3.0, 3.0]])
    f = np.array([1.0, 5.0, 1.0, 0.5])
    tx, tf = best_distinct(x, f, 3)
    np.testing.assert_array_equal(tx, [[3, 3], [1, 2], [0, 0]])
    np.testing.assert_array_equal(tf, [0.5, 1.0, 5.0])


def test_search_argument_errors():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="bounds"):
        ga(sphere, [(1, 0)], rng)
    with pytest.raises(ValueError, match="rng"):
        ga(sphere, [(0, 1)], 0)
    with pytest.raises(ValueError, match="objective"):
        pso(lambda x: -np.ones(len(x)), [(0, 1)], rng)
    with pytest.raises(ValueError, match="method"):
        SearchSettings().run("de", sphere, [(0, 1)], rng)
    with pytest.raises(ValueError, match="method"):
        tune_pid(50, seed=0, method="anneal")
    with pytest.raises(ValueError, match="seed"):
        tune_pid(50, seed=-1)


# ----------------------------------------------------------------------------- PID tuning
SMALL = SearchSettings(population=20, generations=20, particles=5, iterations=10)


@pytest.mark.parametrize("method", ["ga", "pso", "pso-ga"])
def test_tune_pid_is_seeded_and_reproducible(method):
    a = tune_pid(35.0, seed=5, method=method, settings=SMALL)
    b = tune_pid(35.0, seed=5, method=method, settings=SMALL)
    c = tune_pid(35.0, seed=6, method=method, settings=SMALL)
    assert a.gains == b.gains and a.fitness_value == b.fitness_value
    np.testing.assert_array_equal(a.history, b.history)
    assert a.gains != c.gains
    lo, hi = np.array(PAPER_GAIN_BOUNDS).T
    g = np.array([a.gains.kp, a.gains.ki_per_s, a.gains.kd_s])
    assert np.all((g >= lo) & (g <= hi))


def test_paper_settings_pso_ga_beats_or_equals_ga_at_50_rpm():
    ga_t = tune_pid(50.0, seed=0, method="ga")
    hybrid = tune_pid(50.0, seed=0, method="pso-ga")
    assert ga_t.evaluations == 50 + 200 * 49
    assert hybrid.evaluations == ga_t.evaluations + 10 * 50
    assert hybrid.fitness_value <= ga_t.fitness_value  # same GA stream, then refined


def _check_schedule_meets_bound(schedule: GainSchedule) -> None:
    for target in SEGMENT_REFERENCE_RPM:
        res = simulate_granular(GranularController(schedule), target, horizon_s=20.0)
        assert res.voltage_v.min() >= 0.0 and res.voltage_v.max() <= 5.0
        m = step_metrics(res.t_s, res.speed_rpm, target)
        assert m.settling_time_s is not None
        assert m.settling_time_s <= minimum_time_bound_s(target) + 0.2 + 1e-9, target
        assert m.overshoot_pct <= 2.0, target


@pytest.mark.parametrize("fitness", ["j", "time-optimal"])
def test_segmented_schedule_settles_within_bound_plus_0_2_s(fitness):
    st = tune_segmented(2024, fitness=fitness)  # paper settings, feed-forward on
    assert st.schedule.key == "voltage_v"
    assert [s.reference_rpm for s in st.segments] == list(SEGMENT_REFERENCE_RPM)
    assert [(s.low_v, s.high_v) for s in st.segments] == [(4, 5), (3, 4), (2, 3), (1.5, 2)]
    assert all(len(s.run_values) == 5 and s.fitness_value == min(s.run_values)
               for s in st.segments)
    _check_schedule_meets_bound(st.schedule)
    assert GainSchedule.from_dict(st.schedule.to_dict()) == st.schedule


def test_segmented_tuning_is_reproducible_and_seed_dependent():
    small = SearchSettings(population=10, generations=5, particles=3, iterations=3)
    a = tune_segmented(1, runs=2, settings=small)
    b = tune_segmented(1, runs=2, settings=small)
    c = tune_segmented(2, runs=2, settings=small)
    assert a.schedule == b.schedule and a.schedule != c.schedule


def test_segmented_rejects_reference_outside_its_segment():
    with pytest.raises(ValueError, match="references_rpm"):
        tune_segmented(0, references_rpm=(50, 35, 19, 12), runs=1,
                       settings=SearchSettings(population=4, generations=1, iterations=1))


def test_rastrigin_bounds_are_the_classic_box():
    assert RASTRIGIN_BOUNDS == ((-5.12, 5.12), (-5.12, 5.12))
