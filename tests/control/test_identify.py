"""control.identify: the motor fit recovers an exactly known plant from its edge times
(computed here from the closed-form step response, not from the module's own model),
the dead-zone ramps bracket the stop and start voltages, and the FOPDT fit recovers the
liquid line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control import identify as ident
from control.identify_line import fit_line
from control.plants import LiquidLine

A, B, T, DELAY = 15.474, -20.015, 1.0, 0.03  # r/min/V, r/min, s, s


def edges_of_step(voltage_v: float, horizon_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Edge times of a step from rest at t = DELAY: theta(t) = n_ss ((t-d) - T (1 -
    e^{-(t-d)/T})) / 60 reaches k/4 turns (bisection on the closed form)."""
    n_ss = A * voltage_v + B

    def theta(t: float) -> float:
        x = max(t - DELAY, 0.0)
        return n_ss * (x - T * (1.0 - math.exp(-x / T))) / 60.0

    times, k = [], 1
    while True:
        lo, hi = 0.0, horizon_s
        if theta(hi) < k / 4:
            break
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if theta(mid) < k / 4 else (lo, mid)
        times.append(0.5 * (lo + hi))
        k += 1
    return np.array(times), np.arange(1, len(times) + 1, dtype=float)


def step_record(voltage_v: float, horizon_s: float = 8.0) -> ident.MotorRecord:
    et, ec = edges_of_step(voltage_v, horizon_s)
    return ident.MotorRecord(np.array([-0.5, 0.0]), np.array([0.0, voltage_v]), et, ec)


def test_motor_fit_recovers_an_exact_plant():
    fit = ident.fit_motor([step_record(3.0), step_record(5.0), step_record(4.0)],
                          on_voltage_v=1.0)
    assert fit.gain_rpm_per_v == pytest.approx(A, rel=1e-4)
    assert fit.offset_rpm == pytest.approx(B, abs=2e-3)
    assert fit.lag_s == pytest.approx(T, rel=1e-3)
    assert fit.delay_s == pytest.approx(DELAY, abs=1e-3)
    assert fit.r2 == pytest.approx(1.0, abs=1e-9)
    assert fit.ci["lag_s"] < 1e-3  # exact data: the interval collapses


def test_lag_positions_matches_the_closed_form():
    t = np.array([0.5, 1.0, 2.0, 5.0])
    th, n = ident.lag_positions(np.array([0.0]), np.array([30.0]), t, 2.0)
    exact = 30.0 * (t - 2.0 * (1 - np.exp(-t / 2.0))) / 60.0
    assert th == pytest.approx(exact, rel=1e-12)
    assert n == pytest.approx(30.0 * (1 - np.exp(-t / 2.0)), rel=1e-12)


def test_motor_fit_needs_edges():
    rec = ident.MotorRecord(np.array([0.0]), np.array([3.0]), np.array([0.5, 1.0]),
                            np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match="1 edge intervals; a motor fit needs at least 8"):
        ident.fit_motor(rec, on_voltage_v=1.0)


def test_record_rejects_times_that_do_not_increase():
    with pytest.raises(ValueError, match="must increase"):
        ident.MotorRecord(np.array([0.0, 0.0]), np.array([1.0, 2.0]), np.array([]),
                          np.array([]))
    with pytest.raises(ValueError, match="edge_t_s contains NaN"):
        ident.MotorRecord(np.array([0.0]), np.array([1.0]), np.array([math.nan]),
                          np.array([1.0]))


def ramp_record(stop_v: float, v_from: float, v_to: float, rate_v_s: float,
                t_end_s: float, dt: float = 0.01) -> ident.MotorRecord:
    """A ramp simulated finely (dt) with a hard stop voltage, edges at k/4 turns."""
    ct = np.arange(0.0, t_end_s, 0.1)
    ramp = v_from + np.sign(v_to - v_from) * rate_v_s * np.maximum(ct - 6.0, 0.0)
    cv = np.where(ct < 6.0, v_from, np.clip(ramp, min(v_from, v_to), max(v_from, v_to)))
    n = th = 0.0
    edges, k = [], 1
    for i, t0 in enumerate(ct):
        u = max(A * cv[i] + B, 0.0) if cv[i] >= stop_v else 0.0
        for j in range(int(round(0.1 / dt))):
            n = u + (n - u) * math.exp(-dt / T)
            th += n * dt / 60.0
            while th >= k / 4:
                edges.append(t0 + (j + 1) * dt)
                k += 1
    return ident.MotorRecord(ct, cv, np.array(edges), np.arange(1, len(edges) + 1.0))


def test_the_ramps_bracket_the_stop_and_start_voltages():
    fit = ident.MotorFit(A, B, T, 0.0, 1.0, {}, 0.0, 0)
    down = ramp_record(1.6, 2.1, 1.2, 0.01, 100.0)
    stop = ident.stop_voltage(down, fit)
    assert abs(stop.voltage_v - 1.6) <= stop.half_width_v + 0.01
    assert stop.half_width_v < 0.05
    up = ramp_record(1.6, 1.2, 2.1, 0.01, 60.0)
    start = ident.start_voltage(up, fit)
    assert abs(start.voltage_v - 1.6) <= start.half_width_v + 0.01
    assert start.half_width_v < 0.05


def test_line_fit_recovers_the_papers_line_with_meter_noise():
    line = LiquidLine()  # K 1, tau 6 s, T 3.63 s
    sim = line.simulator()
    rng = np.random.default_rng(3)
    ct, cu = np.array([0.0, 40.0, 80.0]), np.array([0.3, 0.8, 0.6])
    t, y = [], []
    for k in range(1200):
        u = cu[np.searchsorted(ct, k * 0.1, side="right") - 1]
        sim.step(u, 0.1)
        t.append((k + 1) * 0.1)
        y.append(sim.flow_m3_h + 0.002 * rng.normal())
    fit = fit_line(ct, cu, np.array(t), np.array(y))
    assert fit.gain == pytest.approx(1.0, rel=0.01)
    assert fit.lag_s == pytest.approx(3.63, rel=0.03)
    assert fit.delay_s == pytest.approx(6.0, abs=0.05)
    assert fit.r2 > 0.999
    assert fit.ci["delay_s"] < 0.1
