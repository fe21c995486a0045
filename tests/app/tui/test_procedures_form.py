"""Pilot tests of the Procedures page (F5) and the weigh form with frozen telemetry:
``ProcedureFakeLink`` shows a constant-speed run awaiting a catch mass (expected G2 =
119.83 g, scale capacity 6200 g from the default config)."""

from __future__ import annotations

from typing import Any

from textual.widgets import Input, Select, Static

from app.tui.app import FertibenchApp
from app.tui.dialogs import ConfirmScreen, PeopleScreen
from app.tui.procedures.model import OPTION_FIELDS
from app.tui.procedures.screen import ProceduresScreen, field_id
from app.tui.procedures.weigh_form import POLLING_TEXT, WeighFormScreen
from tests.app.tui.conftest import screen_is, wait_for
from tests.app.tui.fakes import FakeLink, flat_text
from tests.app.tui.procedure_fakes import (
    RUN_ID,
    SCALE_POLLING,
    WEIGHT_AWAITED,
    ProcedureFakeLink,
)

SIZE = (80, 24)


async def open_form(pilot, app) -> WeighFormScreen:
    await wait_for(pilot, lambda: app.state.connected and app.procedures.info, what="telemetry")
    await pilot.press("f5")
    await wait_for(pilot, lambda: isinstance(app.screen, WeighFormScreen)
                   and bool(app.screen.query("#weigh-feedback")), what="weigh form")
    await pilot.pause()
    return app.screen


async def type_mass(pilot, form: WeighFormScreen, text: str) -> str:
    form.query_one("#weigh-value", Input).value = text
    await pilot.pause()
    return str(form.query_one("#weigh-feedback", Static).render())


def sent_inputs(link) -> list[dict[str, Any]]:
    return link.sent("procedure_input")


async def test_weigh_form_refuses_bad_masses_with_the_engines_messages():
    link = ProcedureFakeLink(WEIGHT_AWAITED)
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        form = await open_form(pilot, app)
        text = flat_text(app)
        assert "Catch mass [g]" in text and "expected G2 119.8 g" in text
        assert "scale capacity 6200 g" in text
        cases = {
            "abc": "catch mass must be a number of g, got 'abc'",
            "0": "catch mass must be > 0 g, got 0 g",
            "-5": "catch mass must be > 0 g, got -5 g",
            "7000": "catch mass must be within (0, 6200] g (the scale's capacity), got 7000 g",
            "1,5": "catch mass must be a number such as 251.3 (decimal point",
            "nan": "catch mass must be a finite number of g",
        }
        for typed, message in cases.items():
            feedback = await type_mass(pilot, form, typed)
            assert message in feedback, (typed, feedback)
            await pilot.press("enter")
            await pilot.pause()
            assert app.screen is form and not sent_inputs(link), typed
        await pilot.press("escape")
        await screen_is(pilot, app, ProceduresScreen, what="page")
        assert not sent_inputs(link)


async def test_weigh_form_preview_theta_then_the_engines_point():
    link = ProcedureFakeLink(WEIGHT_AWAITED)
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        form = await open_form(pilot, app)
        feedback = await type_mass(pilot, form, "118")
        # θ = 100·(1 − |118 − 119.83| / 119.83) = 98.47 %; off G2 |118 − 119.83| / 119.83
        # = 1.53 % (both against G2, as G17)
        assert "θ 98.47 %" in feedback and "off G2 1.53 %" in feedback
        assert "expected G2 119.8 g" in feedback
        await pilot.press("enter")
        await wait_for(pilot, lambda: sent_inputs(link), what="procedure_input")
        assert sent_inputs(link) == [{"run_id": RUN_ID, "kind": "weight", "data": {
            "value": 118.0, "unit": "g", "point_key": "cs:v3:q719", "repetition": 1}}]
        await wait_for(pilot, lambda: isinstance(app.screen, ProceduresScreen)
                       and "98.47" in flat_text(app), what="point with θ in the table")
        text = flat_text(app)
        assert "cs:v3:q719 1 118.0 119.8 98.47" in text
        assert "point cs:v3:q719 #1 accepted: 118 g, θ 98.47 %" in text


async def test_weigh_form_outside_50_pct_needs_an_explicit_confirm():
    link = ProcedureFakeLink(WEIGHT_AWAITED)
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        form = await open_form(pilot, app)
        feedback = await type_mass(pilot, form, "300")
        assert "catch mass 300 g is +150 % off the expected 119.8 g (beyond ±50 %)" in feedback
        assert "Send to review it, then confirm" in feedback
        await pilot.press("enter")  # first step: the warning, asking again
        await pilot.pause()
        assert app.screen is form and not sent_inputs(link)
        assert "Send again to confirm this mass" in str(form.query_one("#weigh-feedback",
                                                                       Static).render())
        assert "Confirm & send" in flat_text(app)
        await pilot.press("enter")  # second step: sent with confirm
        await wait_for(pilot, lambda: sent_inputs(link), what="procedure_input")
        assert sent_inputs(link)[0]["data"] == {"value": 300.0, "unit": "g", "confirm": True,
                                                "point_key": "cs:v3:q719", "repetition": 1}


async def test_weigh_form_changing_the_mass_after_the_warning_asks_again():
    link = ProcedureFakeLink(WEIGHT_AWAITED)
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        form = await open_form(pilot, app)
        await type_mass(pilot, form, "300")
        await pilot.press("enter")
        await pilot.pause()
        assert form.confirming
        await type_mass(pilot, form, "310")
        assert not form.confirming
        await pilot.press("enter")
        await pilot.pause()
        assert app.screen is form and not sent_inputs(link)


async def test_weigh_form_kg_unit_converts_and_checks_the_capacity_in_grams():
    link = ProcedureFakeLink(WEIGHT_AWAITED)
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        form = await open_form(pilot, app)
        form.query_one("#weigh-unit", Select).value = "kg"
        await pilot.pause()
        assert "Catch mass [kg]" in flat_text(app)
        feedback = await type_mass(pilot, form, "7")
        assert "within (0, 6200] g (the scale's capacity), got 7000 g" in feedback
        feedback = await type_mass(pilot, form, "0")
        assert "catch mass must be > 0 kg, got 0 kg" in feedback
        feedback = await type_mass(pilot, form, "0.118")
        assert "θ 98.47 %" in feedback and "G1 118 g" in feedback
        await pilot.press("enter")
        await wait_for(pilot, lambda: sent_inputs(link), what="procedure_input")
        data = sent_inputs(link)[0]["data"]
        assert data["value"] == 0.118 and data["unit"] == "kg" and "confirm" not in data


async def test_scale_being_polled_shows_the_unstable_reading_as_not_final():
    link = ProcedureFakeLink(SCALE_POLLING)
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(pilot, lambda: app.state.connected and app.procedures.info,
                       what="telemetry")
        await pilot.press("f5")
        await pilot.pause(0.2)
        # not required: the form does not pop up, the page offers it
        assert isinstance(app.screen, ProceduresScreen)
        assert "INPUT a weight (optional, reading the scale…): ^n types it" in flat_text(app)
        await pilot.press("ctrl+n")
        await screen_is(pilot, app, WeighFormScreen, what="form")
        text = flat_text(app)
        assert POLLING_TEXT in text
        assert "scale reads 87.4 g (UNSTABLE, not final)" in text
        feedback = await type_mass(pilot, app.screen, "121")
        assert "θ 99.03 %" in feedback  # typing is still allowed while polling
        await pilot.press("enter")
        await wait_for(pilot, lambda: sent_inputs(link), what="procedure_input")
        assert sent_inputs(link)[0]["data"]["value"] == 121.0


async def test_page_validates_options_as_typed_and_starts_after_confirmation():
    link = FakeLink(mode="stop", controller=3)
    link._procedure_start = lambda **args: {"run_id": "constant-speed-20250101-1-ab12"}
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(pilot, lambda: app.state.connected, what="connected")
        await pilot.press("f5")
        await pilot.pause()
        page = app.screen
        assert isinstance(page, ProceduresScreen)
        specs = {s.key: s for s in OPTION_FIELDS["constant-speed"]}

        def field(key: str) -> Input:
            return page.query_one(f"#{field_id('constant-speed', specs[key])}", Input)

        field("speeds_kmh").value = "3, x"
        await pilot.pause()
        assert ("options.speeds_kmh must be a comma list of numbers [km/h], got 'x' at "
                "position 2 (allowed: [0.1, 30] km/h)") in flat_text(app)
        field("catch_s").value = "0.5"
        await pilot.pause()
        assert "options.catch_s: must be within [1, 3600] s, got 0.5" in flat_text(app)
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert not link.sent("procedure_start")  # refused before anything is sent
        field("speeds_kmh").value = "3"
        field("targets_g_min").value = "719"
        field("repetitions").value = "1"
        field("catch_s").value = "10"
        await pilot.pause()
        await pilot.press("ctrl+s")
        await screen_is(pilot, app, PeopleScreen, what="who, what")
        app.screen.query_one("#people-operator", Input).value = "Li Wei"
        app.screen.query_one("#people-material", Input).value = "urea 46 % N"
        await pilot.pause()
        await pilot.press("enter")
        await screen_is(pilot, app, ConfirmScreen, what="confirm")
        assert "The bench leaves STOP" in flat_text(app)
        assert "Operator: Li Wei · material: urea 46 % N" in flat_text(app)
        # 1 repetition: said before the start, not as "not passed" at the end
        assert "cannot pass" in flat_text(app)
        await pilot.press("y")
        await wait_for(pilot, lambda: link.sent("procedure_start"), what="procedure_start")
        assert link.sent("procedure_start") == [{"procedure": "constant-speed", "options": {
            "speeds_kmh": [3.0], "targets_g_min": [719.0], "gate_mm": 10.0,
            "repetitions": 1, "catch_s": 10.0, "use_scale": True},
            "operator": "Li Wei", "material": "urea 46 % N"}]
        await wait_for(pilot, lambda: "constant-speed started" in flat_text(app),
                       what="started message")


async def test_palette_and_f5_show_the_procedures_page(fake_link):
    app = FertibenchApp(fake_link)
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(pilot, lambda: app.state.connected, what="connected")
        assert "F5 Proc" in flat_text(app)
        await pilot.press("f5")
        await pilot.pause()
        assert isinstance(app.screen, ProceduresScreen)
        assert "F5 PROCEDURES" in flat_text(app)
        await pilot.press("f1")
        await pilot.press("ctrl+p")
        await pilot.pause()
        await pilot.press(*"Procedure: report")
        await pilot.pause(0.3)
        assert "Procedure: report (HTML)" in flat_text(app)


def test_theta_and_the_deviation_agree_on_a_gram_kilogram_slip():
    """2409 g typed against 240.9 g expected: θ −800 % and 900 % off G2 -- both against
    G2 (the old "error" divided by G1 and said 90 %)."""
    from app.tui.procedures.weigh_form import check_weight

    check, text = check_weight("2409", "g", 240.9, 6200.0)
    assert check is not None and check.warning  # ±50 %: needs a confirmation first
    from app.tui.procedures.weigh_form import preview_text

    assert preview_text(check).startswith("θ -800.00 %  off G2 900.00 %")


def test_start_warnings_name_a_test_that_cannot_pass():
    from app.tui.procedures.flows import start_warnings

    assert "cannot pass" in start_warnings("constant-speed", {"repetitions": 1})[0]
    assert start_warnings("constant-speed", {"repetitions": 1, "min_repetitions": 1}) == []
    assert start_warnings("constant-speed", {}) == []  # the default 3 >= 2
    assert start_warnings("flowmeter-accuracy", {"repetitions": 1}) == []
    # G Table 3's 58 r/min against the paper calibration's 58.23 r/min at 5 V
    cal = {"slope_rpm_per_v": 15.71, "intercept_rpm": -20.32, "max_voltage_v": 5.0}
    warning = start_warnings("flowmeter-accuracy", {}, cal)
    assert len(warning) == 1 and warning[0].startswith("58 r/min: within 1 % of the top")
    assert start_warnings("flowmeter-accuracy", {"speeds_rpm": [11, 27]}, cal) == []


async def test_every_default_option_and_label_shows_whole_at_80x24():
    """Issue 12, item 8: the voltage list, the speed lists and their units not cut."""
    from app.tui.procedures.model import PROCEDURE_NAMES
    from tests.app.tui.fakes import screen_text

    app = FertibenchApp(FakeLink(mode="stop"))
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("f5")
        await pilot.pause()
        for name in PROCEDURE_NAMES:
            app.screen.query_one("#proc-name", Select).value = name
            await pilot.pause()
            text = screen_text(app)
            for spec in OPTION_FIELDS[name]:
                assert spec.title in text, (name, spec.title)
                widget = app.screen.query_one(f"#{field_id(name, spec)}")
                if isinstance(widget, Input):
                    assert widget.value in text, (name, spec.key, widget.value)
