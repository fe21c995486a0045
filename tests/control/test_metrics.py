"""Tests for control.metrics: golden values on analytic responses, properties, bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from control.metrics import (
    PAPER_J_WEIGHTS,
    StepMetrics,
    granular_fitness_j,
    iae,
    ise,
    itae,
    itse,
    liquid_itae,
    settling_time_s,
    step_metrics,
)

# --------------------------------------------------------------------------- analytic responses
T_LAG = 2.0  # first-order time constant [s]
DT = T_LAG / 1000.0  # sample period of the fine grid [s]


def first_order(horizon_s: float = 20 * T_LAG) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(int(round(horizon_s / DT)) + 1) * DT
    return t, 1.0 - np.exp(-t / T_LAG)


ZETA, WN = 0.3, 2.0
WD = WN * math.sqrt(1 - ZETA**2)


def second_order_scalar(t: float) -> float:
    """Unit-step response of wn²/(s² + 2ζwn s + wn²)."""
    return 1.0 - math.exp(-ZETA * WN * t) * (
        math.cos(WD * t) + ZETA / math.sqrt(1 - ZETA**2) * math.sin(WD * t)
    )


def second_order(dt: float = 1e-3, horizon_s: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(int(round(horizon_s / dt)) + 1) * dt
    y = 1.0 - np.exp(-ZETA * WN * t) * (
        np.cos(WD * t) + ZETA / math.sqrt(1 - ZETA**2) * np.sin(WD * t)
    )
    return t, y


def bisect(f, lo: float, hi: float, tol: float = 1e-12) -> float:
    """Root of f in [lo, hi] (sign change assumed), independent of the code under test."""
    flo = f(lo)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        fm = f(mid)
        if (fm > 0) == (flo > 0):
            lo, flo = mid, fm
        else:
            hi = mid
    return 0.5 * (lo + hi)


# --------------------------------------------------------------------------- golden: first order
class TestFirstOrder:
    """y = 1 - exp(-t/T), T = 2 s, dt = T/1000, horizon 20 T."""

    def test_rise_time_is_T_ln9(self):
        t, y = first_order()
        m = step_metrics(t, y, 1.0)
        # linear interpolation error is O(dt²/T): far below 1e-6·T on this grid
        assert m.rise_time_s == pytest.approx(T_LAG * math.log(9), abs=1e-6 * T_LAG)

    def test_settling_time_2pct_is_T_ln50_within_one_sample(self):
        t, y = first_order()
        exact = T_LAG * math.log(50)
        s = settling_time_s(t, y, 1.0)
        assert s is not None
        # first sample at or after the exact crossing (sample-instant definition)
        assert exact - 1e-12 <= s < exact + DT
        assert step_metrics(t, y, 1.0).settling_time_s == s

    def test_settling_time_5pct_is_T_ln20(self):
        t, y = first_order()
        s = settling_time_s(t, y, 1.0, band=0.05)
        assert T_LAG * math.log(20) - 1e-12 <= s < T_LAG * math.log(20) + DT

    def test_no_overshoot_peak_at_end(self):
        t, y = first_order()
        m = step_metrics(t, y, 1.0)
        assert m.overshoot_pct == 0.0
        assert m.peak_time_s == pytest.approx(t[-1])  # monotone rise: max at last sample

    def test_integrals_long_horizon(self):
        # ∫e = T, ∫e² = T/2, ∫t e = T², ∫t e² = T²/4 (exp(-20) and trapezoid error ~1e-7)
        t, y = first_order()
        m = step_metrics(t, y, 1.0)
        assert m.iae == pytest.approx(T_LAG, rel=1e-6)
        assert m.ise == pytest.approx(T_LAG / 2, rel=1e-6)
        assert m.itae == pytest.approx(T_LAG**2, rel=1e-6)
        assert m.itse == pytest.approx(T_LAG**2 / 4, rel=1e-6)
        assert abs(m.steady_state_error) < 1e-7

    def test_offset_and_scaled_step_gives_same_times(self):
        t, y = first_order()
        ref = step_metrics(t, y, 1.0)
        m = step_metrics(t, 10.0 + 5.0 * y, 15.0)  # initial defaults to y[0] = 10
        assert m.rise_time_s == pytest.approx(ref.rise_time_s, rel=1e-9)
        assert m.settling_time_s == pytest.approx(ref.settling_time_s)
        assert m.iae == pytest.approx(5.0 * ref.iae, rel=1e-9)

    def test_clock_offset_does_not_change_times_or_integrals(self):
        t, y = first_order()
        ref = step_metrics(t, y, 1.0)
        m = step_metrics(t + 100.0, y, 1.0)
        assert m.rise_time_s == pytest.approx(ref.rise_time_s, abs=1e-9)
        assert m.settling_time_s == pytest.approx(ref.settling_time_s, abs=1e-9)
        assert m.itae == pytest.approx(ref.itae, rel=1e-6)
        assert m.itse == pytest.approx(ref.itse, rel=1e-6)


# --------------------------------------------------------------------------- golden: second order
class TestSecondOrder:
    """ζ = 0.3, wn = 2 rad/s, dt = 1 ms, horizon 30 s."""

    def test_overshoot_and_peak_time(self):
        t, y = second_order()
        m = step_metrics(t, y, 1.0)
        expected = 100.0 * math.exp(-ZETA * math.pi / math.sqrt(1 - ZETA**2))  # 37.23 %
        # sampled peak is within O(wn² dt²) of the true peak: 1e-4 percentage points
        assert m.overshoot_pct == pytest.approx(expected, abs=1e-4)
        assert abs(m.peak_time_s - math.pi / WD) <= 1e-3 + 1e-12  # within one sample

    def test_rise_time_matches_bisection(self):
        t, y = second_order()
        tp = math.pi / WD  # y is increasing on (0, tp)
        t10 = bisect(lambda x: second_order_scalar(x) - 0.1, 0.0, tp)
        t90 = bisect(lambda x: second_order_scalar(x) - 0.9, 0.0, tp)
        assert step_metrics(t, y, 1.0).rise_time_s == pytest.approx(t90 - t10, abs=1e-6)

    def test_settling_time_matches_bisection_within_one_sample(self):
        t, y = second_order()
        # |e| has extrema exp(-ζ wn kπ/wd) at t = kπ/wd; the last one above 2 % is followed
        # by exactly one crossing of |e| = 0.02 before the next zero of e.
        step = math.pi / WD
        k = max(k for k in range(100) if math.exp(-ZETA * WN * k * step) > 0.02)
        zero = bisect(lambda x: second_order_scalar(x) - 1.0, k * step, (k + 0.999) * step)
        exact = bisect(lambda x: abs(1.0 - second_order_scalar(x)) - 0.02, k * step, zero)
        s = settling_time_s(t, y, 1.0)
        assert exact - 1e-9 <= s < exact + 1e-3 + 1e-9

    @pytest.mark.parametrize("c", [1e-3, 3.7, 1e4])
    def test_scaling_by_arbitrary_constant(self, c):
        t, y = second_order()
        a, b = step_metrics(t, y, 1.0), step_metrics(t, c * y, c)
        assert b.rise_time_s == pytest.approx(a.rise_time_s, rel=1e-9)
        assert b.peak_time_s == a.peak_time_s
        assert b.settling_time_s == a.settling_time_s
        assert b.overshoot_pct == pytest.approx(a.overshoot_pct, rel=1e-9)
        assert b.iae == pytest.approx(c * a.iae, rel=1e-9)
        assert b.ise == pytest.approx(c * c * a.ise, rel=1e-9)

    def test_downward_step_mirrors_upward(self):
        t, y = second_order()
        up = step_metrics(t, 50.0 + 10.0 * y, 60.0)
        down = step_metrics(t, 50.0 - 10.0 * y, 40.0)
        assert down.rise_time_s == pytest.approx(up.rise_time_s, rel=1e-12)
        assert down.peak_time_s == up.peak_time_s
        assert down.settling_time_s == up.settling_time_s
        assert down.overshoot_pct == pytest.approx(up.overshoot_pct, rel=1e-12)
        assert down.steady_state_error == pytest.approx(-up.steady_state_error, abs=1e-12)


# --------------------------------------------------------------------------- never settles
class TestRamp:
    def test_ramp_short_of_target_never_settles(self):
        t = np.arange(201) * 0.05  # 0..10 s
        y = 0.05 * t  # reaches only 0.5
        m = step_metrics(t, y, 1.0)
        assert m.settling_time_s is None
        assert settling_time_s(t, y, 1.0) is None
        assert m.rise_time_s is None  # 90 % never reached
        assert m.overshoot_pct == 0.0
        j = granular_fitness_j(t, y, 1.0)
        assert math.isfinite(j)
        w1, w2, w3 = PAPER_J_WEIGHTS
        e = 1.0 - y
        assert j == pytest.approx(w1 * itse(t, e) + w2 * itae(t, e) + w3 * 2 * 10.0)
        # ∫ t(1 - 0.05t) dt over 0..10 = 100/3; trapezoid is exact to O(dt²)
        assert itae(t, e) == pytest.approx(100 / 3, rel=1e-4)

    def test_ramp_through_target_never_settles(self):
        t = np.arange(101) * 0.1
        y = t / 5.0  # crosses 1 at 5 s and keeps going to 2
        m = step_metrics(t, y, 1.0)
        assert m.settling_time_s is None
        assert m.overshoot_pct == pytest.approx(100.0)
        assert m.peak_time_s == pytest.approx(10.0)

    def test_explicit_penalty(self):
        t = np.arange(101) * 0.1
        y = 0.02 * t
        j0 = granular_fitness_j(t, y, 1.0, w1=0.0, w2=0.0, w3=1.0, unsettled_penalty_s=7.5)
        assert j0 == 7.5

    def test_j_uses_settling_time_when_settled(self):
        t, y = first_order()
        j = granular_fitness_j(t, y, 1.0, w1=0.0, w2=0.0, w3=1.0)
        assert j == settling_time_s(t, y, 1.0)
        assert PAPER_J_WEIGHTS == (0.001, 0.999, 2.0)


# --------------------------------------------------------------------------- small exact cases
def test_rise_time_linear_interpolation_exact():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([0.0, 0.2, 0.6, 1.0])
    # 10 % at t = 0.5 (between 0 and 0.2), 90 % at 2.75 (between 0.6 and 1.0)
    assert step_metrics(t, y, 1.0).rise_time_s == pytest.approx(2.25)


def test_settling_is_first_sample_of_final_in_band_run():
    t = np.arange(8) * 0.5
    y = np.array([0.0, 1.0, 0.5, 1.0, 1.01, 0.97, 0.99, 1.0])
    # in 2 % band: idx 1, 3, 4, 6, 7; last out-of-band is idx 5 -> settles at t[6] = 3.0
    assert settling_time_s(t, y, 1.0) == 3.0
    # 5 % band: idx 5 is in -> final run starts at idx 3
    assert settling_time_s(t, y, 1.0, band=0.05) == 1.5


def test_all_samples_in_band_settles_at_zero():
    t = np.array([0.0, 1.0, 2.0])
    y = np.array([0.99, 1.0, 1.0])
    assert settling_time_s(t, y, 1.0, initial=0.0) == 0.0


def test_explicit_initial_changes_normalisation():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([0.5, 0.6, 1.2, 1.0])
    assert step_metrics(t, y, 1.0, initial=0.0).overshoot_pct == pytest.approx(20.0)
    assert step_metrics(t, y, 1.0).overshoot_pct == pytest.approx(40.0)  # initial = y[0]


def test_steady_state_error_last_ten_percent():
    t = np.arange(21) * 0.5  # horizon 10 s, last 10 % = t >= 9: samples 9.0, 9.5, 10.0
    y = np.ones(21)
    y[-3:] = [0.7, 0.8, 0.9]
    assert step_metrics(t, y, 1.0, initial=0.0).steady_state_error == pytest.approx(0.2)
    # two samples: the window holds only the last one
    assert step_metrics([0.0, 1.0], [0.0, 0.75], 1.0).steady_state_error == pytest.approx(0.25)


def test_step_metrics_integrals_match_standalone():
    t, y = second_order(dt=0.01, horizon_s=10.0)
    m = step_metrics(t, y, 1.0)
    e = 1.0 - y
    assert (m.iae, m.ise, m.itae, m.itse) == (iae(t, e), ise(t, e), itae(t, e), itse(t, e))


def test_trapezoid_integrals_exact_small():
    t = np.array([0.0, 1.0, 3.0])
    e = np.array([1.0, -1.0, 2.0])
    assert iae(t, e) == pytest.approx(0.5 * 2 + 1.5 * 2)  # trapezoids of |e|
    assert ise(t, e) == pytest.approx(0.5 * 2 + 2.5 * 2)
    assert itae(t, e) == pytest.approx(0.5 * (0 + 1) * 1 + 0.5 * (1 + 6) * 2)
    assert itse(t, e) == pytest.approx(0.5 * (0 + 1) * 1 + 0.5 * (1 + 12) * 2)


def test_liquid_itae_discrete_sum():
    assert liquid_itae([1.0, -2.0, 3.0], 0.5) == pytest.approx((0 + 2 + 6) * 0.25)
    assert liquid_itae([5.0], 1.0) == 0.0


def test_liquid_itae_vs_trapezoid_itae_differ_by_half_last_term():
    period = 0.7
    e = np.cos(np.arange(40) * 0.3) * np.exp(-np.arange(40) * 0.05)
    t = np.arange(40) * period
    n = e.size - 1
    expected = itae(t, e) + 0.5 * abs(e[-1]) * n * period**2
    assert liquid_itae(e, period) == pytest.approx(expected, rel=1e-12)


def test_to_dict_keys_and_none():
    t = np.arange(11) * 1.0
    m = step_metrics(t, 0.05 * t, 1.0)
    d = m.to_dict()
    assert set(d) == {
        "rise_time_s",
        "peak_time_s",
        "settling_time_s",
        "overshoot_pct",
        "steady_state_error",
        "iae",
        "ise",
        "itae",
        "itse",
    }
    assert d["settling_time_s"] is None and d["rise_time_s"] is None
    assert type(d) is dict
    assert m.band == 0.02


def test_step_metrics_is_frozen():
    m = step_metrics([0.0, 1.0], [0.0, 1.0], 1.0)
    assert isinstance(m, StepMetrics)
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.iae = 0.0  # type: ignore[misc]


# --------------------------------------------------------------------------- properties
@st.composite
def responses(draw, min_len: int = 2, max_len: int = 40):
    n = draw(st.integers(min_len, max_len))
    dts = draw(st.lists(st.floats(0.01, 2.0), min_size=n - 1, max_size=n - 1))
    t0 = draw(st.floats(0.0, 10.0))
    t = t0 + np.concatenate([[0.0], np.cumsum(dts)])
    assume(np.all(np.diff(t) > 0))
    y = np.array(draw(st.lists(st.floats(-5.0, 5.0), min_size=n, max_size=n)))
    target = draw(st.floats(-5.0, 5.0))
    assume(abs(target - y[0]) > 1e-3)
    return t, y, target


@settings(max_examples=200, deadline=None)
@given(resp=responses(), k=st.integers(-8, 8))
def test_times_and_overshoot_invariant_under_power_of_two_scaling(resp, k):
    t, y, target = resp
    c = 2.0**k  # exact in floating point, so equality is exact
    a = step_metrics(t, y, target)
    b = step_metrics(t, c * y, c * target)
    assert b.rise_time_s == a.rise_time_s
    assert b.peak_time_s == a.peak_time_s
    assert b.settling_time_s == a.settling_time_s
    assert b.overshoot_pct == a.overshoot_pct
    assert b.iae == pytest.approx(c * a.iae, rel=1e-12, abs=1e-300)


@settings(max_examples=200, deadline=None)
@given(resp=responses(), band=st.sampled_from([0.02, 0.05, 0.1, 0.5]))
def test_settling_none_iff_last_sample_out_of_band(resp, band):
    t, y, target = resp
    s = settling_time_s(t, y, target, band=band)
    tol = band * abs(target - y[0])
    inside = np.abs(y - target) <= tol
    assert (s is None) == (not inside[-1])
    if s is not None:
        tau = t - t[0]
        k = int(np.searchsorted(tau, s))
        assert tau[k] == s
        assert inside[k:].all()
        assert k == 0 or not inside[k - 1]


@settings(max_examples=200, deadline=None)
@given(resp=responses())
def test_metric_ranges(resp):
    t, y, target = resp
    m = step_metrics(t, y, target)
    horizon = t[-1] - t[0]
    assert m.overshoot_pct >= 0.0
    assert 0.0 <= m.peak_time_s <= horizon
    z = (y - y[0]) / (target - y[0])
    assert (m.rise_time_s is None) == (z.max() < 0.9)
    if m.rise_time_s is not None:
        assert 0.0 <= m.rise_time_s <= horizon + 1e-9
    for x in (m.iae, m.ise, m.itae, m.itse):
        assert x >= 0.0 and math.isfinite(x)
    j = granular_fitness_j(t, y, target)
    assert math.isfinite(j) and j >= 0.0


@settings(max_examples=100, deadline=None)
@given(resp=responses())
def test_downward_mirror_property(resp):
    t, y, target = resp
    a, b = step_metrics(t, y, target), step_metrics(t, -y, -target)
    assert (a.rise_time_s, a.peak_time_s, a.settling_time_s, a.overshoot_pct) == (
        b.rise_time_s,
        b.peak_time_s,
        b.settling_time_s,
        b.overshoot_pct,
    )


# --------------------------------------------------------------------------- bad input
T3 = [0.0, 1.0, 2.0]
Y3 = [0.0, 0.5, 1.0]
NAN = float("nan")


def _all_step_functions():
    return [
        pytest.param(lambda **kw: step_metrics(**kw), id="step_metrics"),
        pytest.param(lambda **kw: settling_time_s(**kw), id="settling_time_s"),
        pytest.param(lambda **kw: granular_fitness_j(**kw), id="granular_fitness_j"),
    ]


@pytest.mark.parametrize("fn", _all_step_functions())
@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"t_s": [0.0, NAN, 2.0]}, "t_s"),
        ({"y": [0.0, NAN, 1.0]}, "y"),
        ({"t_s": [], "y": []}, "t_s"),
        ({"t_s": [0.0], "y": [0.0]}, "t_s"),
        ({"y": []}, "y"),
        ({"y": [0.0, 1.0]}, "y"),
        ({"t_s": [0.0, 2.0, 1.0]}, "t_s"),
        ({"t_s": [0.0, 1.0, 1.0]}, "t_s"),
        ({"t_s": [-1.0, 0.0, 1.0]}, "t_s"),
        ({"t_s": [[0.0, 1.0, 2.0]]}, "t_s"),
        ({"target": 0.0}, "target"),
        ({"target": NAN}, "target"),
        ({"target": "abc"}, "target"),
        ({"target": 1.0, "initial": 1.0}, "target"),
        ({"initial": NAN}, "initial"),
        ({"band": -0.02}, "band"),
        ({"band": 0.0}, "band"),
        ({"band": 1.0}, "band"),
        ({"band": NAN}, "band"),
    ],
)
def test_bad_step_input(fn, kwargs, name):
    args = {"t_s": T3, "y": Y3, "target": 1.0} | kwargs
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        fn(**args)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"w1": -1.0}, "w1"),
        ({"w2": NAN}, "w2"),
        ({"w3": -0.1}, "w3"),
        ({"unsettled_penalty_s": -1.0}, "unsettled_penalty_s"),
        ({"unsettled_penalty_s": NAN}, "unsettled_penalty_s"),
    ],
)
def test_bad_fitness_weights(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        granular_fitness_j(T3, Y3, 1.0, **kwargs)


@pytest.mark.parametrize("fn", [iae, ise, itae, itse], ids=lambda f: f.__name__)
@pytest.mark.parametrize(
    ("t_s", "e", "name"),
    [
        ([0.0, 1.0], [0.0, NAN], "e"),
        ([0.0, NAN], [0.0, 1.0], "t_s"),
        ([], [], "t_s"),
        ([0.0, 1.0], [], "e"),
        ([0.0, 1.0, 2.0], [0.0, 1.0], "e"),
        ([1.0, 0.5], [0.0, 1.0], "t_s"),
        ([-0.5, 0.5], [0.0, 1.0], "t_s"),
    ],
)
def test_bad_integral_input(fn, t_s, e, name):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        fn(t_s, e)


@pytest.mark.parametrize(
    ("e", "period_s", "name"),
    [
        ([], 1.0, "e"),
        ([1.0, NAN], 1.0, "e"),
        ([1.0, 2.0], 0.0, "period_s"),
        ([1.0, 2.0], -1.0, "period_s"),
        ([1.0, 2.0], NAN, "period_s"),
    ],
)
def test_bad_liquid_itae_input(e, period_s, name):
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        liquid_itae(e, period_s)
