"""Snapshots at 80x24 of the pictures (frozen telemetry, ``ProcedureFakeLink``): the
activate dialog of each calibration on its fit, and the constant-speed page with θ of
three of six catches."""

from __future__ import annotations

from textual.widgets import Input

from app.tui.app import FertibenchApp
from app.tui.procedures.activate import ActivateScreen
from tests.app.tui.conftest import wait_for
from tests.app.tui.fit_fakes import (
    calibration_link,
    discharge_request,
    point_event,
    speed_request,
)
from tests.app.tui.procedure_fakes import ProcedureFakeLink, procedure_info

SIZE = (80, 24)


async def _settle(pilot) -> None:
    await pilot.pause()
    await pilot.pause(0.1)
    await pilot.pause()
    for field in pilot.app.screen.query(Input):  # a steady cursor (see the other snapshots)
        field.cursor_blink = False


async def _quiet(pilot) -> None:
    pilot.app.clear_notifications()  # the toasts would cover the picture
    await _settle(pilot)


async def _activate(pilot) -> None:
    await _settle(pilot)
    await pilot.press("f5")
    await wait_for(pilot, lambda: isinstance(pilot.app.screen, ActivateScreen),
                   what="activate dialog")
    await _quiet(pilot)


def test_snapshot_speed_calibration_fit(snap_compare):
    assert snap_compare(FertibenchApp(calibration_link(speed_request())), terminal_size=SIZE,
                        run_before=_activate)


def test_snapshot_discharge_calibration_fit(snap_compare):
    assert snap_compare(FertibenchApp(calibration_link(discharge_request())),
                        terminal_size=SIZE, run_before=_activate)


def test_snapshot_constant_speed_theta_per_catch(snap_compare):
    info = procedure_info(None, step="run 4/6 (3 km/h, 719 g/min, #4): catching",
                          countdown_s=6.5, points_done=3, points_total=6)
    link = ProcedureFakeLink(info=info)

    async def run_before(pilot) -> None:
        await _settle(pilot)
        await pilot.press("f5")
        await _settle(pilot)
        for i, theta in enumerate((98.4, 96.9, 93.1), start=1):
            link.event("procedure", point_event(i, theta))
        await wait_for(pilot, lambda: len(pilot.app.procedures.points) == 3, what="points")
        await _quiet(pilot)

    assert snap_compare(FertibenchApp(link), terminal_size=SIZE, run_before=run_before)
