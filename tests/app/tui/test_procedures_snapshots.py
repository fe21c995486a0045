"""Snapshots at 80x24 with frozen telemetry (``ProcedureFakeLink``): the Procedures page
with a completed point, and the weigh form (a valid mass with its θ preview; the
unstable-scale display)."""

from __future__ import annotations

from textual.widgets import Input

from app.tui.app import FertibenchApp
from app.tui.procedures.weigh_form import WeighFormScreen
from tests.app.tui.procedure_fakes import (
    EXPECTED_G,
    POINT_KEY,
    SCALE_POLLING,
    WEIGHT_AWAITED,
    ProcedureFakeLink,
    procedure_info,
)

SIZE = (80, 24)


async def _settle(pilot) -> None:
    await pilot.pause()
    await pilot.pause(0.1)
    await pilot.pause()
    # The input cursor blinks every 0.5 s: on a loaded machine the snapshot caught it
    # off. A steady cursor (shown, as in the committed snapshots) makes it deterministic.
    for field in pilot.app.screen.query(Input):
        field.cursor_blink = False


def _point(weighed_g: float) -> dict:
    theta = 100.0 * (1.0 - abs(weighed_g - EXPECTED_G) / EXPECTED_G)
    return {"type": "constant_speed", "speed_kmh": 3.0, "target_g_min": 719.0,
            "weighed_g": weighed_g, "expected_g": EXPECTED_G, "theta_pct": theta,
            "weight_source": "typed"}


def test_snapshot_procedures_page_running(snap_compare):
    info = procedure_info(None, step="run 2/2 (3 km/h, 719 g/min, #2): catching",
                          countdown_s=6.5, points_done=1, points_total=2)

    async def run_before(pilot) -> None:
        await _settle(pilot)
        pilot.app.procedures.add_point(POINT_KEY, 1, _point(118.0))
        await pilot.press("f5")  # (attached mid-procedure, the app is on F5 already)
        pilot.app.refresh_screen()
        await _settle(pilot)

    assert snap_compare(FertibenchApp(ProcedureFakeLink(info=info)), terminal_size=SIZE,
                        run_before=run_before)


def test_snapshot_weigh_form_theta_preview(snap_compare):
    async def run_before(pilot) -> None:
        await _settle(pilot)
        await pilot.press("f5")
        await _settle(pilot)
        assert isinstance(pilot.app.screen, WeighFormScreen)
        pilot.app.screen.query_one("#weigh-value", Input).value = "118"
        await _settle(pilot)

    assert snap_compare(FertibenchApp(ProcedureFakeLink(WEIGHT_AWAITED)), terminal_size=SIZE,
                        run_before=run_before)


def test_snapshot_weigh_form_unstable_scale(snap_compare):
    async def run_before(pilot) -> None:
        await _settle(pilot)
        await pilot.press("f5")
        await _settle(pilot)
        await pilot.press("ctrl+n")
        await _settle(pilot)
        assert isinstance(pilot.app.screen, WeighFormScreen)

    assert snap_compare(FertibenchApp(ProcedureFakeLink(SCALE_POLLING)), terminal_size=SIZE,
                        run_before=run_before)
