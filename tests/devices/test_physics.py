"""Simulated bench physics: integer pulses and edge times, discharge bias, hopper, liquid."""

import math

import numpy as np
import pytest

from control.calibration import fit_speed_voltage
from devices.sim import noise
from devices.sim.physics import (
    GranularBench,
    GranularBenchSettings,
    LiquidBench,
    SensorFaults,
)


def test_shaft_pulses_and_edge_period_match_speed():
    b = GranularBench(settings=GranularBenchSettings(**noise.OFF))  # exact relations
    for _ in range(600):  # 60 s at 3.5 V
        b.tick(0.1, 3.5)
    n = b.speed_rpm
    assert n == pytest.approx(b.motor.static_speed_rpm(3.5), rel=1e-6)
    # The last edge period gives the speed at steady state, 60 / (4 * period), to the
    # 0.1 ms the PLC stamps edges with (period = difference of two rounded stamps).
    period = 60.0 / (4 * n)
    assert b.shaft.period_s == pytest.approx(period, abs=1.0e-4)
    assert b.shaft.period_raw == round(b.shaft.period_s * 1e4)
    # Integer count ~ revolutions * 4 (the first second is the lag's transient).
    assert isinstance(b.shaft.count, int)
    expected = (n * 60 - n * 1.0 * (1 - math.exp(-60))) / 60 * 4
    assert abs(b.shaft.count - expected) <= 1


def test_wheel_pulses_follow_ground_speed_and_faults():
    b = GranularBench(faults=SensorFaults(wheel_2_stuck=True, wheel_1_slip=0.5))
    b.set_ground_speed_kmh(3.6)  # 1 m/s
    for _ in range(100):
        b.tick(0.1, 0.0)
    per_rev = 16 / (math.pi * b.settings.roller_diameter_m)  # pulses per metre
    assert b.wheel_1.count == int(10 * per_rev * 0.5)
    assert b.wheel_2.count == 0
    with pytest.raises(ValueError, match="speed_kmh"):
        b.set_ground_speed_kmh(-1)


def test_discharge_has_the_configured_bias_and_hopper_empties():
    s = GranularBenchSettings(discharge_noise=0.0, hopper_kg=0.5)
    b = GranularBench(settings=s)
    for _ in range(100):
        b.tick(0.1, 4.0)
    assert b.catch_g > 0
    # The catch of one unit is capped by the hopper shared by both units.
    for _ in range(6000):
        b.tick(0.1, 5.0)
    assert b.hopper_g == pytest.approx(0.0, abs=1e-9)
    assert b.discharged_g == pytest.approx(250.0)
    q = b.true_flow_g_min(30.0)
    assert q == pytest.approx((-28.909 + 26.0226 * 30 + 1.1075 * 10) * 1.02)


def test_calibration_on_the_simulator_finds_its_true_slope():
    """On the noisy bench (devices/sim/noise.py) a calibration averages: the mean speed
    from the Hall edges over 20 s after 5 s at each voltage."""
    b = GranularBench()
    volts, speeds = [], []
    for vc in (5.0, 4.5, 4.0, 3.5, 3.0, 2.5, 2.0):
        for _ in range(50):
            b.tick(0.1, vc)
        c0, t0 = b.shaft.count, b.shaft.last_edge_s
        for _ in range(200):
            b.tick(0.1, vc)
        volts.append(vc)
        speeds.append(15.0 * (b.shaft.count - c0) / (b.shaft.last_edge_s - t0))
    fit = fit_speed_voltage(volts, speeds)
    assert fit.slope_rpm_per_v == pytest.approx(b.settings.gain_rpm_per_v, rel=0.01)
    assert fit.slope_rpm_per_v != pytest.approx(15.71, rel=0.005)  # the bias is visible


def test_liquid_bench_reaches_commanded_flow_after_dead_time():
    b = LiquidBench(rng=np.random.default_rng(3))
    b.running, b.frequency_hz = True, 200.0
    for _ in range(59):
        b.tick(0.1)
    assert b.true_flow_m3_h == pytest.approx(0.0, abs=1e-12)  # still inside the 6 s delay
    for _ in range(600):
        b.tick(0.1)
    assert b.true_flow_m3_h == pytest.approx(0.5, rel=1e-3)
    assert abs(b.read_flow_m3_h() - 0.5) < 0.02
    assert b.total_m3 > 0
