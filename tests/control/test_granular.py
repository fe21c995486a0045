"""Runtime granular controller and the reference closed loop."""

import pytest

from control.calibration import OutOfRange
from control.granular import (
    DEFAULT_GAINS,
    GranularController,
    minimum_time_bound_s,
    simulate_granular,
)
from control.metrics import step_metrics
from control.pid import PIDGains
from control.schedule import PAPER_TABLE2


@pytest.mark.parametrize(("target", "bound"), [(50, 1.9), (35, 0.9), (19, 0.4), (6.5, 0.2)])
def test_minimum_time_bound_matches_issue_figures(target, bound):
    assert minimum_time_bound_s(target) == pytest.approx(bound)


@pytest.mark.parametrize("target", [50.0, 35.0, 19.0, 6.5])
def test_default_controller_settles_at_bound_without_overshoot(target):
    res = simulate_granular(GranularController(), target, horizon_s=6.0)
    m = step_metrics(res.t_s, res.speed_rpm, target)
    assert m.settling_time_s <= minimum_time_bound_s(target) + 0.2 + 1e-9
    assert m.overshoot_pct <= 2.0
    assert res.voltage_v.min() >= 0.0 and res.voltage_v.max() <= 5.0


def test_paper_table2_gains_do_not_settle_at_100ms():
    # DOMAIN §4: tuned in continuous time without the clamp, they oscillate at Ts = 0.1 s.
    res = simulate_granular(GranularController(PAPER_TABLE2, feedforward=False), 6.5,
                            horizon_s=10.0)
    assert step_metrics(res.t_s, res.speed_rpm, 6.5).settling_time_s is None


def test_unreachable_target_is_refused_with_reason():
    c = GranularController()
    with pytest.raises(OutOfRange, match="64.7 r/min"):
        c.set_target_rpm(64.7)
    with pytest.raises(OutOfRange, match="stop voltage"):
        c.set_target_rpm(3.0)


def test_schedule_switches_segment_by_target_voltage():
    c = GranularController(PAPER_TABLE2)
    c.set_target_rpm(50.0)
    assert c.segment == 3 and c.pid.gains == PIDGains(2.0, 0.98, 0.32)  # sorted by low
    c.set_target_rpm(19.0)
    assert c.pid.gains == PIDGains(1.40, 0.97, 0.12)


def test_bumpless_manual_to_auto_and_update_requires_target():
    c = GranularController(DEFAULT_GAINS)
    with pytest.raises(ValueError, match="target_rpm"):
        c.update(0.0, 0.1)
    c.set_target_rpm(35.0)
    c.bumpless_start(3.5, measured_rpm=34.0)
    u = c.update(34.0, 0.1)
    assert u == pytest.approx(3.5 + DEFAULT_GAINS.ki_per_s * 1.0 * 0.1)


def test_simulate_rejects_bad_horizon():
    with pytest.raises(ValueError, match="horizon_s"):
        simulate_granular(GranularController(), 35, horizon_s=-1)
    with pytest.raises(ValueError, match="sample_time_s"):
        simulate_granular(GranularController(), 35, sample_time_s=0)


def test_edge_triggered_update_holds_between_edges_and_restarts_its_timer():
    """Phase 1's event-based law: the PID runs on a fresh edge only (or overdue), over the
    time since its last update; a reset starts the timer again, so a new run's first
    update integrates one cycle, not the pause since the previous run."""
    from control.granular import EdgeTriggeredUpdate
    from control.pid import PIDGains

    ctl = GranularController(PIDGains(0.0, 1.0, 0.0), feedforward=False)
    ctl.set_target_rpm(35.0)
    edges = EdgeTriggeredUpdate()
    first = edges.step(ctl, 30.0, pulses=0, dt_s=0.1, target_changed=True)
    assert first == pytest.approx(5.0 * 0.1)  # ki * e * dt of one cycle
    held = edges.step(ctl, 30.0, pulses=0, dt_s=0.1, target_changed=False)
    assert held == first  # no new edge: output held, time accumulates
    edges.step(ctl, 30.0, pulses=1, dt_s=0.1, target_changed=False)
    assert ctl.pid.last_terms.i == pytest.approx(0.5 + 5.0 * 0.2)  # 0.2 s since update
    for _ in range(30):  # a long pause with the timer running
        edges.step(ctl, 30.0, pulses=1, dt_s=0.1, target_changed=False)
    ctl.reset()
    edges.reset()
    again = edges.step(ctl, 30.0, pulses=1, dt_s=0.1, target_changed=False)
    assert again == pytest.approx(0.5)
