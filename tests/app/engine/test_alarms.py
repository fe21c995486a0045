"""Alarms of a run that ended (issue 12, item 10): its warnings close with it, its
stop-class alarms stay open (they latch the safe state until acknowledged)."""

from __future__ import annotations

from app.engine.alarms import AlarmManager
from app.engine.store import Store
from control.text import Msg


def manager(tmp_path):
    store = Store(tmp_path / "s.sqlite")
    for run_id, kind in (("manual-1", "manual"), ("manual-2", "manual"),
                         ("session-1", "session")):
        store.create_run(run_id, kind, rig="granular", config_hash="0123abcd")
    run = {"id": "manual-1"}
    events: list[tuple[str, dict]] = []
    alarms = AlarmManager(store, lambda: run["id"], lambda n, d: events.append((n, d)))
    return store, run, alarms, events


def test_the_warnings_of_an_ended_run_close_and_its_stops_stay_open(tmp_path):
    store, run, alarms, events = manager(tmp_path)
    try:
        off = alarms.raise_alarm("OFF_RATE", Msg("actual 12 % below target for 5 s"), 3.0)
        stall = alarms.raise_alarm("STALL", Msg("no shaft edge for 2 s"), 4.0)
        run["id"] = "session-1"
        idle = alarms.raise_alarm("SENSOR_FAULT", Msg("wheel 1 counter jumped"), 5.0)
        assert alarms.close_run("manual-1") == [off.id]
        assert [a.code for a in alarms.unacknowledged] == ["STALL", "SENSOR_FAULT"]
        assert [a.code for a in alarms.latched] == ["STALL"] and stall is not None
        assert ("alarm_acknowledged", {"id": off.id, "by": "run ended"}) in events
        stored = {a.id: a.acknowledged for a in store.alarms()}
        assert stored == {off.id: True, stall.id: False, idle.id: False}
    finally:
        store.close()


def test_a_closed_warning_can_be_raised_again_in_the_next_run(tmp_path):
    store, run, alarms, _ = manager(tmp_path)
    try:
        alarms.raise_alarm("OFF_RATE", Msg("low"), 1.0)
        alarms.close_run("manual-1")
        run["id"] = "manual-2"
        again = alarms.raise_alarm("OFF_RATE", Msg("low again"), 9.0)
        assert again is not None and again.run_id == "manual-2"
    finally:
        store.close()


def test_an_acknowledged_warning_stays_quiet_while_its_condition_lasts(tmp_path):
    """Found walking the TUI: acknowledging TARGET_LIMITED brought a new one at once."""
    store, _, alarms, _ = manager(tmp_path)
    try:
        first = alarms.raise_alarm("TARGET_LIMITED", Msg("held at the limit"), 10.0)
        alarms.acknowledge(first.id)
        for t in (10.1, 10.2, 13.0, 17.9):  # the check asks every cycle it holds
            assert alarms.raise_alarm("TARGET_LIMITED", Msg("held at the limit"), t) is None
        # gone for more than EPISODE_GAP_S, then back: a new episode, a new alarm
        again = alarms.raise_alarm("TARGET_LIMITED", Msg("held at the limit"), 30.0)
        assert again is not None and again.id != first.id
    finally:
        store.close()
