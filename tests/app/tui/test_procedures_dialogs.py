"""The other input dialogs (step confirm, override, activate diff, tachometer) and the
report action, with frozen telemetry (``ProcedureFakeLink``) and a bench database in the
test's data directory."""

from __future__ import annotations

import dataclasses

from textual.widgets import Input, Static

from app.engine import history
from app.engine.paths import data_dir
from app.engine.procedures.calibration_save import calibration_diff
from app.engine.store import Store
from app.reports import default_store_path
from app.tui.app import FertibenchApp
from app.tui.dialogs import ConfirmScreen
from app.tui.procedures.activate import ActivateScreen
from app.tui.procedures.dialogs import OverrideScreen, TachometerScreen
from control.calibration import PAPER_CALIBRATION, SpeedFit
from tests.app.tui.conftest import wait_for
from tests.app.tui.fakes import flat_text
from tests.app.tui.procedure_fakes import RUN_ID, ProcedureFakeLink

SIZE = (80, 24)


def request(accepts: list[str], prompt: str, **over) -> dict:
    return {"accepts": accepts, "prompt": prompt, "required": True, "point_key": None,
            "repetition": None, "expected_g": None, "proposed": None, **over}


async def page_with_dialog(pilot, app, screen_type):
    await wait_for(pilot, lambda: app.state.connected and app.procedures.info, what="telemetry")
    await pilot.press("f5")
    await wait_for(pilot, lambda: isinstance(app.screen, screen_type)
                   and app.screen.is_mounted, what=screen_type.__name__)
    await pilot.pause()
    return app.screen


async def test_step_confirmation_sends_confirm():
    link = ProcedureFakeLink(request(["confirm"], "Motor stopped. Set the gate (opening) to "
                                                  "20 mm, then confirm"))
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await page_with_dialog(pilot, app, ConfirmScreen)
        assert "Set the gate (opening) to 20 mm" in flat_text(app)
        await pilot.press("y")
        await wait_for(pilot, lambda: link.sent("procedure_input"), what="input")
        assert link.sent("procedure_input") == [{"run_id": RUN_ID, "kind": "confirm",
                                                 "data": {}}]


async def test_override_needs_a_reason():
    link = ProcedureFakeLink(request(["override"], "r2 0.98 below r2_min 0.995. Saving "
                                                   "needs an override with a reason"))
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        dialog = await page_with_dialog(pilot, app, OverrideScreen)
        dialog.query_one("#dialog-value", Input).value = "   "
        await pilot.press("enter")
        await pilot.pause()
        assert "reason must be a non-empty text explaining the override" in str(
            dialog.query_one("#dialog-feedback", Static).render())
        assert not link.sent("procedure_input")
        dialog.query_one("#dialog-value", Input).value = "worn roller, refit next week"
        await pilot.press("enter")
        await wait_for(pilot, lambda: link.sent("procedure_input"), what="input")
        assert link.sent("procedure_input")[0]["data"] == {
            "reason": "worn roller, refit next week"}


async def test_an_outlier_can_be_repeated_instead_of_overridden():
    """Issue 12, item 7: not only override or abort; ^r catches the outlier again."""
    link = ProcedureFakeLink(request(
        ["override", "repeat"], "outlier(s) at q:L20:n27. Saving needs an override with a "
        "reason (or abort to discard); or repeat the point(s) q:L20:n27: catch and weigh "
        "again", proposed={"problems": ["outlier(s) at q:L20:n27"],
                           "repeatable": ["q:L20:n27"]}))
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await page_with_dialog(pilot, app, OverrideScreen)
        assert "Repeat the point(s) ^r" in flat_text(app)
        await pilot.press("ctrl+r")
        await wait_for(pilot, lambda: link.sent("procedure_input"), what="input")
        assert link.sent("procedure_input") == [{"run_id": RUN_ID, "kind": "repeat",
                                                 "data": {}}]


async def test_tachometer_must_be_positive():
    link = ProcedureFakeLink(request(["tachometer"], "read the shaft speed", point_key="vc:2",
                                     repetition=1))
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        dialog = await page_with_dialog(pilot, app, TachometerScreen)
        for text, message in (("fast", "speed_rpm must be a number within (0, 1000] r/min"),
                              ("0", "speed_rpm must be within (0, 1000] r/min, got 0 r/min")):
            dialog.query_one("#dialog-value", Input).value = text
            await pilot.press("enter")
            await pilot.pause()
            assert message in str(dialog.query_one("#dialog-feedback", Static).render())
        assert not link.sent("procedure_input")
        dialog.query_one("#dialog-value", Input).value = "31.5"
        await pilot.press("enter")
        await wait_for(pilot, lambda: link.sent("procedure_input"), what="input")
        assert link.sent("procedure_input")[0]["data"] == {"speed_rpm": 31.5,
                                                            "point_key": "vc:2", "repetition": 1}


async def test_activate_shows_old_and_new_and_what_they_mean_at_the_target():
    new = dataclasses.replace(PAPER_CALIBRATION, speed=SpeedFit(16.5, -20.0, 0.999))
    diff = calibration_diff(PAPER_CALIBRATION, new, 719.0, 10.0)
    diff["version"] = 4
    link = ProcedureFakeLink(request(["activate"], "Calibration saved as version 4 (not "
                                                   "active). Compare old and new", proposed=diff))
    app = FertibenchApp(link)
    async with app.run_test(size=(100, 40)) as pilot:
        await page_with_dialog(pilot, app, ActivateScreen)
        text = flat_text(app)
        assert "Activate calibration version 4?" in text
        old_slope = PAPER_CALIBRATION.speed.slope_rpm_per_v
        assert f"slope_rpm_per_v {old_slope:.4g} 16.5" in text
        assert "At the target 719.0 g/min per motor, gate 10 mm:" in text
        assert "old: shaft" in text and "new: shaft" in text and "voltage" in text
        await pilot.press("k")
        await wait_for(pilot, lambda: link.sent("procedure_input"), what="input")
        assert link.sent("procedure_input")[0]["data"] == {"activate": False}


def _store_run(run_id: str) -> None:
    with Store(default_store_path()) as store:
        store.create_run(run_id, "constant-speed", rig="granular", config_hash="0123abcd",
                         meta={"procedure": "constant-speed"})
        store.add_point(run_id, "constant-speed", "cs:v3:q719", 1,
                        {"type": "constant_speed", "speed_kmh": 3.0, "target_g_min": 719.0,
                         "weighed_g": 118.0, "expected_g": 119.8, "theta_pct": 98.5,
                         "flow_g_min": 708.0, "repetition": 1, "target_g": 119.8,
                         "rate_kg_ha": 300.0, "gate_mm": 10.0})
        store.end_run(run_id, "aborted")


def test_write_report_puts_the_html_into_the_data_directory(short_dir):
    _store_run(RUN_ID)
    with Store(default_store_path()) as store:
        path = history.write_report(store, RUN_ID, data_dir() / "reports")
        assert history.latest_procedure_run(store) == RUN_ID
        assert history.procedure_runs(store) == [{
            "id": RUN_ID, "kind": "constant-speed", "status": "aborted",
            "started_at": store.run(RUN_ID).started_at, "points": 1}]
    assert path == data_dir() / "reports" / f"{RUN_ID}.html"
    assert RUN_ID in path.read_text(encoding="utf-8")


async def test_report_action_notifies_the_path_or_the_reason(short_dir):
    link = ProcedureFakeLink(None)
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(pilot, lambda: app.procedures.info, what="telemetry")
        await pilot.press("f5")
        await pilot.pause()
        await pilot.press("ctrl+o")  # run not in the store yet: a message, no traceback
        await wait_for(pilot, lambda: "report failed: run_id: no run" in flat_text(app),
                       what="report failure message")
        assert any(a.code == "REPORT" for a in app.state.alarms.values())
        _store_run(RUN_ID)
        await pilot.press("ctrl+o")
        report = data_dir() / "reports" / f"{RUN_ID}.html"
        await wait_for(pilot, lambda: report.is_file() and "report written" in flat_text(app),
                       what="report written")


async def test_a_voltmeter_reading_is_typed_checked_and_sent():
    """Commissioning's DA step (issue 13): the simulated voltmeter's value is proposed;
    the engine's range is checked before sending."""
    from app.tui.procedures.dialogs import ReadingScreen

    link = ProcedureFakeLink(request(["reading"], "The DA outputs 2.5 V (the motor turns): "
                                     "read the voltmeter", point_key="da:2.500",
                                     proposed={"unit": "V", "range": [-1.0, 12.0],
                                               "value": 2.5,
                                               "source": "simulated voltmeter"}))
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        dialog = await page_with_dialog(pilot, app, ReadingScreen)
        field = dialog.query_one("#dialog-value", Input)
        assert field.value == "2.5"
        assert "the simulated voltmeter reads 2.5 V" in flat_text(app)
        for text, message in (("2,5", "use a decimal point: 2.5, not 2,5"),
                              ("", "type the reading in V, e.g. 2.5"),
                              ("two", "value must be a number within [-1, 12] V"),
                              ("13", "value must be within [-1, 12] V, got 13 V")):
            field.value = text
            await pilot.press("enter")
            await pilot.pause()
            assert message in str(dialog.query_one("#dialog-feedback", Static).render())
        assert not link.sent("procedure_input")
        field.value = "2.49"
        await pilot.press("enter")
        await wait_for(pilot, lambda: link.sent("procedure_input"), what="input")
        sent = link.sent("procedure_input")[0]
        assert sent["kind"] == "reading" and sent["data"] == {"value": 2.49,
                                                              "point_key": "da:2.500"}


async def test_a_failed_step_is_repeated_or_recorded():
    from app.tui.procedures.dialogs import RepeatScreen

    link = ProcedureFakeLink(request(["repeat", "confirm"], "wheel roller 1: 15 pulses, "
                                     "expected 16. Repeat the step, or confirm to record it "
                                     "as failed"))
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await page_with_dialog(pilot, app, RepeatScreen)
        assert "15 pulses, expected 16" in flat_text(app)
        await pilot.press("r")
        await wait_for(pilot, lambda: link.sent("procedure_input"), what="input")
        assert link.sent("procedure_input")[0]["kind"] == "repeat"


def test_the_status_bar_names_the_commissioning_state():
    from app.tui.widgets import commissioning_part

    real = {"simulated": False}
    assert commissioning_part({**real, "state": "none"}) == ("NOT COMMISSIONED",
                                                              "bold reverse red")
    # compact: not "NO COMM", which reads as a lost link
    assert commissioning_part({**real, "state": "none"}, compact=True)[0] == "UNCOMMISSIONED"
    assert commissioning_part({**real, "state": "failed"})[0] == "COMMISSIONING FAILED"
    assert commissioning_part({**real, "state": "overridden"})[0] == "commission overridden"
    assert commissioning_part({**real, "state": "passed"}) == ("commissioned", "")
    assert commissioning_part({**real, "state": "none", "in_progress": "c-1"})[0] == \
        "commissioning…"
    assert commissioning_part({**real, "state": "none"}, connected=False) is None  # stale
    sim = {"simulated": True}
    assert commissioning_part({**sim, "state": "none"}) is None  # never gated: no noise
    assert commissioning_part({**sim, "state": "passed"}) == ("commissioned", "")
    assert commissioning_part({**sim, "state": "passed"}, compact=True) is None
    assert commissioning_part(None) is None
