"""Tests for control.accuracy (G17 precision, error %, repetition stats, pass/fail)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from control import accuracy as a

# grams to 0.01 g (what the scale reads), so differences are never below float resolution
grams = st.integers(min_value=1, max_value=10_000_000).map(lambda c: c / 100)


# --- G17 precision ---------------------------------------------------------------------


def test_theta_golden() -> None:
    assert a.precision_theta_pct(100.0, 100.0) == 100.0
    assert a.precision_theta_pct(98.0, 100.0) == pytest.approx(98.0)
    assert a.precision_theta_pct(102.0, 100.0) == pytest.approx(98.0)
    assert a.precision_theta_pct(0.0, 100.0) == pytest.approx(0.0)
    assert a.precision_theta_pct(250.0, 100.0) == pytest.approx(-50.0)
    # constant-speed test target 251 g/min: 248.2 g weighed -> 98.884 %
    assert a.precision_theta_pct(248.2, 251.0) == pytest.approx((1 - 2.8 / 251.0) * 100, rel=1e-12)
    assert isinstance(a.precision_theta_pct(1.0, 2.0), float)


def test_theta_arrays() -> None:
    out = a.precision_theta_pct([99.0, 101.0, 100.0], [100.0, 100.0, 100.0])
    assert isinstance(out, np.ndarray)
    np.testing.assert_allclose(out, [99.0, 99.0, 100.0])
    # broadcasting against a scalar theoretical mass
    np.testing.assert_allclose(a.precision_theta_pct([95.0, 105.0], 100.0), [95.0, 95.0])


@given(grams, grams)
def test_theta_at_most_100_equality_iff_equal(g1: float, g2: float) -> None:
    theta = a.precision_theta_pct(g1, g2)
    assert theta <= 100.0
    assert (theta == 100.0) == (g1 == g2)


# --- G Table 3 ---------------------------------------------------------------------------


def test_table3_error_from_formula() -> None:
    # NB: the paper's printed error column disagrees with its own measured/weighed data
    # in some rows (e.g. 3, 35, 58 r/min) and so does its "max 1.57 %"; we test the
    # formula |measured - weighed| / weighed * 100 applied to the printed masses.
    m, w = a.G_TABLE3_MEASURED_G, a.G_TABLE3_WEIGHED_G
    err = a.error_pct(m, w)
    np.testing.assert_allclose(err, np.abs(m - w) / w * 100, rtol=1e-12)
    expected = [1.4915, 0.7375, 0.9958, 0.7853, 0.0949, 0.6658, 1.2965, 1.6613]
    np.testing.assert_allclose(err, expected, atol=5e-5)
    assert err.max() == pytest.approx(1.6613, abs=1e-4)  # 58 r/min row (paper: 1.57)
    assert err.min() == pytest.approx(0.0949, abs=1e-4)  # 35 r/min row (paper: 0.08)
    theta = a.precision_theta_pct(w, m)
    np.testing.assert_allclose(theta, (1 - np.abs(w - m) / m) * 100, rtol=1e-12)
    assert np.all(theta > 98.0)


def test_error_pct_scalar() -> None:
    assert a.error_pct(101.0, 100.0) == pytest.approx(1.0)
    assert a.error_pct(99.0, 100.0) == pytest.approx(1.0)
    assert isinstance(a.error_pct(99.0, 100.0), float)


# --- repetition statistics -------------------------------------------------------------


def test_repetition_stats_golden() -> None:
    s = a.repetition_stats([98.0, 100.0, 102.0])
    assert s.n == 3
    assert s.mean == pytest.approx(100.0)
    assert s.sd == pytest.approx(2.0)  # sample SD, ddof = 1
    assert s.cv_pct == pytest.approx(2.0)
    assert (s.min, s.max) == (98.0, 102.0)


def test_repetition_stats_single_value() -> None:
    s = a.repetition_stats([251.0])
    assert (s.n, s.sd, s.cv_pct, s.mean) == (1, 0.0, 0.0, 251.0)


def test_repetition_stats_zero_mean() -> None:
    with pytest.raises(ValueError, match="zero mean"):
        a.repetition_stats([-1.0, 1.0])
    assert a.repetition_stats([0.0, 0.0]).cv_pct == 0.0


# --- pass / fail -----------------------------------------------------------------------


def test_limits_defaults() -> None:
    lim = a.AccuracyLimits()
    assert (lim.theta_min_pct, lim.cv_max_pct, lim.min_repetitions) == (95.0, 7.8, 2)


def test_evaluate_pass() -> None:
    ok, reasons = a.evaluate([98.89, 96.86, 98.3])
    assert ok and reasons == []


def test_evaluate_theta_fail() -> None:
    ok, reasons = a.evaluate([98.0, 94.0, 97.0])
    assert not ok
    assert len(reasons) == 1 and "theta below 95 %" in reasons[0] and "94.00" in reasons[0]


def test_evaluate_cv_fail_on_masses() -> None:
    ok, reasons = a.evaluate([99.0, 99.0], masses_g=[200.0, 260.0])
    assert not ok and "CV of masses" in reasons[0]
    ok, _ = a.evaluate([99.0, 99.0], a.AccuracyLimits(cv_max_pct=30.0), masses_g=[200.0, 260.0])
    assert ok


def test_evaluate_needs_repetitions() -> None:
    ok, reasons = a.evaluate([99.0])
    assert not ok and "at least 2 repetitions" in reasons[0]
    ok, reasons = a.evaluate([99.0], a.AccuracyLimits(min_repetitions=1))
    assert ok and reasons == []


def test_evaluate_reports_all_failures() -> None:
    ok, reasons = a.evaluate([50.0, 99.0])
    assert not ok and len(reasons) == 2


# --- bad input -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: a.precision_theta_pct(float("nan"), 100.0), "actual_g"),
        (lambda: a.precision_theta_pct(-1.0, 100.0), "actual_g"),
        (lambda: a.precision_theta_pct(1.0, 0.0), "theoretical_g"),
        (lambda: a.precision_theta_pct([], [1.0]), "actual_g"),
        (lambda: a.precision_theta_pct([1.0, 2.0], [1.0, 2.0, 3.0]), "actual_g"),
        (lambda: a.error_pct(1.0, float("nan")), "weighed_g"),
        (lambda: a.error_pct(1.0, -3.0), "weighed_g"),
        (lambda: a.error_pct([], []), "measured_g"),
        (lambda: a.repetition_stats([]), "values"),
        (lambda: a.repetition_stats([1.0, float("nan")]), "values"),
        (lambda: a.evaluate([]), "thetas_pct"),
        (lambda: a.evaluate([99.0, float("nan")]), "thetas_pct"),
        (lambda: a.evaluate([99.0, 99.0], masses_g=[]), "masses_g"),
        (lambda: a.evaluate([99.0, 99.0], masses_g=[-1.0, 2.0]), "masses_g"),
        (lambda: a.evaluate([99.0], limits=None), "limits"),
        (lambda: a.AccuracyLimits(theta_min_pct=101.0), "theta_min_pct"),
        (lambda: a.AccuracyLimits(cv_max_pct=float("nan")), "cv_max_pct"),
        (lambda: a.AccuracyLimits(min_repetitions=0), "min_repetitions"),
    ],
)
def test_bad_input_names_argument(call, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        call()
