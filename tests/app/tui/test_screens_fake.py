"""Pilot tests of every page against the fake link (frozen telemetry, canned replies):
keys, confirmations, refusals, validation and what is sent to the engine."""

from __future__ import annotations

from app.commands.tune import toml_with_header
from app.tui.app import FertibenchApp
from app.tui.dialogs import ConfirmScreen, QuitScreen, SegmentEditScreen
from app.tui.link import EngineConnectionLost, EngineConnectionRestored
from app.tui.screens.auto import AutoScreen
from app.tui.screens.manual import ManualScreen
from app.tui.screens.monitoring import MonitoringScreen
from app.tui.screens.parameters import ParametersScreen
from app.tui.widgets import AlarmTable
from tests.app.tui.conftest import screen_is, wait_for
from tests.app.tui.fakes import CLIENT_ID, FakeLink, flat_text, screen_text

SIZE = (80, 24)


async def test_f_keys_switch_pages_like_plc_tabs(fake_link):
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        assert isinstance(app.screen, AutoScreen)
        for key, page in (("f2", ManualScreen), ("f3", ParametersScreen),
                          ("f4", MonitoringScreen), ("f1", AutoScreen)):
            await pilot.press(key)
            await pilot.pause()
            assert isinstance(app.screen, page), key
            text = screen_text(app)
            assert "MANUAL" in text and "run 12" in text and "ALARMS 1" in text
            assert "F10 STOP" in text and "^q Quit" in text


async def test_unreachable_preset_is_refused_with_the_engines_reason(fake_link):
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f2")
        await wait_for(pilot, lambda: "check-preset-200" in app.screen.checks, what="checks")
        await pilot.press("1")
        await wait_for(pilot, lambda: bool(app.state.refusals), what="refusal")
        assert not fake_link.sent("set_mode")
        text = flat_text(app)
        assert "needs 64.7 r/min (5.41 V) > 58.2 r/min" in text
        assert "refused preset 200 kg/h" in text
        assert "64.7 r/min" in app.state.refusals[-1]
        # what the operator tried is not a condition of the bench: no alarm row for it
        assert not any(a.source == "ui" for a in app.state.alarms.values())


async def test_leaving_stop_asks_and_sends_the_preset_after_taking_control():
    link = FakeLink(mode="stop")
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f2")
        await pilot.pause()
        await pilot.press("3")
        await screen_is(pilot, app, ConfirmScreen, what="confirm")
        assert "Start manual preset 100 kg/h?" in screen_text(app)
        await pilot.press("y")
        await wait_for(pilot, lambda: link.sent("set_mode"), what="set_mode")
        assert link.sent("set_mode") == [{"mode": "manual", "preset_kg_h": 100}]
        assert link.sent("take_control") == [{"force": False}]
        assert app.state.have_control


async def test_cancelled_start_sends_nothing():
    link = FakeLink(mode="stop")
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f2")
        await pilot.pause()
        await pilot.press("4")
        await screen_is(pilot, app, ConfirmScreen, what="confirm")
        await pilot.press("n")
        await pilot.pause()
        assert not link.sent("set_mode")


async def test_control_held_by_another_client_is_shown_and_taken_over_on_request():
    link = FakeLink(controller=9)
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(pilot, lambda: app.state.controller == 9, what="session")
        assert "ctl client 9" in screen_text(app)
        await pilot.press("s")  # start auto: already running, so no stop-confirmation
        await screen_is(pilot, app, ConfirmScreen, what="take over")
        assert "Control is held by client 9" in screen_text(app)
        await pilot.press("y")
        await wait_for(pilot, lambda: link.sent("set_mode"), what="set_mode")
        assert {"force": True} in link.sent("take_control")
        assert "ctl you" in screen_text(app)


async def test_f10_stops_from_every_page_even_with_an_input_focused(fake_link):
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        for page, focus in (("f1", "#fixed-speed"), ("f2", "#free-0"),
                            ("f3", "#f-machine-gate_mm"), ("f4", None)):
            await pilot.press(page)
            await pilot.pause()
            if focus:
                app.screen.query_one(focus).focus()
                await pilot.pause()
                assert app.focused is not None and app.focused.id == focus[1:]
            before = len(fake_link.sent("set_mode"))
            await pilot.press("f10")
            await wait_for(pilot, lambda b=before: len(fake_link.sent("set_mode")) > b,
                           what=f"STOP on {page}")
            assert fake_link.sent("set_mode")[-1] == {"mode": "stop"}
            assert not isinstance(app.screen, ConfirmScreen)  # STOP never asks
        assert fake_link.sent("take_control")[0] == {"force": True}


async def test_invalid_parameter_shows_the_fields_message_and_apply_refuses(fake_link):
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f3")
        await wait_for(pilot, lambda: app.screen.query_one("#f-machine-gate_mm").value == "10",
                       what="params")
        app.screen.query_one("#f-machine-gate_mm").focus()
        await pilot.press("ctrl+a", "ctrl+k", *"200")
        await pilot.pause()
        error = app.screen.query_one("#f-machine-gate_mm-error")
        assert error.display
        assert "machine.gate_mm must be within [1, 100] mm, got 200" in str(error.render())
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: app.state.alarms, what="refusal")
        assert not fake_link.sent("set_params")
        assert not isinstance(app.screen, ConfirmScreen)
        assert "fix first" in str(app.screen.query_one("#param-result").render())


async def test_apply_shows_the_diff_then_sends_set_params_and_the_reply(fake_link):
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f3")
        await wait_for(pilot, lambda: app.screen.query_one("#f-machine-gate_mm").value == "10",
                       what="params")
        app.screen.query_one("#f-machine-gate_mm").focus()
        await pilot.press("ctrl+a", "ctrl+k", *"12")
        app.screen.query_one("#f-controller-kp").value = "0.4"
        await pilot.pause()
        assert "2 change(s) pending" in str(app.screen.query_one("#pending-summary").render())
        await pilot.press("ctrl+s")
        await screen_is(pilot, app, ConfirmScreen, what="confirm")
        text = screen_text(app)
        assert "machine.gate_mm: 10 → 12 mm" in text
        kp = fake_link.params["controller"]["kp"]
        assert f"controller.kp: {kp:g} → 0.4 V/(r/min)" in text
        assert not fake_link.sent("set_params")  # nothing before confirming
        await pilot.press("y")
        await wait_for(pilot, lambda: fake_link.sent("set_params"), what="set_params")
        assert fake_link.sent("set_params") == [{"machine": {"gate_mm": 12.0},
                                                 "controller": {"kp": 0.4}}]
        await wait_for(pilot, lambda: "engine applied" in str(
            app.screen.query_one("#param-result").render()), what="reply")
        result = str(app.screen.query_one("#param-result").render())
        assert "machine.gate_mm 10 → 12" in result


async def test_schedule_loaded_from_a_tune_file_is_sent_on_apply(fake_link, tmp_path):
    schedule = {"key": "voltage_v", "segments": [
        {"low": 1.5, "high": 3.0, "kp": 0.5, "ki_per_s": 0.3, "kd_s": 0.0,
         "reference_rpm": 11.0},
        {"low": 3.0, "high": 5.0, "kp": 0.45, "ki_per_s": 0.25, "kd_s": 0.01,
         "reference_rpm": 43.0}]}
    path = tmp_path / "sched.toml"
    path.write_text(toml_with_header(schedule, "fertibench tune --method segmented"))
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f3")
        await pilot.pause()
        await pilot.press("ctrl+o")
        await pilot.pause()
        app.screen.query_one("#prompt").value = str(path)
        await pilot.press("enter")
        await pilot.pause()
        assert "loaded 2 segments" in screen_text(app) or app.screen.query_one(
            "#schedule").dirty
        await pilot.press("ctrl+s")
        await screen_is(pilot, app, ConfirmScreen, what="confirm")
        assert "schedule segment 1: [1.5, 3] V: kp 0.5" in screen_text(app)
        await pilot.press("y")
        await wait_for(pilot, lambda: fake_link.sent("set_params"), what="set_params")
        assert fake_link.sent("set_params")[0]["schedule"] == schedule


async def test_bad_schedule_file_is_reported_not_loaded(fake_link, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('key = "voltage_v"\n[[segments]]\nlow = 3.0\nhigh = 2.0\nkp = 1.0\n')
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f3")
        await pilot.pause()
        await pilot.press("ctrl+o")
        await pilot.pause()
        app.screen.query_one("#prompt").value = str(path)
        await pilot.press("enter")
        await pilot.pause()
        status = str(app.screen.query_one("#schedule-status").render())
        assert "segment low must be < high" in status
        assert not app.screen.query_one("#schedule").dirty


async def test_alarm_acknowledge_from_the_monitoring_page(fake_link):
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f4")
        await wait_for(pilot, lambda: app.screen.query_one(AlarmTable).row_count == 1,
                       what="alarm row")
        assert "OFF_RATE" in screen_text(app) and "NEW" in screen_text(app)
        app.screen.query_one(AlarmTable).focus()
        await pilot.press("a")
        await wait_for(pilot, lambda: fake_link.sent("ack_alarm"), what="ack")
        assert fake_link.sent("ack_alarm") == [{"id": 5}]
        await pilot.pause()
        assert app.state.alarms["engine:5"].acknowledged


async def test_alarm_event_and_lost_connection_are_shown_in_text(fake_link):
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f4")
        await pilot.pause()
        fake_link.event("alarm", {"id": 6, "code": "COMMS_LOST", "severity": "stop",
                                  "message": "no device answer for 3 cycles", "time_s": 120.0,
                                  "acknowledged": False})
        await pilot.pause()
        assert "COMMS_LOST" in screen_text(app)
        app.post_message(EngineConnectionLost("connection lost: reset", 0, 0.25))
        await pilot.pause()
        text = screen_text(app)
        assert "eng LOST" in text and "ENGINE_LINK" in text
        app.post_message(EngineConnectionLost("no engine", 3, 1.0))
        await pilot.pause()
        assert "LOST, retry 3 in 1 s" in screen_text(app)
        app.post_message(EngineConnectionRestored("fake.sock", False))
        await pilot.pause()
        assert "eng ok" in screen_text(app)


async def test_quit_during_a_run_asks_stop_or_leave(fake_link):
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("ctrl+q")
        await screen_is(pilot, app, QuitScreen, what="quit dialog")
        await pilot.press("c")
        await pilot.pause()
        assert app.is_running and not isinstance(app.screen, QuitScreen)
        await pilot.press("ctrl+q")
        await screen_is(pilot, app, QuitScreen, what="quit dialog")
        await pilot.press("s")
        await wait_for(pilot, lambda: fake_link.sent("set_mode"), what="stop")
    assert fake_link.sent("set_mode") == [{"mode": "stop"}]
    assert not fake_link.connected  # the link was stopped with the app


async def test_quit_in_stop_closes_without_asking():
    link = FakeLink(mode="stop")
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("ctrl+q")
        await pilot.pause()
    assert not link.sent("set_mode") and app.return_code == 0


async def test_command_palette_lists_and_runs_the_actions(fake_link):
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        await pilot.press("ctrl+p")
        await pilot.pause()
        await pilot.press(*"STOP the")
        await wait_for(pilot, lambda: "STOP the bench (F10)" in screen_text(app),
                       what="palette hit")
        await pilot.press("enter")
        await wait_for(pilot, lambda: fake_link.sent("set_mode"), what="stop")
        assert fake_link.sent("set_mode") == [{"mode": "stop"}]


async def test_manual_free_rate_is_checked_as_typed(fake_link):
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f2")
        await pilot.pause()
        app.screen.query_one("#free-0").focus()
        await pilot.press(*"120")
        # the check of the whole value (under load, the check of "1" may come back first)
        await wait_for(pilot, lambda: {"kind": "rate_kg_h", "value": 120.0}
                       in fake_link.sent("check_target")
                       and "check-free-0" in app.screen.checks, what="check of 120")
        assert app.screen.checks["check-free-0"]["reachable"]
        await pilot.press("enter")
        await wait_for(pilot, lambda: fake_link.sent("set_mode"), what="set_mode")
        assert fake_link.sent("set_mode") == [{"mode": "manual", "rate_kg_h": 120.0}]
        assert fake_link.sent("take_control")
        assert CLIENT_ID == app.state.client_id


async def test_schedule_row_is_edited_in_a_dialog_and_checked(fake_link):
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f3")
        await pilot.pause()
        table = app.screen.query_one("#schedule-table")
        await wait_for(pilot, lambda: table.row_count == 4, what="schedule rows")
        table.focus()
        await pilot.press("enter")
        await screen_is(pilot, app, SegmentEditScreen, what="editor")
        assert "Kp [V/(r/min)]" in screen_text(app)
        app.screen.query_one("#seg-kp").value = "0.7"
        app.screen.query_one("#seg-high").value = "1.0"  # below low: refused in the dialog
        await pilot.press("enter")
        await pilot.pause()
        assert "segment low must be < high" in str(app.screen.query_one("#seg-error").render())
        app.screen.query_one("#seg-high").value = "2"
        app.screen.query_one("#seg-kp").focus()
        await pilot.press("enter")
        await screen_is(pilot, app, ParametersScreen, what="closed")
        editor = app.screen.query_one("#schedule")
        assert editor.dirty and editor.pending["segments"][0]["kp"] == 0.7
        assert "edited" in screen_text(app) or editor.dirty
        await pilot.press("ctrl+s")
        await screen_is(pilot, app, ConfirmScreen, what="confirm")
        assert "schedule segment 1: [1.5, 2] V: kp 0.7" in screen_text(app)


async def test_schedule_versions_show_the_diff_and_activate_after_confirmation(fake_link):
    from app.tui.screens.schedule_versions import VersionPickScreen

    fake_link.schedule_listing = {"live": None, "kind": "predictive", "versions": [
        {"version": 7, "created_at": "2026-12-15T21:00:00.000+00:00", "active": False,
         "note": "tune --method robust --seed 2",
         "diff": [{"segment": "4-5 V", "field": "kp", "old": 0.292, "new": 0.2115}]}]}
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f3")
        await wait_for(pilot, lambda: app.screen.query_one("#f-machine-gate_mm").value == "10",
                       what="params")
        await pilot.press("ctrl+v")
        await screen_is(pilot, app, VersionPickScreen, what="list")
        assert "v7" in screen_text(app) and "tune --method robust --seed 2" in screen_text(app)
        await pilot.press("enter")
        await screen_is(pilot, app, ConfirmScreen, what="confirm")
        assert "4-5 V kp 0.292 -> 0.2115" in screen_text(app)
        assert not fake_link.sent("schedule_activate")  # nothing before confirming
        await pilot.press("y")
        await wait_for(pilot, lambda: fake_link.sent("schedule_activate"), what="activate")
        assert fake_link.sent("schedule_activate") == [{"version": 7}]
        await wait_for(pilot, lambda: "version 7 is live" in str(
            app.screen.query_one("#param-result").render()), what="reply")


async def test_constant_voltage_hint_and_check_follow_the_calibration(fake_link):
    """The field allows what the engine does: [0, calibration.max_voltage_v] (5 V here),
    not the D/A's 10 V; 7 V is refused as typed and never sent."""
    from textual.widgets import Input

    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f2")
        field = app.screen.query_one("#free-1", Input)
        await wait_for(pilot, lambda: field.placeholder == "0-5 V", what="the 0-5 V hint")
        field.focus()
        await pilot.press("7")
        await pilot.pause(0.4)  # the 0.3 s debounce
        assert "constant voltage must be a number within [0, 5] V" in flat_text(app)
        await pilot.press("enter")
        await pilot.pause()
        assert not fake_link.sent("set_mode")
        assert {"kind": "voltage_v", "value": 7.0} not in fake_link.sent("check_target")


async def test_pages_open_with_a_known_focus_and_minus_never_types(fake_link):
    """Issue 12, item 5: no stale focus from earlier; F5 starts at the procedure
    selector; on F1 '-' is Rate -, even with the speed field focused."""
    from textual.widgets import Input as TextInput

    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f3")
        await pilot.pause()
        field = next(iter(app.screen.query(TextInput)))
        field.focus()
        await pilot.pause()
        assert app.focused is field
        await pilot.press("f1")
        await pilot.pause()
        await pilot.press("f3")
        await pilot.pause()
        assert not isinstance(app.focused, TextInput)  # not left in "Motor count"
        await pilot.press("f5")
        await pilot.pause()
        assert app.focused is not None and app.focused.id == "proc-name"
        await pilot.press("f1")
        await pilot.pause()
        speed = app.screen.query_one("#fixed-speed", TextInput)
        speed.focus()
        before = speed.value
        await pilot.press("minus")
        await pilot.pause()
        assert speed.value == before  # the key bumped the rate instead of typing


async def test_stale_run_text_goes_with_the_run():
    """Issue 12, item 3 (found walking it): after F10, F2 no longer says "running
    preset 100 kg/h", and F1 shows no "speed used" outside auto."""
    link = FakeLink(mode="stop")
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f2")
        await pilot.pause()
        await pilot.press("3")
        await screen_is(pilot, app, ConfirmScreen, what="confirm")
        await pilot.press("y")
        await wait_for(pilot, lambda: "running preset 100 kg/h" in flat_text(app),
                       what="running")
        await pilot.press("f10")
        await wait_for(pilot, lambda: link.sent("set_mode")[-1] == {"mode": "stop"},
                       what="stop sent")
        app.refresh_screen()
        await wait_for(pilot, lambda: "stopped (was preset 100 kg/h)" in flat_text(app),
                       what=lambda: flat_text(app))
        await pilot.press("f1")
        await pilot.pause()
        assert "Speed used V — (auto off)" in flat_text(app)


async def test_toasts_do_not_cover_a_dialog(fake_link):
    """Issue 12, item 8: over a dialog only errors toast (a warning covered the weigh
    form's expected mass); on a page warnings do."""
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.pause()
        app.clear_notifications()
        app.push_screen(ConfirmScreen("Start?"))
        await pilot.pause()
        app.notify("speed not steady", severity="warning")
        app.notify("point stored")
        await pilot.pause()
        assert len(app._notifications) == 0
        app.notify("COMMS_LOST: no device answer", severity="error")
        await pilot.pause()
        assert len(app._notifications) == 1
        await pilot.press("n")
        await pilot.pause()
        app.notify("speed not steady", severity="warning")
        await pilot.pause()
        assert len(app._notifications) == 2


async def test_a_toast_asked_for_while_the_hmi_closes_is_dropped():
    """An engine event (a run's end) can arrive after the last screen is gone (CI saw the
    run-end toast raise ScreenStackError in a live test): the toast is dropped."""
    app = FertibenchApp(FakeLink(mode="stop"))
    async with app.run_test(size=(80, 24)):
        pass
    assert not app.screen_stack
    app.notify("run R-1 ended: completed")  # no ScreenStackError
