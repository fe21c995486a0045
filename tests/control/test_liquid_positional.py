"""The fair liquid baseline: positional PID (derivative on measurement, anti-windup) on
the sampled exact-delay line (control.liquid_loop.simulate_positional_pid)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.liquid_loop import simulate_pid, simulate_positional_pid
from control.pid import PIDGains

TS = 0.1
A = math.exp(-TS / 3.63)  # ZOH decay of the line's lag over one sample


def test_first_steps_by_hand():
    # kp 1, ki 0.1 /s, kd 2 s, r = 0.3: during the 6 s dead time y = 0, so
    # u_k = kp e + ki e Ts (k + 1) = 0.3 + 0.003 (k + 1); no derivative (y constant).
    res = simulate_positional_pid(PIDGains(1.0, 0.1, 2.0), 0.3, horizon_s=6.2)
    assert res.output_m3_h[:3] == pytest.approx([0.303, 0.306, 0.309], abs=1e-12)
    assert res.output_m3_h[60] == pytest.approx(0.3 + 0.003 * 61, abs=1e-12)
    assert np.all(res.measured_m3_h[:61] == 0.0)
    # The first command reaches the output after tau = 60 samples, through the lag.
    assert res.measured_m3_h[61] == pytest.approx(0.303 * (1 - A), abs=1e-12)
    # and then the derivative on the measurement acts: u_61 = kp e + I - kd dy/dt
    y = res.measured_m3_h[61]
    e = 0.3 - y
    i = 0.003 * 61 + 0.1 * e * TS
    assert res.output_m3_h[61] == pytest.approx(e + i - 2.0 * y / TS, abs=1e-12)


def test_incremental_clamp_cancels_the_proportional_action():
    # The same gains per sample (Kp 1, Ki 0.01, Kd 20) in the velocity form: the kick
    # du0 = 0.3 + 0.003 + 6 saturates at 1, du1 = 0.003 - 6 clamps to 0, and from then on
    # only the integral is left (u2 = 0.003, u60 = 0.003 * 59) where the positional form
    # holds 0.3 + 0.003 (k + 1).
    inc = simulate_pid(PIDGains(1.0, 0.1, 2.0), 0.3, horizon_s=6.0)
    pos = simulate_positional_pid(PIDGains(1.0, 0.1, 2.0), 0.3, horizon_s=6.0)
    assert inc.output_m3_h[:3] == pytest.approx([1.0, 0.0, 0.003], abs=1e-12)
    assert inc.output_m3_h[60] == pytest.approx(0.003 * 59, abs=1e-12)
    assert pos.output_m3_h[2] == pytest.approx(0.309, abs=1e-12)


def test_no_derivative_kick_on_the_setpoint_step():
    with_d = simulate_positional_pid(PIDGains(1.0, 0.5, 2.0), 0.6, horizon_s=6.0)
    without = simulate_positional_pid(PIDGains(1.0, 0.5, 0.0), 0.6, horizon_s=6.0)
    assert with_d.output_m3_h[0] == pytest.approx(0.6 + 0.03, abs=1e-12)
    np.testing.assert_array_equal(with_d.output_m3_h, without.output_m3_h)


def test_conditional_integration_stops_the_windup():
    # kp 1, ki 1 /s, r = 0.8: u = 0.8 + 0.08 (k + 1) passes the pump's 1 m^3/h at k = 2,
    # so the integral stays at 0.16 while the command is held at the limit (6 s of dead
    # time). The first sample whose raw output 1.1 e + 0.16 is back under 1 gives exactly
    # that; a wound-up integral (0.08 per sample for 60+ samples) would hold 1 for long.
    res = simulate_positional_pid(PIDGains(1.0, 1.0, 0.0), 0.8, horizon_s=20.0)
    u, e = res.output_m3_h, 0.8 - res.measured_m3_h
    assert u[0] == pytest.approx(0.88) and u[1] == pytest.approx(0.96)
    assert np.all(u[2:62] == 1.0)
    raw = 1.1 * e + 0.16
    k = int(np.argmax(raw[2:] <= 1.0)) + 2
    assert 62 <= k < 120
    assert np.all(u[2:k] == 1.0)
    assert u[k] == pytest.approx(raw[k], abs=1e-12)


def test_back_calculation_is_selectable_and_bounded():
    res = simulate_positional_pid(PIDGains(1.0, 1.0, 0.0), 0.8, horizon_s=30.0,
                                  anti_windup="back-calculation")
    assert res.output_m3_h.min() >= 0.0 and res.output_m3_h.max() <= 1.0
    with pytest.raises(ValueError, match="anti_windup"):
        simulate_positional_pid(PIDGains(1.0), 0.8, anti_windup="none")


def test_setpoint_step_mid_run_gives_no_derivative_kick():
    # The loop's PID (derivative on the measurement): steady at 0.3 m^3/h, the setpoint
    # steps to 0.6 with the flow unchanged: the output moves by kp de + ki de Ts only.
    from control.pid import PID

    def step_change(derivative_on: str) -> float:
        pid = PID(PIDGains(1.0, 0.1, 2.0), output_limits=(0.0, 1.0),
                  derivative_on=derivative_on)
        pid.bumpless_start(0.3, 0.3, 0.3)
        before = pid.update(0.3, 0.3, TS)
        return pid.update(0.6, 0.3, TS) - before

    assert step_change("measurement") == pytest.approx(0.3 + 0.1 * 0.3 * TS, abs=1e-12)
    # on the error the same step kicks by kd de / Ts = 6 (to the pump limit)
    assert step_change("error") == pytest.approx(0.7, abs=1e-12)
