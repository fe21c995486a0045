"""Commissioning from the F5 page against a real engine (issue 13): select it, start it,
answer every step's dialog by keys as a technician would (Done, the proposed voltmeter
reading), read the verdict; the status bar then says ``commissioned``."""

from __future__ import annotations

from textual.widgets import Input, Select

from app.tui.app import FertibenchApp
from app.tui.dialogs import ConfirmScreen, PeopleScreen
from app.tui.link import EngineLink
from app.tui.procedures.dialogs import ReadingScreen
from app.tui.procedures.model import OPTION_FIELDS
from app.tui.procedures.screen import ProceduresScreen, field_id
from app.tui.widgets import status_text
from tests.app.tui.conftest import screen_is, wait_for

SIZE = (80, 24)


async def test_live_commissioning_from_the_procedures_page(start_engine):
    svc = start_engine()
    app = FertibenchApp(EngineLink(svc.socket_path))
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(pilot, lambda: app.state.connected and app.state.telemetry,
                       timeout_s=20, what="first telemetry")
        await pilot.press("f5")
        await pilot.pause()
        page = app.screen
        assert isinstance(page, ProceduresScreen)
        page.query_one("#proc-name", Select).value = "commission"
        await pilot.pause()
        spec = {s.key: s for s in OPTION_FIELDS["commission"]}["da_points_v"]
        page.query_one(f"#{field_id('commission', spec)}", Input).value = "1, 2.5"
        await pilot.pause()
        await pilot.press("ctrl+s")
        await wait_for(pilot, lambda: isinstance(app.screen, PeopleScreen)
                       and app.screen.is_mounted, what="who")
        assert not app.screen.query("#people-material")  # a commissioning tests no fertilizer
        await pilot.press("enter")
        await screen_is(pilot, app, ConfirmScreen, what="confirm")
        await pilot.press("y")
        await wait_for(pilot, lambda: app.procedures.run_id is not None, timeout_s=20,
                       what="running")
        readings = 0
        for _ in range(40):  # every dialog the steps open, until the verdict
            await wait_for(pilot, lambda: isinstance(app.screen, ConfirmScreen | ReadingScreen)
                           or (app.procedures.result is not None), timeout_s=60,
                           what=lambda: f"a dialog or the end; {app.procedures.info}")
            if app.procedures.result is not None and not isinstance(
                    app.screen, ConfirmScreen | ReadingScreen):
                break
            if isinstance(app.screen, ReadingScreen):
                readings += 1
                await pilot.press("enter")  # the simulated voltmeter's value, proposed
            else:
                await pilot.press("y")
            await pilot.pause()
        result = app.procedures.result
        assert result is not None and result["passed"] is True, result
        assert readings == 2
        await wait_for(pilot, lambda: "commissioned" in status_text(app.state, 120).plain,
                       timeout_s=10, what="the status bar's commissioning state")
