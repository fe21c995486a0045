"""The F5 page runs a scripted sequence: the file field is checked as typed with the
loader's messages, the steps (speed trace inline) go to procedure_start, a finished step
shows as a row with its main metrics."""

from __future__ import annotations

from pathlib import Path

from textual.widgets import Input, Select

from app.tui.app import FertibenchApp
from app.tui.dialogs import ConfirmScreen, PeopleScreen
from app.tui.procedures.model import OPTION_FIELDS, table_columns, table_row
from app.tui.procedures.screen import ProceduresScreen, field_id
from tests.app.tui.conftest import screen_is, wait_for
from tests.app.tui.fakes import FakeLink, flat_text

DOCS = Path(__file__).parents[3] / "docs" / "sequences"


async def test_sequence_file_is_checked_and_its_steps_are_started(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[[step]]\nspeed_rpm = 30\nhold_s = 0\n", encoding="utf-8")
    link = FakeLink(mode="stop", controller=3)
    link._procedure_start = lambda **args: {"run_id": "sequence-20250101-1-ab12"}
    app = FertibenchApp(link)
    async with app.run_test(size=(100, 30)) as pilot:
        await wait_for(pilot, lambda: app.state.connected, what="connected")
        await pilot.press("f5")
        await pilot.pause()
        page = app.screen
        assert isinstance(page, ProceduresScreen)
        page.query_one("#proc-name", Select).value = "sequence"
        await pilot.pause()
        field = page.query_one(f"#{field_id('sequence', OPTION_FIELDS['sequence'][0])}", Input)
        field.value = str(bad)
        await pilot.pause()
        assert "step 1: hold_s must be within [0.5, 3600] s, got 0" in flat_text(app)
        await pilot.press("ctrl+s")
        await pilot.pause()
        assert not link.sent("procedure_start")  # refused before anything is sent
        field.value = str(DOCS / "field-pass.toml")
        await pilot.pause()
        await pilot.press("ctrl+s")
        await screen_is(pilot, app, PeopleScreen, what="who, what")
        await pilot.press("enter")
        await screen_is(pilot, app, ConfirmScreen, what="confirm")
        await pilot.press("y")
        await wait_for(pilot, lambda: link.sent("procedure_start"), what="procedure_start")
        sent = link.sent("procedure_start")[0]
        assert sent["procedure"] == "sequence" and sent["options"]["source"] == "field-pass.toml"
        steps = sent["options"]["steps"]
        assert steps[0] == {"label": "settle at 3 km/h", "rate_kg_ha": 200.0, "speed_kmh": 3.0,
                            "hold_s": 15.0}
        assert steps[1]["speed_trace"]["t_s"][-1] == 72.0  # the CSV, read on the client
        assert len(steps[1]["speed_trace"]["speed_kmh"]) == 19


def test_a_step_point_is_one_row_with_its_main_metrics():
    assert [c[0] for c in table_columns("sequence")] == [
        "step", "rep", "kind", "target", "metrics (measured)"]
    row = table_row("sequence", {"kind": "speed_rpm", "target": 30.0, "unit": "r/min",
                                 "metrics": {"rise_time_s": 0.58, "settling_time_s": 0.8,
                                             "overshoot_pct": 0.43,
                                             "steady_state_error": 0.083}})
    assert row == ["speed_rpm", "30 r/min", "rise 0.58 s, settling 0.80 s, overshoot 0.43 %, "
                                            "error +0.083 r/min"]
    trace = table_row("sequence", {"kind": "rate_kg_ha", "target": 200.0, "unit": "kg/ha",
                                   "metrics": {"lag_s": 0.0, "mean_abs_error_pct": 1.02,
                                               "max_abs_error_pct": 7.17}})
    assert trace[2] == "lag 0.00 s, mean |e| 1.02 %, max |e| 7.17 %"
    assert table_row("sequence", {"kind": "wait", "metrics": {}}) == ["wait", "", "confirmed"]
