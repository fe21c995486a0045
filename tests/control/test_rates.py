"""Tests for control.rates (G1, G2, G5, unit conversions)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from control import rates as r

# --- G1 ground speed -------------------------------------------------------------------


def test_ground_speed_golden() -> None:
    # 16 pulses = one revolution of a 0.2 m roller = 0.2*pi m in 1 s -> 3.6*0.2*pi km/h
    assert r.ground_speed_kmh(16, 1.0, 0.2) == pytest.approx(3.6 * 0.2 * math.pi, rel=1e-12)
    # explicit G1: V = 3.6 * m * pi * D / (16 * t)
    assert r.ground_speed_kmh(37, 2.0, 0.15) == pytest.approx(
        3.6 * 37 * math.pi * 0.15 / (16 * 2.0), rel=1e-12
    )
    assert r.ground_speed_kmh(0, 1.0, 0.2) == 0.0
    assert r.ground_speed_kmh(8, 1.0, 0.2, magnets=8) == pytest.approx(3.6 * 0.2 * math.pi)


def test_two_sensors_takes_larger() -> None:
    left = r.ground_speed_kmh(20, 1.0, 0.2)
    right = r.ground_speed_kmh(25, 1.0, 0.2)
    assert r.ground_speed_two_sensors_kmh(20, 25, 1.0, 0.2) == right
    assert r.ground_speed_two_sensors_kmh(25, 20, 1.0, 0.2) == right
    assert right > left


def test_two_sensors_validates_both() -> None:
    with pytest.raises(ValueError, match="pulses"):
        r.ground_speed_two_sensors_kmh(10, -1, 1.0, 0.2)


# --- G5 shaft speed --------------------------------------------------------------------


def test_shaft_speed_golden() -> None:
    # G5: 15 * m / t with 4 magnets
    assert r.shaft_speed_rpm(4, 1.0) == pytest.approx(15.0 * 4)
    assert r.shaft_speed_rpm(7, 2.0) == pytest.approx(15.0 * 7 / 2.0)
    # resolution: one pulse in 60 s is 0.25 r/min
    assert r.shaft_speed_rpm(1, 60.0) == pytest.approx(0.25)
    assert r.shaft_speed_rpm(0, 1.0) == 0.0


def test_shaft_speed_from_period() -> None:
    # 50 r/min with 4 magnets -> 200 edges/min -> period 0.3 s
    assert r.shaft_speed_from_period_rpm(0.3) == pytest.approx(50.0)
    # 3 r/min -> one pulse every 5 s
    assert r.shaft_speed_from_period_rpm(5.0) == pytest.approx(3.0)
    assert r.shaft_speed_from_period_rpm(0.5, magnets=1) == pytest.approx(120.0)


@given(st.integers(min_value=0, max_value=10_000), st.floats(min_value=0.01, max_value=600))
def test_count_and_period_agree(pulses: int, window_s: float) -> None:
    if pulses == 0:
        return
    period = window_s / pulses
    assert r.shaft_speed_rpm(pulses, window_s) == pytest.approx(
        r.shaft_speed_from_period_rpm(period), rel=1e-9
    )


# --- units -----------------------------------------------------------------------------


def test_units_golden() -> None:
    assert r.kg_h_to_g_min(60.0) == pytest.approx(1000.0)
    assert r.kg_h_to_g_min(200.0) == pytest.approx(3333.333333333, rel=1e-12)
    assert r.g_min_to_kg_h(1000.0) == pytest.approx(60.0)


@given(st.floats(min_value=0.0, max_value=1e6, allow_nan=False))
def test_units_round_trip(x: float) -> None:
    assert r.g_min_to_kg_h(r.kg_h_to_g_min(x)) == pytest.approx(x, rel=1e-12, abs=1e-12)
    assert r.kg_h_to_g_min(r.g_min_to_kg_h(x)) == pytest.approx(x, rel=1e-12, abs=1e-12)


def test_manual_presets() -> None:
    assert r.MANUAL_PRESETS_KG_H == (200.0, 150.0, 100.0, 50.0)
    # 200 kg/h total over 2 motors = 1666.67 g/min per motor
    assert r.per_motor_flow_from_kg_h(200.0) == pytest.approx(200_000 / 60 / 2)
    assert r.per_motor_flow_from_kg_h(200.0, motors=1) == pytest.approx(200_000 / 60)


# --- G2 rate model ---------------------------------------------------------------------


def test_rate_model_units_check() -> None:
    # DOMAIN.md: 1 g/min over 1 m swath at 1 km/h is 0.6 kg/ha (slip 1, one motor)
    assert r.rate_kg_ha(1.0, 1.0, 1.0, motors=1, slip=1.0) == pytest.approx(0.6)
    assert r.total_flow_g_min(0.6, 1.0, 1.0, motors=1, slip=1.0) == pytest.approx(1.0)


def test_rate_model_golden() -> None:
    # Q = 300 kg/ha, V = 4 km/h, B = 0.6 m, N = 2, k_v = 1.05
    per_motor = 300 * 1.05 * 4 * 0.6 / 0.6
    assert r.per_motor_flow_g_min(300, 4, 0.6) == pytest.approx(per_motor)
    assert r.total_flow_g_min(300, 4, 0.6) == pytest.approx(2 * per_motor)
    assert r.total_flow_g_min(300, 4, 0.6, motors=3) == pytest.approx(3 * per_motor)
    # G2 as printed: Q = 0.6 q / (k_v V B N), q total
    assert r.rate_kg_ha(2 * per_motor, 4, 0.6) == pytest.approx(300)
    assert r.total_flow_g_min(300, 0.0, 0.6) == 0.0


@given(
    st.floats(min_value=0.0, max_value=2000.0),
    st.floats(min_value=0.1, max_value=20.0),
    st.floats(min_value=0.05, max_value=10.0),
    st.integers(min_value=1, max_value=12),
    st.floats(min_value=0.8, max_value=1.3),
)
def test_rate_model_round_trip(q: float, speed: float, width: float, n: int, slip: float) -> None:
    flow = r.total_flow_g_min(q, speed, width, motors=n, slip=slip)
    assert r.rate_kg_ha(flow, speed, width, motors=n, slip=slip) == pytest.approx(
        q, rel=1e-12, abs=1e-12
    )
    assert flow == pytest.approx(n * r.per_motor_flow_g_min(q, speed, width, n, slip), rel=1e-12)


# --- bad input -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: r.ground_speed_kmh(10, -1.0, 0.2), "window_s"),
        (lambda: r.ground_speed_kmh(10, 0.0, 0.2), "window_s"),
        (lambda: r.ground_speed_kmh(10, float("nan"), 0.2), "window_s"),
        (lambda: r.ground_speed_kmh(-1, 1.0, 0.2), "pulses"),
        (lambda: r.ground_speed_kmh(1.5, 1.0, 0.2), "pulses"),
        (lambda: r.ground_speed_kmh(10, 1.0, 0.0), "roller_diameter_m"),
        (lambda: r.ground_speed_kmh(10, 1.0, 0.2, magnets=0), "magnets"),
        (lambda: r.shaft_speed_rpm(3, -2.0), "window_s"),
        (lambda: r.shaft_speed_from_period_rpm(0.0), "period_s"),
        (lambda: r.shaft_speed_from_period_rpm(float("inf")), "period_s"),
        (lambda: r.kg_h_to_g_min(float("nan")), "rate_kg_h"),
        (lambda: r.kg_h_to_g_min(-5.0), "rate_kg_h"),
        (lambda: r.g_min_to_kg_h(-5.0), "flow_g_min"),
        (lambda: r.total_flow_g_min(float("nan"), 4, 0.6), "rate_kg_ha"),
        (lambda: r.total_flow_g_min(100, -4, 0.6), "speed_kmh"),
        (lambda: r.total_flow_g_min(100, 4, 0.0), "width_per_motor_m"),
        (lambda: r.total_flow_g_min(100, 4, 0.6, motors=0), "motors"),
        (lambda: r.per_motor_flow_g_min(100, 4, 0.6, slip=0.0), "slip"),
        (lambda: r.rate_kg_ha(100, 0.0, 0.6), "speed_kmh"),
        (lambda: r.rate_kg_ha(-1, 4, 0.6), "total_flow_g_min"),
        (lambda: r.per_motor_flow_from_kg_h(100, motors=0), "motors"),
    ],
)
def test_bad_input_names_argument(call, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        call()
