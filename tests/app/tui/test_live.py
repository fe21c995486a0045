"""Pilot tests against a real engine on the simulated bench (``fertibench engine`` =
``EngineService`` in a child process, stepped clock), through EngineLink and the socket."""

from __future__ import annotations

from app.engine.ipc import IpcClient
from app.tui.app import FertibenchApp
from app.tui.dialogs import ConfirmScreen, QuitScreen
from app.tui.link import EngineLink
from app.tui.screens.auto import AutoScreen
from app.tui.screens.manual import ManualScreen
from app.tui.screens.monitoring import MonitoringScreen
from app.tui.screens.parameters import ParametersScreen
from app.tui.widgets import AlarmTable, short_run_id
from tests.app.tui.conftest import screen_is, wait_for
from tests.app.tui.fakes import flat_text, screen_text

SIZE = (80, 24)


def engine_status(svc) -> dict:
    with IpcClient(svc.socket_path) as client:
        return client.call("status")


def engine_params(svc) -> dict:
    with IpcClient(svc.socket_path) as client:
        return client.call("get_params")


async def connected(pilot, app) -> None:
    await wait_for(pilot, lambda: app.state.connected and app.state.params and
                   app.state.telemetry, what="first telemetry")


async def start_preset_100(pilot, app) -> None:
    """F2, key 3, confirm leaving stop; until the engine reports manual."""
    await pilot.press("f2")
    await pilot.pause()
    await pilot.press("3")
    await screen_is(pilot, app, ConfirmScreen, what="confirm")
    await pilot.press("y")
    await wait_for(pilot, lambda: app.state.telemetry.get("mode") == "manual" and
                   app.state.telemetry.get("target_rate_kg_h") == 100.0,
                   what=lambda: f"manual; alarms {list(app.state.alarms.values())}")


async def test_live_pages_and_manual_100_kg_h_approaches_the_target(start_engine):
    svc = start_engine()
    app = FertibenchApp(EngineLink(svc.socket_path))
    async with app.run_test(size=SIZE) as pilot:
        await connected(pilot, app)
        for key, page in (("f2", ManualScreen), ("f3", ParametersScreen),
                          ("f4", MonitoringScreen), ("f1", AutoScreen)):
            await pilot.press(key)
            await pilot.pause()
            assert isinstance(app.screen, page), key
            assert "granular sim" in screen_text(app) and "STOP" in screen_text(app)
        await start_preset_100(pilot, app)
        t = app.state.telemetry
        assert t["target_rate_kg_h"] == 100.0
        assert t["target_flow_g_min"] == 100.0 * 1000 / 60 / 2
        await pilot.press("f4")

        def close() -> bool:
            t = app.state.telemetry
            return abs(t["flow_g_min"] - t["target_flow_g_min"]) < 0.03 * t["target_flow_g_min"]

        await wait_for(pilot, close, timeout_s=30,
                       what=lambda: f"actual flow near the target: {app.state.telemetry}")
        assert len(app.state.history) > 5  # the trend plot has data
        text = screen_text(app)
        assert "MANUAL" in text and "Actual flow" in text and "ctl you" in text
        await pilot.press("f10")
        await wait_for(pilot, lambda: engine_status(svc)["mode"] == "stop", what="stop")


async def test_live_unreachable_preset_is_refused_with_the_message(start_engine):
    svc = start_engine()
    app = FertibenchApp(EngineLink(svc.socket_path))
    async with app.run_test(size=SIZE) as pilot:
        await connected(pilot, app)
        await pilot.press("f2")
        await wait_for(pilot, lambda: (app.screen.checks.get("check-preset-200") or {}).get(
            "reason"), what="check of the 200 kg/h preset")
        assert "64.7 r/min" in app.screen.checks["check-preset-200"]["reason"]
        await pilot.press("1")
        await wait_for(pilot, lambda: bool(app.state.refusals), what="refusal")
        text = flat_text(app)
        assert "refused preset 200 kg/h" in text and "needs 64.7 r/min" in text
        assert "> 58.2 r/min" in text
        assert not isinstance(app.screen, ConfirmScreen)
        assert engine_status(svc)["mode"] == "stop"


async def test_live_parameter_is_validated_then_applied_with_the_engines_reply(start_engine):
    svc = start_engine()
    app = FertibenchApp(EngineLink(svc.socket_path))
    async with app.run_test(size=SIZE) as pilot:
        await connected(pilot, app)
        await pilot.press("f3")
        field = app.screen.query_one("#f-machine-gate_mm")
        await wait_for(pilot, lambda: field.value == "10", what="engine values")
        field.focus()
        await pilot.press("ctrl+a", "ctrl+k", *"200")

        def error() -> str:
            return str(app.screen.query_one("#f-machine-gate_mm-error").render())

        # the check of the whole value (under load one pause may show the check of '')
        await wait_for(pilot, lambda: "got 200" in error(), what="check of 200")
        assert "machine.gate_mm must be within [1, 100] mm, got 200" in error()
        await pilot.press("ctrl+a", "ctrl+k", *"12")
        await wait_for(pilot, lambda: not app.screen.query_one(
            "#f-machine-gate_mm-error").display, what="12 accepted")
        await pilot.press("ctrl+s")
        await screen_is(pilot, app, ConfirmScreen, what="diff")
        assert "machine.gate_mm: 10 → 12 mm" in screen_text(app)
        assert engine_params(svc)["machine"]["gate_mm"] == 10.0  # not before confirming
        await pilot.press("y")
        await wait_for(pilot, lambda: "engine applied" in str(
            app.screen.query_one("#param-result").render()), what="engine reply")
        assert "machine.gate_mm 10 → 12" in str(app.screen.query_one("#param-result").render())
        assert engine_params(svc)["machine"]["gate_mm"] == 12.0
        await wait_for(pilot, lambda: app.state.param("machine", "gate_mm") == 12.0,
                       what="params re-read")


async def test_live_f10_stops_from_every_page_while_an_input_has_focus(start_engine):
    svc = start_engine()
    app = FertibenchApp(EngineLink(svc.socket_path))
    async with app.run_test(size=SIZE) as pilot:
        await connected(pilot, app)
        for page, focus in (("f1", "#fixed-speed"), ("f2", "#free-0"),
                            ("f3", "#f-machine-gate_mm"), ("f4", "#alarm-table")):
            assert await app.command("set_mode", control=True, mode="manual",
                                     rate_kg_h=100.0), app.last_error
            await wait_for(pilot, lambda: app.state.telemetry.get("mode") == "manual",
                           what=lambda: f"manual; alarms {list(app.state.alarms.values())}")
            await pilot.press(page)
            await pilot.pause()
            app.screen.query_one(focus).focus()
            await pilot.pause()
            assert app.focused is not None and app.focused.id == focus[1:]
            await pilot.press("f10")
            await wait_for(pilot, lambda: engine_status(svc)["mode"] == "stop",
                           what=f"STOP from {page}")
            assert not isinstance(app.screen, ConfirmScreen)


async def test_live_comms_outage_alarm_is_listed_and_acknowledged(start_engine):
    svc = start_engine()
    app = FertibenchApp(EngineLink(svc.socket_path, timeout_s=15.0))
    async with app.run_test(size=SIZE) as pilot:
        await connected(pilot, app)
        await start_preset_100(pilot, app)
        await pilot.press("f4")
        # A cut cable for 3 s: the PLC's watchdog zeroes the DA at 250 ms, COMMS_LOST
        # after 3 failed cycles (~0.4 s), and the alarm is told before the safe write.
        assert await app.command("sim_faults", control=True, outage_s=3.0) is not None

        def comms_lost():
            return next((a for a in app.state.alarms.values() if a.code == "COMMS_LOST"), None)

        await wait_for(pilot, lambda: comms_lost() is not None, timeout_s=20,
                       what="COMMS_LOST alarm")
        await wait_for(pilot, lambda: app.state.telemetry.get("mode") == "stop",
                       what="safe state")
        table = app.screen.query_one(AlarmTable)
        await wait_for(pilot, lambda: table.row_count >= 1, what="alarm row")
        # The status bar follows the telemetry, which comes after the alarm event.
        await wait_for(pilot, lambda: all(w in screen_text(app) for w in
                                          ("COMMS_LOST", "NEW", "ALARMS")),
                       what="alarm on screen")
        table.focus()
        table.move_cursor(row=table.get_row_index(comms_lost().key))
        await pilot.press("a")
        await wait_for(pilot, lambda: comms_lost().acknowledged, timeout_s=15,
                       what="acknowledged")
        engine_alarm = next(a for a in engine_status(svc)["alarms"]
                            if a["code"] == "COMMS_LOST")
        assert engine_alarm["acknowledged"]


async def test_live_detach_leaves_the_run_and_reattach_shows_the_same_state(start_engine):
    svc = start_engine()
    app = FertibenchApp(EngineLink(svc.socket_path))
    async with app.run_test(size=SIZE) as pilot:
        await connected(pilot, app)
        await start_preset_100(pilot, app)
        run_id = app.state.telemetry["run_id"]
        await pilot.press("ctrl+q")
        await screen_is(pilot, app, QuitScreen, what="quit dialog")
        assert "Leave running" in screen_text(app)
        await pilot.press("l")
        await pilot.pause()
    status = engine_status(svc)
    assert status["mode"] == "manual" and status["run_id"] == run_id

    again = FertibenchApp(EngineLink(svc.socket_path))
    async with again.run_test(size=SIZE) as pilot:
        await connected(pilot, again)
        await wait_for(pilot, lambda: f"run {short_run_id(run_id)}" in screen_text(again),
                       what=lambda: f"run id {run_id}: {screen_text(again)}")
        await pilot.press("f4")
        await pilot.pause()
        assert f"run {run_id}" in screen_text(again)
        assert "MANUAL" in screen_text(again)
        assert again.state.telemetry["target_rate_kg_h"] == 100.0
        await pilot.press("f10")  # control was released with the first TUI: STOP takes it
        await wait_for(pilot, lambda: engine_status(svc)["mode"] == "stop", what="stop")


async def test_live_link_shows_a_lost_engine_and_reconnects(start_engine):
    svc = start_engine()
    app = FertibenchApp(EngineLink(svc.socket_path))
    async with app.run_test(size=SIZE) as pilot:
        await connected(pilot, app)
        svc.stop()
        await wait_for(pilot, lambda: not app.state.connected, what="lost")
        await wait_for(pilot, lambda: "LOST" in screen_text(app), what="LOST shown")
        assert any(a.code == "ENGINE_LINK" for a in app.state.alarms.values())
        start_engine()
        await wait_for(pilot, lambda: app.state.connected, timeout_s=15, what="reconnect")
        await wait_for(pilot, lambda: "eng ok" in screen_text(app), what="ok shown")
        assert app.state.telemetry.get("mode") == "stop"


async def test_live_liquid_rig_manual_flow_and_its_pages(start_engine):
    svc = start_engine('[bench]\nrig = "liquid"\n')
    app = FertibenchApp(EngineLink(svc.socket_path))
    async with app.run_test(size=SIZE) as pilot:
        await connected(pilot, app)
        await pilot.press("f2")
        await wait_for(pilot, lambda: "Free flow [m³/h]" in screen_text(app), what="liquid")
        app.screen.query_one("#free-0").focus()
        await pilot.press(*"0.6", "enter")
        await screen_is(pilot, app, ConfirmScreen, what="confirm")
        await pilot.press("y")
        await wait_for(pilot, lambda: app.state.telemetry.get("target_flow_m3_h") == 0.6,
                       what="manual flow")
        assert not app.state.refusals
        await pilot.press("f4")
        await pilot.pause()
        assert "m³/h" in screen_text(app) and "VFD frequency" in screen_text(app)
        await pilot.press("f3")
        await pilot.pause()
        assert "Hz/(m³/h)" in screen_text(app)  # gain units of the liquid loop
        await pilot.press("f10")
        await wait_for(pilot, lambda: engine_status(svc)["mode"] == "stop", what="stop")
