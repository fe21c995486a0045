"""Snapshot tests of every page at 80x24 with frozen telemetry (FakeLink: a fixed
telemetry series from a fixed seed, canned replies), so layout regressions show up as
SVG diffs. Update after an intended change with ``pytest --snapshot-update``."""

from __future__ import annotations

from textual.widgets import Input

from app.tui.app import FertibenchApp
from tests.app.tui.fakes import FakeLink

SIZE = (80, 24)


async def _settle(pilot) -> None:
    await pilot.pause()
    await pilot.pause(0.1)  # check_target workers and the debounce of the manual page
    await pilot.pause()
    # A steady input cursor: its 0.5 s blink made snapshots depend on the machine's load.
    for field in pilot.app.screen.query(Input):
        field.cursor_blink = False


def page(*keys: str):
    """``run_before`` pressing ``keys`` then waiting for the workers (snap_compare runs
    ``run_before`` before its own ``press``)."""

    async def run_before(pilot) -> None:
        await _settle(pilot)
        await pilot.press(*keys)
        await _settle(pilot)

    return run_before


def test_snapshot_auto_page(snap_compare):
    assert snap_compare(FertibenchApp(FakeLink()), terminal_size=SIZE, run_before=_settle)


def test_snapshot_manual_page(snap_compare):
    assert snap_compare(FertibenchApp(FakeLink()), terminal_size=SIZE,
                        run_before=page("f2"))


def test_snapshot_manual_page_refusing_200_kg_h(snap_compare):
    async def refuse(pilot) -> None:
        await pilot.press("f2")
        await _settle(pilot)
        await pilot.press("1")
        await _settle(pilot)
        pilot.app.clear_notifications()
        await pilot.pause()

    assert snap_compare(FertibenchApp(FakeLink()), terminal_size=SIZE, run_before=refuse)


def test_snapshot_parameters_page(snap_compare):
    assert snap_compare(FertibenchApp(FakeLink()), terminal_size=SIZE,
                        run_before=page("f3"))


def test_snapshot_parameters_invalid_field(snap_compare):
    async def invalid(pilot) -> None:
        await pilot.press("f3")
        await _settle(pilot)
        pilot.app.screen.query_one("#f-machine-gate_mm").value = "200"
        await _settle(pilot)

    assert snap_compare(FertibenchApp(FakeLink()), terminal_size=SIZE, run_before=invalid)


def test_snapshot_parameters_apply_confirmation_with_diff(snap_compare):
    async def apply(pilot) -> None:
        await pilot.press("f3")
        await _settle(pilot)
        pilot.app.screen.query_one("#f-machine-gate_mm").value = "12"
        pilot.app.screen.query_one("#f-alarms-off_rate_pct").value = "8"
        await _settle(pilot)
        await pilot.press("ctrl+s")
        await _settle(pilot)

    assert snap_compare(FertibenchApp(FakeLink()), terminal_size=SIZE, run_before=apply)


def test_snapshot_monitoring_page(snap_compare):
    assert snap_compare(FertibenchApp(FakeLink()), terminal_size=SIZE,
                        run_before=page("f4"))


def test_snapshot_quit_dialog_during_a_run(snap_compare):
    assert snap_compare(FertibenchApp(FakeLink()), terminal_size=SIZE,
                        run_before=page("ctrl+q"))
