"""Tests for control.calibration (G3 voltage->speed, G4 discharge, target chain)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from control import calibration as c
from control.rates import per_motor_flow_from_kg_h

PAPER = c.PAPER_CALIBRATION


# --- G3 fit on G Table 1 ---------------------------------------------------------------


def test_table1_fit_matches_paper() -> None:
    fit = c.fit_speed_voltage(c.G_TABLE1_VOLTAGE_V, c.G_TABLE1_SPEED_RPM)
    # What lstsq really gives on the 8 printed points (exact: slope 15.7142857 = 110/7,
    # intercept -20.3214286, R^2 = 0.99975213); the paper rounds to 15.71 / -20.32 / 0.9998.
    assert fit.slope_rpm_per_v == pytest.approx(110 / 7, abs=1e-9)
    assert fit.intercept_rpm == pytest.approx(-20.3214286, abs=1e-6)
    assert fit.r2 == pytest.approx(0.99975213, abs=1e-8)
    # against the paper's printed values: slope within 0.01, intercept within 0.05,
    # R^2 equal after rounding to 4 decimals
    assert abs(fit.slope_rpm_per_v - c.PAPER_SPEED_FIT.slope_rpm_per_v) < 0.01
    assert abs(fit.intercept_rpm - c.PAPER_SPEED_FIT.intercept_rpm) < 0.05
    assert round(fit.r2, 4) == c.PAPER_SPEED_FIT.r2
    lf = fit.fit
    assert lf is not None
    assert lf.names == ("intercept", "voltage_v")
    assert lf.n_points == 8
    assert lf.coef == (fit.intercept_rpm, fit.slope_rpm_per_v)
    assert lf.outliers == ()
    assert lf.adj_r2 < lf.r2


def test_linear_fit_statistics_match_textbook() -> None:
    x = np.asarray(c.G_TABLE1_VOLTAGE_V)
    y = np.asarray(c.G_TABLE1_SPEED_RPM)
    lf = c.fit_speed_voltage(x, y).fit
    assert lf is not None
    design = np.column_stack([np.ones(x.size), x])
    xtx_inv = np.linalg.inv(design.T @ design)
    resid = y - design @ np.array(lf.coef)
    s2 = resid @ resid / (x.size - 2)
    np.testing.assert_allclose(lf.residuals, resid, atol=1e-10)
    np.testing.assert_allclose(lf.std_errors, np.sqrt(s2 * np.diag(xtx_inv)), rtol=1e-9)
    hat = np.diag(design @ xtx_inv @ design.T)
    np.testing.assert_allclose(
        lf.standardised_residuals, resid / np.sqrt(s2 * (1 - hat)), rtol=1e-9, atol=1e-12
    )
    assert lf.adj_r2 == pytest.approx(1 - (1 - lf.r2) * 7 / 6, rel=1e-12)


def test_outlier_flagged() -> None:
    v = np.linspace(1.5, 5.0, 12)
    n = 15.71 * v - 20.32 + np.tile([0.1, -0.1], 6)
    n[5] += 5.0
    fit = c.fit_speed_voltage(v, n)
    assert fit.fit is not None
    assert fit.fit.outliers == (5,)
    relaxed = c.fit_speed_voltage(v, n, outlier_threshold=100.0)
    assert relaxed.fit is not None and relaxed.fit.outliers == ()


def test_perfect_fit_has_zero_studentised_residuals() -> None:
    fit = c.fit_speed_voltage([2.0, 3.0, 4.0], [11.1, 26.81, 42.52])
    assert fit.fit is not None
    assert fit.slope_rpm_per_v == pytest.approx(15.71)
    assert fit.fit.standardised_residuals == (0.0, 0.0, 0.0)
    assert fit.fit.std_errors == (0.0, 0.0)
    assert fit.r2 == 1.0
    assert fit.fit.outliers == ()


@pytest.mark.parametrize(
    ("voltage", "speed", "match"),
    [
        ([3.0, 4.0], [27.0, 43.0], "too few points"),
        ([3.0, 3.0, 3.0], [27.0, 28.0, 26.0], "all voltages are equal"),
        ([], [], "voltage_v"),
        ([1.0, float("nan"), 3.0], [1.0, 2.0, 3.0], "voltage_v"),
        ([1.0, 2.0, 3.0], [1.0, 2.0], "speed_rpm"),
        ([1.0, 2.0, 3.0], [1.0, float("inf"), 3.0], "speed_rpm"),
        ([-1.0, 2.0, 3.0], [1.0, 2.0, 3.0], "voltage_v"),
    ],
)
def test_speed_fit_bad_input(voltage, speed, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        c.fit_speed_voltage(voltage, speed)


# --- G4 discharge fit ------------------------------------------------------------------


def _grid() -> tuple[np.ndarray, np.ndarray]:
    n, gate = np.meshgrid([11.0, 19.0, 27.0, 35.0, 43.0, 50.0, 58.0], [5.0, 10.0, 15.0, 20.0])
    return n.ravel(), gate.ravel()


def _g4(n: np.ndarray, gate: np.ndarray) -> np.ndarray:
    d = c.PAPER_DISCHARGE_FIT
    return d.c0_g_min + d.cn_g_min_per_rpm * n + d.cl_g_min_per_mm * gate


def test_discharge_fit_recovers_exact_coefficients() -> None:
    n, gate = _grid()
    fit = c.fit_discharge(n, gate, _g4(n, gate))
    assert fit.c0_g_min == pytest.approx(-28.9090, abs=1e-8)
    assert fit.cn_g_min_per_rpm == pytest.approx(26.0226, abs=1e-10)
    assert fit.cl_g_min_per_mm == pytest.approx(1.1075, abs=1e-9)
    assert fit.r2 == pytest.approx(1.0, abs=1e-12)
    assert fit.fit is not None and fit.fit.names == ("intercept", "speed_rpm", "gate_mm")


def test_discharge_fit_recovers_coefficients_with_noise() -> None:
    n, gate = _grid()
    rng = np.random.default_rng(20240601)  # fixed seed: reproducible
    q = _g4(n, gate) + rng.normal(0.0, 5.0, n.size)
    fit = c.fit_discharge(n, gate, q)
    lf = fit.fit
    assert lf is not None
    truth = (-28.9090, 26.0226, 1.1075)
    # each coefficient within 4 standard errors of the truth
    for est, true, se in zip(lf.coef, truth, lf.std_errors, strict=True):
        assert abs(est - true) < 4 * se
    assert fit.r2 > 0.999


@pytest.mark.parametrize(
    ("n", "gate", "q", "match"),
    [
        ([11, 19, 27], [5, 10, 15], [1, 2, 3], "too few points"),
        ([11, 19, 27, 35], [10, 10, 10, 10], [1, 2, 3, 4], "gate_mm.*distinct"),
        ([27, 27, 27, 27], [5, 10, 15, 20], [1, 2, 3, 4], "speed_rpm.*distinct"),
        ([10, 20, 30, 40], [5, 10, 15, 20], [1, 2, 3, 4], "degenerate"),
        ([10, 20, 30, float("nan")], [5, 10, 15, 20], [1, 2, 3, 4], "speed_rpm"),
        ([10, 20, 30, 40], [5, 10, 15], [1, 2, 3, 4], "equal lengths"),
        ([], [], [], "speed_rpm"),
        ([10, 20, 30, 40], [5, 10, 5, 10], [1, 2, float("nan"), 4], "flow_g_min"),
    ],
)
def test_discharge_fit_bad_input(n, gate, q, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        c.fit_discharge(n, gate, q)


def test_fit_linear_degenerate_rank() -> None:
    x = np.column_stack([np.arange(6.0), 2 * np.arange(6.0)])
    with pytest.raises(ValueError, match="degenerate"):
        c.fit_linear(x, np.arange(6.0), ("a", "b"))


# --- calibration maps ------------------------------------------------------------------


def test_paper_limits() -> None:
    assert PAPER.max_speed_rpm == pytest.approx(15.71 * 5 - 20.32)  # 58.23
    assert PAPER.min_speed_rpm == pytest.approx(15.71 * 1.5 - 20.32)  # 3.245
    assert PAPER.speed_for_voltage_rpm(1.49) == 0.0
    assert PAPER.speed_for_voltage_rpm(0.0) == 0.0
    assert PAPER.speed_for_voltage_rpm(1.5) == pytest.approx(3.245)
    assert PAPER.speed_for_voltage_rpm(4.0) == pytest.approx(15.71 * 4 - 20.32)


def test_flow_speed_golden() -> None:
    # G4 at n = 11, L = 10: -28.909 + 26.0226*11 + 11.075 = 268.4146
    assert PAPER.flow_for_speed_g_min(11, 10) == pytest.approx(268.4146, abs=1e-9)
    assert PAPER.flow_for_speed_g_min(0, 10) == 0.0  # regression negative: clamped
    assert PAPER.speed_for_flow_rpm(268.4146, 10) == pytest.approx(11.0, abs=1e-9)


# speeds >= 2 r/min: below that G4 gives a negative flow (clamped to 0), not invertible
@given(st.floats(min_value=2.0, max_value=70.0), st.floats(min_value=1.0, max_value=40.0))
def test_discharge_inverse_round_trip(speed: float, gate: float) -> None:
    q = PAPER.flow_for_speed_g_min(speed, gate)
    assert PAPER.speed_for_flow_rpm(q, gate) == pytest.approx(speed, rel=1e-10)
    assert PAPER.flow_for_speed_g_min(PAPER.speed_for_flow_rpm(q, gate), gate) == pytest.approx(
        q, rel=1e-10
    )


@given(st.floats(min_value=1.5, max_value=5.0))
def test_voltage_inverse_round_trip(voltage: float) -> None:
    speed = PAPER.speed_for_voltage_rpm(voltage)
    assert PAPER.voltage_for_speed_v(speed) == pytest.approx(voltage, rel=1e-10)


# --- target chain and range errors -----------------------------------------------------


def test_200_kg_h_needs_64_7_rpm() -> None:
    per_motor = per_motor_flow_from_kg_h(200.0, motors=2)  # 1666.67 g/min
    assert PAPER.speed_for_flow_rpm(per_motor, 10) == pytest.approx(64.7, abs=0.05)
    with pytest.raises(c.OutOfRange) as info:
        PAPER.check_reachable_flow(per_motor, 10, motors=2)
    err = info.value
    assert err.limit_name == "max"
    assert err.needed_rpm == pytest.approx(64.73, abs=0.01)
    assert err.limit_rpm == pytest.approx(58.23, abs=1e-9)
    assert err.limit_voltage_v == 5.0
    msg = str(err)
    assert "200 kg/h" in msg and "64.7 r/min" in msg and "58.2 r/min" in msg
    assert "5 V" in msg and "short by 6.5 r/min" in msg
    with pytest.raises(c.OutOfRange):
        PAPER.target_voltage_v(per_motor, 10)
    assert isinstance(err, ValueError)


def test_3_rpm_is_below_stop_voltage() -> None:
    # DOMAIN decision: 3 r/min needs 1.48 V < 1.5 V stop voltage -> out of range
    assert PAPER.voltage_for_speed_v(3.0) == pytest.approx((3 + 20.32) / 15.71)
    assert PAPER.voltage_for_speed_v(3.0) < 1.5
    with pytest.raises(c.OutOfRange) as info:
        PAPER.check_reachable_speed(3.0)
    assert info.value.limit_name == "min"
    assert info.value.limit_rpm == pytest.approx(3.245)
    assert "1.5 V stop voltage" in str(info.value)


def test_zero_flow_is_out_of_range() -> None:
    with pytest.raises(c.OutOfRange, match="stop voltage"):
        PAPER.target_voltage_v(0.0, 10)


def test_reachable_target() -> None:
    q = PAPER.flow_for_speed_g_min(43.0, 10)
    reach = PAPER.check_reachable_flow(q, 10)
    assert reach.speed_rpm == pytest.approx(43.0)
    assert reach.voltage_v == pytest.approx((43 + 20.32) / 15.71)
    assert PAPER.target_voltage_v(q, 10) == pytest.approx(reach.voltage_v)
    # the exact limits are reachable (round-off tolerated)
    assert PAPER.check_reachable_speed(PAPER.max_speed_rpm).voltage_v == pytest.approx(5.0)
    assert PAPER.check_reachable_speed(PAPER.min_speed_rpm).voltage_v == pytest.approx(1.5)
    q_max = PAPER.flow_for_speed_g_min(PAPER.max_speed_rpm, 10)
    assert PAPER.target_voltage_v(q_max, 10) == pytest.approx(5.0)


@given(st.floats(min_value=3.3, max_value=58.2), st.floats(min_value=2.0, max_value=30.0))
def test_target_chain_round_trip(speed: float, gate: float) -> None:
    q = PAPER.flow_for_speed_g_min(speed, gate)
    volt = PAPER.target_voltage_v(q, gate)
    assert 1.5 <= volt <= 5.0
    back = PAPER.flow_for_speed_g_min(PAPER.speed_for_voltage_rpm(volt), gate)
    assert back == pytest.approx(q, rel=1e-9)


def test_calibration_validation() -> None:
    with pytest.raises(ValueError, match="stop_voltage_v"):
        c.Calibration(stop_voltage_v=5.0)
    with pytest.raises(ValueError, match="stop_voltage_v"):
        c.Calibration(stop_voltage_v=float("nan"))
    with pytest.raises(ValueError, match="max_voltage_v"):
        c.Calibration(max_voltage_v=-1.0)
    with pytest.raises(ValueError, match="slope_rpm_per_v"):
        c.Calibration(speed=c.SpeedFit(slope_rpm_per_v=-1.0, intercept_rpm=60.0, r2=0.9))
    with pytest.raises(ValueError, match="stop voltage"):
        c.Calibration(speed=c.SpeedFit(slope_rpm_per_v=10.0, intercept_rpm=-20.0, r2=0.9))
    bad_q = dataclasses.replace(c.PAPER_DISCHARGE_FIT, cn_g_min_per_rpm=0.0)
    with pytest.raises(ValueError, match="cn_g_min_per_rpm"):
        c.Calibration(discharge=bad_q)
    with pytest.raises(ValueError, match="slope_rpm_per_v"):
        c.SpeedFit(slope_rpm_per_v=float("nan"), intercept_rpm=0.0, r2=1.0)


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: PAPER.speed_for_voltage_rpm(float("nan")), "voltage_v"),
        (lambda: PAPER.speed_for_voltage_rpm(5.5), "voltage_v"),
        (lambda: PAPER.speed_for_voltage_rpm(-0.1), "voltage_v"),
        (lambda: PAPER.voltage_for_speed_v(-1.0), "speed_rpm"),
        (lambda: PAPER.flow_for_speed_g_min(-1.0, 10), "speed_rpm"),
        (lambda: PAPER.flow_for_speed_g_min(10, 0.0), "gate_mm"),
        (lambda: PAPER.speed_for_flow_rpm(float("nan"), 10), "flow_g_min"),
        (lambda: PAPER.target_voltage_v(-5.0, 10), "flow_g_min_per_motor"),
        (lambda: PAPER.target_voltage_v(500.0, float("nan")), "gate_mm"),
        (lambda: PAPER.check_reachable_flow(500.0, 10, motors=0), "motors"),
    ],
)
def test_bad_input_names_argument(call, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        call()


def test_table_constants_read_only() -> None:
    assert c.G_TABLE1_VOLTAGE_V.shape == c.G_TABLE1_SPEED_RPM.shape == (8,)
    with pytest.raises(ValueError):
        c.G_TABLE1_SPEED_RPM[0] = 1.0
