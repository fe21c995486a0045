"""Reattaching after an SSH drop (issue 12, item 2), live: the engine runs as its own
process; a TUI starts a procedure and is killed while it waits for a typed weight; a new
TUI at 80x24 opens on F5 with the weigh form up and the running test's options in the
fields; the weight is typed elsewhere and the test ends while no TUI is attached; the
next TUI shows that test's result, not "no procedure / idle"."""

from __future__ import annotations

from textual.widgets import Input, Select

from app.engine.ipc import IpcClient
from app.tui.app import FertibenchApp
from app.tui.link import EngineLink
from app.tui.procedures.model import OPTION_FIELDS
from app.tui.procedures.screen import ProceduresScreen, field_id
from app.tui.procedures.weigh_form import WeighFormScreen
from tests.app.tui.conftest import screen_is, wait_for
from tests.app.tui.fakes import flat_text
from tests.app.tui.procedure_fakes import WEIGHT_AWAITED, ProcedureFakeLink, procedure_info
from tests.app.tui.test_procedures_live import SIZE, connected, start_short_run

SPECS = {s.key: s for s in OPTION_FIELDS["constant-speed"]}


def field_value(page: ProceduresScreen, key: str) -> str:
    return page.query_one(f"#{field_id('constant-speed', SPECS[key])}", Input).value


async def test_live_reattach_finds_the_weigh_form_the_options_and_the_result(start_engine):
    svc = start_engine()
    first = FertibenchApp(EngineLink(svc.socket_path))
    async with first.run_test(size=SIZE) as pilot:  # the first SSH session
        await connected(pilot, first)
        run_id = await start_short_run(pilot, first, repetitions=1)
        # Mounted and settled before the session drops: leaving while the form's Select
        # is still mounting raised NoMatches('#label') inside Textual at shutdown (seen
        # once with the machine busy).
        await wait_for(pilot, lambda: isinstance(first.screen, WeighFormScreen)
                       and first.screen.is_mounted, timeout_s=60, what="the weigh form")
        await pilot.pause()
    # the session dropped with the form open; the engine goes on (the clock held)

    second = FertibenchApp(EngineLink(svc.socket_path))
    async with second.run_test(size=SIZE) as pilot:
        await connected(pilot, second)
        await wait_for(pilot, lambda: isinstance(second.screen, WeighFormScreen)
                       and second.screen.is_mounted, timeout_s=20,
                       what=lambda: f"weigh form on reattach; {second.screen}")
        await pilot.pause()
        assert second.current_mode == "procedures"
        await pilot.press("escape")  # look at the page behind the form
        await screen_is(pilot, second, ProceduresScreen, what="F5")
        page = second.screen
        assert page.query_one("#proc-name", Select).value == "constant-speed"
        # the running test's options, not the defaults (6 speeds, 3 targets, 3 reps)
        assert field_value(page, "speeds_kmh") == "3"
        assert field_value(page, "targets_g_min") == "719"
        assert field_value(page, "repetitions") == "1"
        assert field_value(page, "catch_s") == "10"
        assert "INPUT NEEDED" in flat_text(second)

    with IpcClient(svc.socket_path) as client:  # weighed while nobody looks
        request = client.call("procedure_status")["procedure"]["awaiting"]
        client.call("take_control")
        client.call("procedure_input", run_id=run_id, kind="weight", data={
            "value": request["expected_g"], "point_key": request["point_key"],
            "repetition": request["repetition"]})
        for _ in range(200):
            if client.call("status")["mode"] == "stop":
                break
            client.poll(0.1)
        status = client.call("status")
    assert status["last_procedure"]["run_id"] == run_id
    # one repetition: no CV, so the verdict is "not passed" (the start form said so)
    assert status["last_procedure"]["passed"] is False

    third = FertibenchApp(EngineLink(svc.socket_path))
    async with third.run_test(size=SIZE) as pilot:
        await connected(pilot, third)
        await pilot.press("f5")
        await wait_for(pilot, lambda: "not passed" in flat_text(third), timeout_s=20,
                       what=lambda: f"the result of the test ended while away; "
                       f"{flat_text(third)}")
        text = flat_text(third)
        assert "no procedure running" not in text
        assert "Last procedure: constant-speed completed, not passed (1/1 points)" in text
        # the fields show that run's options, not the defaults
        page = third.screen
        assert field_value(page, "repetitions") == "1" and field_value(page, "catch_s") == "10"
        await wait_for(pilot, lambda: ("cs:v3:q719", 1) in third.procedures.points,
                       timeout_s=20, what="its point from the store")


class AttachedLink(ProcedureFakeLink):
    """A fake engine whose status shows the running procedure (as after a drop)."""

    def _status(self):
        out = super()._status()
        out["procedure"] = self.frames[-1]["procedure"]
        return out


async def test_attaching_mid_procedure_opens_f5_and_the_form():
    info = procedure_info(WEIGHT_AWAITED, options={
        "speeds_kmh": [3.0], "targets_g_min": [719.0], "gate_mm": 10.0, "repetitions": 1,
        "catch_s": 10.0, "use_scale": False})
    app = FertibenchApp(AttachedLink(info=info))
    async with app.run_test(size=SIZE) as pilot:
        await screen_is(pilot, app, WeighFormScreen,
                       what="the weigh form")
        assert app.current_mode == "procedures"
        await pilot.press("escape")
        await screen_is(pilot, app, ProceduresScreen, what="F5")
        assert field_value(app.screen, "repetitions") == "1"
        assert field_value(app.screen, "speeds_kmh") == "3"


class EndedLink(ProcedureFakeLink):
    """A fake engine in stop whose last procedure ended while no TUI was attached."""

    def __init__(self):
        super().__init__(info=None)
        for frame in self.frames:
            frame["procedure"] = None
            frame["mode"] = "stop"
        self.mode = "stop"

    def _status(self):
        out = super()._status()
        out["last_procedure"] = {
            "run_id": "constant-speed-20250101-101500-ab12", "name": "constant-speed",
            "status": "completed", "state": "done", "passed": False,
            "summary": {"theta_mean_pct": 93.1}, "points_done": 54, "points_total": 54,
            "ended_at_s": 4000.0}
        return out


async def test_a_test_that_ended_while_away_shows_its_result():
    app = FertibenchApp(EndedLink())
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f5")
        await wait_for(pilot, lambda: "not passed" in flat_text(app),
                       what=lambda: flat_text(app))
        text = flat_text(app)
        assert "State completed" in text and "54/54" in text
