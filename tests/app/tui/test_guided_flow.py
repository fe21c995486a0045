"""F5's guided flow identify -> tune -> verify (^g): the steps in order, each one's
command to the engine (checked against the engine's protocol by the fake link), the
tuning's command line, and the verification's start."""

from __future__ import annotations

import json

from textual.widgets import Static

from app.tui.app import FertibenchApp
from app.tui.dialogs import PeopleScreen
from app.tui.procedures import guided
from app.tui.procedures.guided import GuidedScreen, GuidedState
from app.tui.procedures.screen import ProceduresScreen
from tests.app.tui.conftest import screen_is
from tests.app.tui.fakes import FakeLink

IDENTIFIED = {"rig": "granular", "gain": 15.47, "lag_s": 1.004, "dead_zone_v": 1.488,
              "plant_model_version": 3, "activated": False, "passed": True}


def test_the_flow_goes_step_by_step():
    s = GuidedState()
    assert s.next_action() == "identify"
    s.take_identify("constant-speed", IDENTIFIED)  # not an identify run: nothing taken
    assert s.next_action() == "identify"
    s.take_identify("identify", IDENTIFIED)
    assert (s.model_version, s.next_action()) == (3, "model")
    s.model_live = True
    assert s.next_action() == "tune"
    s.schedule_version = 9
    assert s.next_action() == "schedule"
    s.schedule_live = True
    assert s.next_action() == "verify"
    lines = s.lines()
    assert lines[0].startswith("✓ Identify") and "model v3, gain 15.47 r/min/V" in lines[0]
    assert lines[-1].startswith("→ Verify")
    s.verify_run = "compare-bench-1"
    s.take_verify("other-run", {"verdict": {"overall": "pid"}})  # not the flow's run
    assert s.next_action() == "verify"
    s.take_verify("compare-bench-1", {"passed": True, "verdict": {"overall": "predictive"}})
    assert s.next_action() == "done"
    assert all(x.startswith("✓") for x in s.lines())
    assert "best overall predictive" in s.lines()[-1]
    # A new identification restarts the flow after it.
    s.take_identify("identify", {**IDENTIFIED, "plant_model_version": 4, "activated": True})
    assert (s.schedule_version, s.next_action()) == (None, "tune")


async def test_guided_flow_on_f5(monkeypatch):
    calls: list[list[str]] = []

    async def fake_tune(argv):
        calls.append(list(argv))
        return 0, json.dumps({"saved_version": 9, "schedule": {}}), ""

    monkeypatch.setattr(guided, "run_tune", fake_tune)
    link = FakeLink(mode="stop")
    app = FertibenchApp(link)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("f5")
        await screen_is(pilot, app, ProceduresScreen)
        # The identify run's result arrives as the engine sends it (a procedure event).
        summary = {k: v for k, v in IDENTIFIED.items() if k != "passed"}
        link.event("procedure", {"run_id": "identify-1", "procedure": "identify",
                                 "kind": "result", "state": "running", "step": "",
                                 "progress": 1.0, "message": "passed",
                                 "data": {"summary": summary, "passed": True}})
        await pilot.pause(0.2)

        async def step(expected: str) -> None:
            await pilot.pause(0.2)
            if not isinstance(app.screen, GuidedScreen):  # it reopens after quick steps
                await pilot.press("ctrl+g")
            await screen_is(pilot, app, GuidedScreen)
            text = str(app.screen.query_one("#guided-lines", Static).render())
            assert f"→ {expected}" in text, text
            await pilot.press("enter")
            await pilot.pause(0.2)

        await step("Make the model live")
        assert link.sent("plant_model_activate") == [{"version": 3}]
        await step("Tune the schedule on it")
        assert calls[0][1:] == ["-m", "app.cli", "tune", "--method", "robust", "--seed", "8",
                                "--plant", "3", "--save", "--json"]
        await step("Make the schedule live")
        assert link.sent("schedule_activate") == [{"version": 9}]
        await step("Verify on the bench")
        await screen_is(pilot, app, PeopleScreen)  # started as F5's Start does
        page = next(s for s in app.screen_stack if isinstance(s, ProceduresScreen))
        assert page.procedure == "compare-bench"


def test_identify_records_have_their_own_table_columns():
    from app.tui.procedures.model import table_columns, table_row

    assert [c[0] for c in table_columns("identify")][2:5] == ["edges", "span s", "command"]
    steps = {"type": "steps", "command_t_s": [0.0, 0.5, 6.5], "command_v": [0.0, 2.9, 0.0],
             "edge_t_s": [1.2, 1.9, 2.4], "edge_count": [1, 2, 3]}
    assert table_row("identify", steps) == ["3", "6.5", "0.00-2.90 V", "shaft edges"]
    flow = {"type": "flow-steps", "t_s": [0.0, 0.1, 42.0], "command_m3_h": [0.0, 0.6, 0.0],
            "command_t_s": [0.0, 2.0, 22.0], "flow_m3_h": [0.0, 0.0, 0.1]}
    assert table_row("identify", flow) == ["3", "42.0", "0.00-0.60 m³/h", "flow samples"]
