"""BP-PID (L10-23): one hand-computed learning step, kernel == Python reference."""

import math

import numpy as np
import pytest

from control.bppid import (
    N_WEIGHTS,
    BPNetwork,
    BPPIDController,
    BPSettings,
    bp_pid_population,
    random_weights,
    simulate_bp_pid,
    simulate_bp_pid_fast,
)
from control.metrics import liquid_itae
from control.plants import LiquidLine

ETA, ALPHA = 0.28, 0.04


def _tiny_weights():
    """Only hidden neuron 0 is wired: w2[0] = (0.2, -0.1, 0.3, 0.5), w3[:, 0] = (0.4, -0.2, 0.1)."""
    w2 = np.zeros((5, 4))
    w2[0] = [0.2, -0.1, 0.3, 0.5]
    w3 = np.zeros((3, 5))
    w3[:, 0] = [0.4, -0.2, 0.1]
    return np.concatenate([w2.ravel(), w3.ravel()]), w2, w3


def test_one_weight_update_by_hand():
    w, w2, w3 = _tiny_weights()
    net = BPNetwork(w)
    r, y = 0.6, 0.2
    e = r - y  # 0.4
    o3 = net.forward(r, y, e)
    # Forward pass by hand. x = (r, y, e, 1) = (0.6, 0.2, 0.4, 1).
    net2_0 = 0.2 * 0.6 + (-0.1) * 0.2 + 0.3 * 0.4 + 0.5 * 1.0  # = 0.72
    o2_0 = math.tanh(net2_0)  # = 0.616909302877065; hidden neurons 1..4 give tanh(0) = 0
    net3 = [0.4 * o2_0, -0.2 * o2_0, 0.1 * o2_0]
    g = [math.exp(n) / (math.exp(n) + math.exp(-n)) for n in net3]
    assert o2_0 == pytest.approx(0.616909302877065, abs=1e-15)
    assert g == pytest.approx([0.6209370548353838, 0.43862021726087713, 0.5308063943628792])
    np.testing.assert_allclose(o3, g, rtol=1e-14)
    # Backward pass by hand with given d(du)/dO3 = (0.5, 0.1, 2.0) and sgn(dy/du) = +1.
    du_do = [0.5, 0.1, 2.0]
    g_prime = [2.0 * gl * (1.0 - gl) for gl in g]  # g'(x) = 2 g (1 - g)
    delta3 = [e * 1.0 * du_do[m] * g_prime[m] for m in range(3)]  # (L21)
    assert delta3 == pytest.approx([0.09414969150709736, 0.019698601781671852,
                                    0.39848154570617406])
    # Output layer (L20), no previous change: dw3[l, i] = eta delta3_l O2_i, only column 0.
    dw3 = np.zeros((3, 5))
    dw3[:, 0] = [ETA * delta3[m] * o2_0 for m in range(3)]
    assert dw3[:, 0] == pytest.approx([0.016262909755045567, 0.003402630193979546,
                                       0.06883155231987192])
    # Hidden layer (L22-23) with the forward-pass w3: delta2_0 = f'(net2_0) sum_l delta3_l w3[l,0].
    delta2_0 = (1.0 - o2_0 ** 2) * (delta3[0] * 0.4 + delta3[1] * (-0.2) + delta3[2] * 0.1)
    assert delta2_0 == pytest.approx(0.045569897319008845)
    dw2 = np.zeros((5, 4))  # delta2_i = 0 for i > 0 because w3[:, i] = 0
    dw2[0] = [ETA * delta2_0 * x for x in (0.6, 0.2, 0.4, 1.0)]
    assert dw2[0] == pytest.approx([0.007655742749593486, 0.002551914249864496,
                                    0.005103828499728992, 0.012759571249322478])

    net.learn(e, np.array(du_do))
    np.testing.assert_allclose(net.w3, w3 + dw3, rtol=0, atol=1e-15)
    np.testing.assert_allclose(net.w2, w2 + dw2, rtol=0, atol=1e-15)

    # Second step: the momentum term alpha * dw(k-1) is added.
    prev3, prev2 = net.dw3.copy(), net.dw2.copy()
    net.forward(r, y, e)
    o2, o3b, x = net.o2.copy(), net.o3.copy(), net.x.copy()
    w3_fwd = net.w3.copy()
    net.learn(e, np.array(du_do))
    d3 = e * np.array(du_do) * 2 * o3b * (1 - o3b)
    d2 = (1 - o2 ** 2) * (w3_fwd.T @ d3)
    np.testing.assert_allclose(net.dw3, ALPHA * prev3 + ETA * np.outer(d3, o2), atol=1e-15)
    np.testing.assert_allclose(net.dw2, ALPHA * prev2 + ETA * np.outer(d2, x), atol=1e-15)


def test_controller_first_sample_uses_the_scaled_increment_derivative():
    w, _, _ = _tiny_weights()
    ts = 0.1
    ctl = BPPIDController(w, sample_time_s=ts)
    ref = BPNetwork(w)
    r, y = 0.6, 0.2
    e = r - y
    o3 = ref.forward(r, y, e)
    # first sample: e_{k-1} = e_{k-2} = 0; outputs are per-second gains (scale 1, 1 /s, 1 s)
    kp, ki, kd = o3[0], o3[1] * ts, o3[2] / ts
    u = ctl.update(r, y)
    assert u == pytest.approx(min(1.0, kp * e + ki * e + kd * e))
    ref.learn(e, np.array([e, ts * e, e / ts]))
    np.testing.assert_allclose(ctl.net.weights, ref.weights, atol=1e-15)
    assert ctl.gains_per_s == pytest.approx(tuple(o3))


PLANTS = [LiquidLine(), LiquidLine(delay_s=6.05)]


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("target", [0.3, 0.8])
def test_kernel_equals_python_reference_step_by_step(plant, target):
    weights = random_weights(np.random.default_rng(3), 4)
    for w in weights:
        ref = simulate_bp_pid(w, target, plant=plant, horizon_s=30.0)
        fast = simulate_bp_pid_fast(w, target, plant=plant, horizon_s=30.0)
        np.testing.assert_allclose(fast.measured_m3_h, ref.measured_m3_h, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.output_m3_h, ref.output_m3_h, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.gains_per_s, ref.gains_per_s, rtol=0, atol=1e-11)
    fit = bp_pid_population(weights, target, plant=plant, horizon_s=30.0)
    expect = [liquid_itae(simulate_bp_pid(w, target, plant=plant, horizon_s=30.0).error, 0.1)
              for w in weights]
    np.testing.assert_allclose(fit, expect, rtol=1e-12)


def test_population_fitness_sums_setpoints_and_early_stop_is_exact():
    weights = random_weights(np.random.default_rng(11), 8)
    targets = (0.3, 0.6, 0.8)
    full = bp_pid_population(weights, targets)
    per = sum(bp_pid_population(weights, r) for r in targets)
    np.testing.assert_allclose(full, per, rtol=1e-12)
    thr = np.median(full) * np.ones(8)
    cut = bp_pid_population(weights, targets, thresholds=thr)
    assert np.all(np.isinf(cut[full > thr * (1 + 1e-6)]))
    np.testing.assert_array_equal(cut[full <= thr], full[full <= thr])


def test_gains_stay_in_the_scaled_range():
    s = BPSettings(gain_scale=(2.0, 0.5, 1.5))
    assert s.per_sample_scale(0.1) == pytest.approx((2.0, 0.05, 15.0))
    res = simulate_bp_pid(random_weights(np.random.default_rng(0)), 0.6, settings=s)
    g = res.gains_per_s
    assert np.all(g > 0) and np.all(g < np.array([2.0, 0.5, 1.5]))
    assert res.output_m3_h.min() >= 0.0 and res.output_m3_h.max() <= 1.0


def test_random_weights_are_seeded_and_in_range():
    a = random_weights(np.random.default_rng(5), 3)
    b = random_weights(np.random.default_rng(5), 3)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (3, N_WEIGHTS) and np.all(np.abs(a) <= 1.0)
    assert random_weights(np.random.default_rng(5)).shape == (N_WEIGHTS,)
    with pytest.raises(ValueError, match="rng"):
        random_weights(5)


def test_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match="weights"):
        BPNetwork(np.zeros(34))
    with pytest.raises(ValueError, match="weights"):
        bp_pid_population(np.zeros((2, 30)), 0.6)
    with pytest.raises(ValueError, match="target_m3_h"):
        bp_pid_population(np.zeros((2, N_WEIGHTS)), 1.0)
    with pytest.raises(ValueError, match="thresholds"):
        bp_pid_population(np.zeros((2, N_WEIGHTS)), 0.6, thresholds=np.ones(3))
    with pytest.raises(ValueError, match="learning_rate"):
        BPSettings(learning_rate=-1)
    with pytest.raises(ValueError, match="gain_scale"):
        BPSettings(gain_scale=(1.0, 0.0, 1.0))
