"""PID: hand-computed steps, limits, anti-windup, bumpless transfer, unit conversions."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.pid import PID, Fx3uPid, IncrementalPID, PIDGains, from_fx3u, to_fx3u


def test_per_sample_conversion_round_trip():
    g = PIDGains(1.0, 0.1, 0.1)
    assert g.to_per_sample(0.1) == pytest.approx((1.0, 0.01, 1.0))
    back = PIDGains.from_per_sample(*g.to_per_sample(0.1), sample_time_s=0.1)
    assert back.kp == g.kp and back.ki_per_s == pytest.approx(g.ki_per_s)
    assert back.kd_s == pytest.approx(g.kd_s)


def test_hand_computed_positional_steps():
    # kp=0.5, ki=2/s, kd=0.1 s, dt=0.1, derivative on error, wide limits.
    pid = PID(PIDGains(0.5, 2.0, 0.1), output_limits=(-100, 100), derivative_on="error")
    u1 = pid.update(10.0, 0.0, 0.1)  # e=10: P=5, I=2, D=0 (first sample)
    assert u1 == pytest.approx(7.0)
    u2 = pid.update(10.0, 4.0, 0.1)  # e=6: P=3, I=2+1.2, D=0.1*(6-10)/0.1=-4
    assert u2 == pytest.approx(3 + 3.2 - 4)
    t = pid.last_terms
    assert (t.p, t.i, t.d) == pytest.approx((3.0, 3.2, -4.0))


def test_derivative_on_measurement_has_no_setpoint_kick():
    pid = PID(PIDGains(0.0, 0.0, 1.0), output_limits=(-100, 100))
    pid.update(0.0, 1.0, 0.1)
    assert pid.update(50.0, 1.0, 0.1) == 0.0  # setpoint jump, measurement still


def test_feedforward_adds_then_clamps():
    pid = PID(PIDGains(0.1), output_limits=(0, 5))
    assert pid.update(10, 10, 0.1, feedforward=3.0) == pytest.approx(3.0)
    assert pid.update(100, 0, 0.1, feedforward=3.0) == 5.0


def test_conditional_integration_stops_windup():
    pid = PID(PIDGains(0.1, 1.0), output_limits=(0, 5))
    for _ in range(200):  # far below target, saturated high
        pid.update(100.0, 0.0, 0.1)
    assert pid.integral <= 5.0 + 1e-9
    # Once the error reverses, the output leaves the limit at once (no wound-up integral).
    u = pid.update(0.0, 50.0, 0.1)
    assert u < 5.0


def test_back_calculation_bounds_integral():
    pid = PID(PIDGains(0.1, 1.0), output_limits=(0, 5), anti_windup="back-calculation",
              tracking_time_s=0.5)
    for _ in range(500):
        pid.update(100.0, 0.0, 0.1)
    free = PID(PIDGains(0.1, 1.0), output_limits=(-1e9, 1e9))
    for _ in range(500):
        free.update(100.0, 0.0, 0.1)
    assert pid.integral < 0.05 * free.integral


def test_bumpless_manual_to_auto():
    pid = PID(PIDGains(0.05, 0.5, 0.01), output_limits=(0, 5))
    pid.bumpless_start(output=3.2, setpoint=35.0, measurement=30.0, feedforward=1.0)
    u = pid.update(35.0, 30.0, 0.1, feedforward=1.0)
    # Only the integral's one-step growth separates it from the manual value.
    assert u == pytest.approx(3.2 + 0.5 * 5.0 * 0.1)


def test_bumpless_gain_change():
    pid = PID(PIDGains(0.05, 0.5, 0.02), output_limits=(0, 5))
    pid.update(35.0, 20.0, 0.1)
    pid.update(35.0, 25.0, 0.1)
    before = pid.last_terms.output
    pid.set_gains(PIDGains(0.2, 0.5, 0.05))
    pid_ref = pid.gains
    # With the same error and rate, the new P+D is absorbed by the integral.
    e, rate = 10.0, -(25.0 - 20.0) / 0.1
    assert pid.integral + pid_ref.kp * e + pid_ref.kd_s * rate == pytest.approx(before)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(0, 10), st.floats(0, 10), st.floats(0, 1),
    st.lists(st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(1e-3, 1)),
             min_size=1, max_size=30),
    st.sampled_from(["conditional", "back-calculation"]),
    st.floats(-10, 10),
)
def test_output_always_inside_limits(kp, ki, kd, steps, aw, ff):
    pid = PID(PIDGains(kp, ki, kd), output_limits=(0.0, 5.0), anti_windup=aw,
              tracking_time_s=1.0)
    for r, y, dt in steps:
        u = pid.update(r, y, dt, feedforward=ff)
        assert 0.0 <= u <= 5.0


def test_incremental_pid_hand_computed():
    pid = IncrementalPID(0.5, 0.2, 0.1, output_limits=(0, 10))
    u1 = pid.update(1.0, 0.0)  # e=1: 0.5*1 + 0.2*1 + 0.1*1 = 0.8
    assert u1 == pytest.approx(0.8)
    u2 = pid.update(1.0, 0.5)  # e=0.5: 0.5*-0.5 + 0.1 + 0.1*(0.5-2) = -0.3
    assert u2 == pytest.approx(0.5)
    pid2 = IncrementalPID(10, 10, 0, output_limits=(0, 1))
    assert pid2.update(5, 0) == 1.0  # clamped


def test_fx3u_conversion_round_trip():
    g = PIDGains(0.05, 0.25, 0.005)
    p = to_fx3u(g, 0.1, pv_counts_per_unit=10, mv_counts_per_output=400)
    assert p == Fx3uPid(kp_pct=200, ti_100ms=2, td_10ms=10, sample_ms=100)
    back, ts = from_fx3u(p, pv_counts_per_unit=10, mv_counts_per_output=400)
    assert ts == 0.1 and back.kp == pytest.approx(0.05)
    assert back.ki_per_s == pytest.approx(0.25) and back.kd_s == pytest.approx(0.005)


def test_fx3u_conversion_rejects_unrepresentable():
    with pytest.raises(ValueError, match="kp must be within"):
        to_fx3u(PIDGains(1000.0), 0.1, pv_counts_per_unit=1, mv_counts_per_output=400)
    with pytest.raises(ValueError, match="sample time"):
        to_fx3u(PIDGains(0.05), 0.0001, pv_counts_per_unit=10, mv_counts_per_output=400)


@pytest.mark.parametrize("field", ["kp", "ki_per_s", "kd_s"])
def test_gains_reject_negative_and_nan(field):
    for bad in (-1.0, math.nan):
        with pytest.raises(ValueError, match=field):
            PIDGains(**{"kp": 1.0, field: bad})


def test_pid_rejects_bad_arguments():
    pid = PID(PIDGains(1.0))
    with pytest.raises(ValueError, match="dt_s"):
        pid.update(1, 0, -0.1)
    with pytest.raises(ValueError, match="measurement"):
        pid.update(1, math.nan, 0.1)
    with pytest.raises(ValueError, match="output_limits"):
        PID(PIDGains(1.0), output_limits=(5, 0))
    with pytest.raises(ValueError, match="derivative_on"):
        PID(PIDGains(1.0), derivative_on="both")
    with pytest.raises(ValueError, match="sample_time_s"):
        PIDGains(1).to_per_sample(0)
