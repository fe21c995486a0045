"""Bat algorithm over the BP-PID initial weights: reproducible, exact early stop, and
BA-BP-PID beats BP-PID (same seed) and Cohen-Coon PID on ITAE at 0.3, 0.6, 0.8 m^3/h."""

import numpy as np
import pytest

import control.bat as bat
from control.bat import BatSettings, tune_ba_bp_pid
from control.bppid import N_WEIGHTS, bp_pid_population, random_weights, simulate_bp_pid_fast
from control.cohen_coon import cohen_coon
from control.liquid_loop import simulate_pid

SETPOINTS = (0.3, 0.6, 0.8)


def test_same_seed_same_weights_and_curve():
    a = tune_ba_bp_pid(4, population=12, iterations=25)
    b = tune_ba_bp_pid(4, population=12, iterations=25)
    np.testing.assert_array_equal(a.weights, b.weights)
    np.testing.assert_array_equal(a.convergence, b.convergence)
    c = tune_ba_bp_pid(5, population=12, iterations=25)
    assert not np.array_equal(a.weights, c.weights)


def test_result_is_consistent():
    res = tune_ba_bp_pid(1, population=10, iterations=30, target_m3_h=SETPOINTS)
    assert res.weights.shape == (N_WEIGHTS,)
    assert np.all(np.abs(res.weights) <= BatSettings().weight_bound)
    assert res.convergence.shape == (31,)
    assert np.all(np.diff(res.convergence) <= 0.0)
    assert res.convergence[-1] == res.itae
    assert bp_pid_population(res.weights[None], SETPOINTS)[0] == pytest.approx(res.itae,
                                                                                rel=1e-12)
    assert res.targets_m3_h == SETPOINTS and res.horizon_s == 50.0


def test_early_stop_changes_nothing(monkeypatch):
    fast = tune_ba_bp_pid(2, population=10, iterations=20)

    def no_stop(z, targets, thresholds=None, **kw):
        return bp_pid_population(z, targets, **kw)

    monkeypatch.setattr(bat, "bp_pid_population", no_stop)
    full = tune_ba_bp_pid(2, population=10, iterations=20)
    np.testing.assert_array_equal(fast.weights, full.weights)
    np.testing.assert_array_equal(fast.convergence, full.convergence)
    assert fast.accepted == full.accepted


def test_ba_improves_on_its_initial_population_at_the_paper_setpoint():
    res = tune_ba_bp_pid(0, population=20, iterations=60)
    assert res.targets_m3_h == (0.6,)
    assert res.convergence[-1] < res.convergence[0]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ba_bp_pid_beats_bp_pid_and_cohen_coon(seed):
    """Tuned over the three setpoints (reduced to 100 iterations for test time)."""
    res = tune_ba_bp_pid(seed, iterations=100, target_m3_h=SETPOINTS)
    bp = random_weights(np.random.default_rng(seed))
    cc = cohen_coon().gains
    for r in SETPOINTS:
        ba_itae = simulate_bp_pid_fast(res.weights, r).itae
        assert ba_itae < simulate_bp_pid_fast(bp, r).itae
        assert ba_itae < simulate_pid(cc, r).itae


@pytest.mark.parametrize("kwargs, name", [({"population": 1}, "population"),
                                          ({"iterations": -1}, "iterations"),
                                          ({"target_m3_h": 1.2}, "target_m3_h"),
                                          ({"target_m3_h": ()}, "target_m3_h"),
                                          ({"horizon_s": -5.0}, "horizon_s")])
def test_bad_inputs_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        tune_ba_bp_pid(0, **kwargs)


def test_bad_seed_and_settings():
    with pytest.raises(ValueError, match="seed"):
        tune_ba_bp_pid(-1)
    with pytest.raises(ValueError, match="weight_bound"):
        BatSettings(weight_bound=0)
