"""Hall health (app.engine.safety): shaft pulses with the motor off beyond the spin-down."""

from __future__ import annotations

from types import SimpleNamespace

from app.engine import safety


class Alarms:
    def __init__(self) -> None:
        self.raised: list[tuple[str, str]] = []

    def raise_alarm(self, code: str, message: str, time_s: float, **_: object) -> None:
        self.raised.append((code, message))


def engine(pulses: int, now: float, driving: bool = False, voltage: float = 0.0):
    return SimpleNamespace(rig=SimpleNamespace(state=SimpleNamespace(
        shaft_pulses=pulses, voltage_v=voltage)), now_s=now, driving=driving,
        alarms=Alarms(), _off_since=None, _off_pulses0=0)


def test_pulses_after_the_spin_down_are_a_sensor_fault_coasting_is_not():
    e = engine(100, 0.0)
    for t, pulses in ((0.0, 100), (2.0, 130), (4.9, 140)):  # coasting: edges allowed
        e.now_s, e.rig.state.shaft_pulses = t, pulses
        safety._hall_while_off(e, e.rig)
    assert e.alarms.raised == []
    e.now_s, e.rig.state.shaft_pulses = 8.0, 141  # one edge: a shaft settling
    safety._hall_while_off(e, e.rig)
    assert e.alarms.raised == []
    e.now_s, e.rig.state.shaft_pulses = 9.0, 143
    safety._hall_while_off(e, e.rig)
    assert [c for c, _ in e.alarms.raised] == ["SENSOR_FAULT"]
    assert "motor off" in e.alarms.raised[0][1]


def test_driving_resets_the_watch():
    e = engine(0, 0.0)
    safety._hall_while_off(e, e.rig)
    e.driving, e.rig.state.voltage_v = True, 3.0
    e.now_s, e.rig.state.shaft_pulses = 20.0, 500
    safety._hall_while_off(e, e.rig)
    assert e._off_since is None and e.alarms.raised == []
