"""Pilot tests of the Procedures page against a real engine (child process, simulated
bench, stepped clock): a short constant-speed run with typed weights (``use_scale``
off), the weigh form, the point with θ, the report file; abort and resume."""

from __future__ import annotations

from pathlib import Path

from textual.widgets import Checkbox, Input

from app.engine.ipc import IpcClient
from app.engine.paths import data_dir
from app.tui.app import FertibenchApp
from app.tui.dialogs import ConfirmScreen, PeopleScreen
from app.tui.link import EngineLink
from app.tui.procedures.dialogs import ResumeScreen
from app.tui.procedures.model import OPTION_FIELDS
from app.tui.procedures.screen import ProceduresScreen, field_id
from app.tui.procedures.weigh_form import WeighFormScreen
from tests.app.tui.conftest import screen_is, wait_for
from tests.app.tui.fakes import flat_text

SIZE = (80, 24)
EXPECTED_G = 719.0 * 10.0 / 60.0  # 719 g/min for a 10 s catch
SPECS = {s.key: s for s in OPTION_FIELDS["constant-speed"]}


def engine_mode(svc) -> str:
    with IpcClient(svc.socket_path) as client:
        return client.call("status")["mode"]


async def connected(pilot, app) -> None:
    await wait_for(pilot, lambda: app.state.connected and app.state.params and
                   app.state.telemetry, timeout_s=20, what="first telemetry")


async def start_short_run(pilot, app, repetitions: int) -> str:
    """F5, constant-speed 3 km/h, 719 g/min, 10 s catches, typed weights; Start."""
    await pilot.press("f5")
    await pilot.pause()
    page = app.screen
    assert isinstance(page, ProceduresScreen)
    values = {"speeds_kmh": "3", "targets_g_min": "719", "repetitions": str(repetitions),
              "catch_s": "10"}
    for key, value in values.items():
        page.query_one(f"#{field_id('constant-speed', SPECS[key])}", Input).value = value
    page.query_one(f"#{field_id('constant-speed', SPECS['use_scale'])}", Checkbox).value = False
    await pilot.pause()
    await pilot.press("ctrl+s")
    await screen_is(pilot, app, PeopleScreen, what="who, what")
    app.screen.query_one("#people-operator", Input).value = "Li Wei"
    await pilot.pause()
    await pilot.press("enter")
    await screen_is(pilot, app, ConfirmScreen, what="confirm")
    await pilot.press("y")
    await wait_for(pilot, lambda: app.procedures.run_id is not None
                   and app.state.telemetry.get("mode") == "procedure", timeout_s=20,
                   what=lambda: f"procedure running; alarms {list(app.state.alarms.values())}")
    return str(app.procedures.run_id)


def form_ready(app, repetition: int) -> bool:
    """The weigh form of ``repetition`` is open and composed."""
    screen = app.screen
    return (isinstance(screen, WeighFormScreen) and screen.is_mounted
            and bool(screen.query("#weigh-value"))
            and screen.awaiting.get("repetition") == repetition)


async def weigh(pilot, app, grams: float, repetition: int) -> None:
    """Wait for the form of ``repetition``, type ``grams``, send."""
    await wait_for(pilot, lambda: form_ready(app, repetition), timeout_s=60,
                   what=lambda: f"weigh form #{repetition}; {app.procedures.info}")
    form = app.screen
    form.query_one("#weigh-value", Input).value = f"{grams:g}"
    await pilot.pause()
    assert "θ " in flat_text(app)  # the preview before sending
    await pilot.press("enter")
    await wait_for(pilot, lambda: ("cs:v3:q719", repetition) in app.procedures.points
                   and app.procedures.points[("cs:v3:q719", repetition)].get("theta_pct")
                   is not None, timeout_s=20, what=f"point #{repetition} accepted")


async def test_live_constant_speed_typed_weight_point_theta_and_report(start_engine):
    svc = start_engine()
    app = FertibenchApp(EngineLink(svc.socket_path))
    async with app.run_test(size=SIZE) as pilot:
        await connected(pilot, app)
        run_id = await start_short_run(pilot, app, repetitions=1)
        await weigh(pilot, app, 118.0, 1)
        point = app.procedures.points[("cs:v3:q719", 1)]
        assert point["weighed_g"] == 118.0 and point["weight_source"] == "typed"
        theta = 100.0 * (1.0 - abs(118.0 - point["expected_g"]) / point["expected_g"])
        assert abs(point["theta_pct"] - theta) < 1e-9
        assert abs(point["expected_g"] - EXPECTED_G) < 0.5
        await wait_for(pilot, lambda: app.procedures.result is not None, timeout_s=20,
                       what="result")
        await wait_for(pilot, lambda: isinstance(app.screen, ProceduresScreen)
                       and f"{point['theta_pct']:.2f}" in flat_text(app), what="θ in the table")
        await wait_for(pilot, lambda: engine_mode(svc) == "stop", timeout_s=20, what="stop")
        await pilot.press("ctrl+o")
        report = data_dir() / "reports" / f"{run_id}.html"
        # The file appears before the worker records its path: wait for both.
        await wait_for(pilot, lambda: report.is_file() and
                       app.procedures.report_path == report, timeout_s=20,
                       what=lambda: f"report; last {app.procedures.last_message}")
        await wait_for(pilot, lambda: "report written" in flat_text(app), what="message")
        html = Path(report).read_text(encoding="utf-8")
        assert run_id in html and "<html" in html.lower()
        assert "Li Wei" in html  # asked at the start, recorded with the run


async def test_live_abort_keeps_the_point_and_resume_continues(start_engine):
    svc = start_engine()
    app = FertibenchApp(EngineLink(svc.socket_path))
    async with app.run_test(size=SIZE) as pilot:
        await connected(pilot, app)
        run_id = await start_short_run(pilot, app, repetitions=2)
        await weigh(pilot, app, 119.0, 1)
        await wait_for(pilot, lambda: form_ready(app, 2), timeout_s=60,
                       what="the second weigh form")
        await pilot.press("escape")  # not now: abort instead
        await screen_is(pilot, app, ProceduresScreen, what="page")
        await pilot.press("ctrl+b")  # one key does not end a test: it asks first
        await screen_is(pilot, app, ConfirmScreen, what="ask")
        assert "1 of 2 points done" in flat_text(app)
        await pilot.press("n")
        await pilot.pause(0.3)
        assert engine_mode(svc) == "procedure" and app.procedures.active
        await pilot.press("ctrl+b")
        await screen_is(pilot, app, ConfirmScreen, what="ask")
        await pilot.press("y")
        await wait_for(pilot, lambda: engine_mode(svc) == "stop", timeout_s=20, what="stop")
        await wait_for(pilot, lambda: app.procedures.ended == "aborted"
                       and app.state.mode == "stop", what="run ended, TUI sees STOP")
        await pilot.press("ctrl+r")
        await screen_is(pilot, app, ResumeScreen, what="resume list")
        assert run_id in flat_text(app) and "aborted" in flat_text(app)
        await pilot.press("enter")
        await screen_is(pilot, app, ConfirmScreen,
                       what=lambda: f"confirm; screen {app.screen}, mode {app.state.mode}, "
                       f"{app.procedures.last_message}, {list(app.state.alarms.values())}")
        await pilot.press("y")
        # the resumed run re-reads the stored point and asks for the second weight
        await weigh(pilot, app, 120.0, 2)
        assert ("cs:v3:q719", 1) in app.procedures.points
        assert app.procedures.run_id == run_id
        await wait_for(pilot, lambda: app.procedures.result is not None, timeout_s=20,
                       what="result")
