"""The pictures at 80x24 (frozen telemetry, ``ProcedureFakeLink``): the calibration's
activate dialog opens on the fit (points, line, residuals) and ``v`` switches to the
numbers; the constant-speed page draws θ of every catch as the points arrive."""

from __future__ import annotations

from textual.widgets import Button, DataTable

from app.tui.app import FertibenchApp
from app.tui.plot import PlotView
from app.tui.procedures.activate import ActivateScreen
from app.tui.procedures.screen import ProceduresScreen
from tests.app.tui.conftest import screen_is, wait_for
from tests.app.tui.fakes import screen_text
from tests.app.tui.fit_fakes import (
    calibration_link,
    discharge_request,
    point_event,
    speed_request,
)
from tests.app.tui.procedure_fakes import ProcedureFakeLink, procedure_info

SIZE = (80, 24)


async def open_activate(pilot, app) -> ActivateScreen:
    await wait_for(pilot, lambda: app.state.connected and app.procedures.info, what="telemetry")
    await pilot.press("f5")
    await wait_for(pilot, lambda: isinstance(app.screen, ActivateScreen)
                   and app.screen.is_mounted, what="activate dialog")
    await pilot.pause()
    return app.screen


def inside(inner, outer) -> bool:
    return (inner.x >= outer.x and inner.y >= outer.y and inner.right <= outer.right
            and inner.bottom <= outer.bottom)


def assert_whole(dialog: ActivateScreen) -> None:
    """Dialog box on the screen, each plot at its full size inside the box."""
    box = dialog.query_one(".dialog-box")
    assert inside(box.region, dialog.region)
    for plot, height in (("#activate-fit-plot", 8), ("#activate-residual-plot", 6)):
        widget = dialog.query_one(plot, PlotView)
        assert widget.size == (74, height)
        assert inside(widget.region, box.content_region)
        lines = widget.render().plain.split("\n")
        assert len(lines) == height and max(len(line) for line in lines) <= 74


async def test_speed_calibration_result_shows_points_fit_and_residuals():
    link = calibration_link(speed_request())
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        dialog = await open_activate(pilot, app)
        assert_whole(dialog)
        lines = screen_text(app).split("\n")
        text = "\n".join(lines)
        assert "8 points, R² 0.99784, outlier(s) at 3 V" in text
        assert "At the target: voltage 3.096 →" in text
        assert "shaft speed n [r/min]" in text and "× outlier" in text
        assert sum("control voltage Vc [V]" in line for line in lines) == 2  # both x axes
        assert "residual = measured − fit [r/min]" in text
        assert "largest |residual| 2.09 r/min" in text
        plot = dialog.query_one("#activate-fit-plot", PlotView).render().plain
        assert sum(ch != " " and ord(ch) >= 0x2800 for ch in plot) > 30  # points and line
        assert "slope_rpm_per_v" not in text  # the numbers are one key away
        await pilot.press("v")
        await pilot.pause()
        text = screen_text(app)
        assert "slope_rpm_per_v" in text and "shaft speed n [r/min]" not in text
        assert str(dialog.query_one("#activate-view", Button).label) == "Picture [v]"
        await pilot.press("v")
        await pilot.pause()
        assert "shaft speed n [r/min]" in screen_text(app)
        await pilot.press("k")
        await wait_for(pilot, lambda: link.sent("procedure_input"), what="input")
        assert link.sent("procedure_input")[0]["data"] == {"activate": False}


async def test_discharge_calibration_result_shows_a_line_per_gate():
    app = FertibenchApp(calibration_link(discharge_request()))
    async with app.run_test(size=SIZE) as pilot:
        dialog = await open_activate(pilot, app)
        assert_whole(dialog)
        text = screen_text(app)
        assert "18 points, R² 0.99988, no outliers" in text
        assert "discharge q [g/min]" in text and "gate L [mm]: ■10 ■20 ■30" in text
        assert "shaft speed n [r/min]" in text and "residual = measured − fit [g/min]" in text
        plot = dialog.query_one("#activate-fit-plot", PlotView).render().plain.split("\n")
        assert [line[-3:].strip() for line in plot[1:4]] == ["30", "20", "10"]


async def test_a_diff_without_the_fit_shows_the_numbers_only():
    request = speed_request()
    del request["proposed"]["fit"]
    app = FertibenchApp(ProcedureFakeLink(request))
    async with app.run_test(size=SIZE) as pilot:
        dialog = await open_activate(pilot, app)
        assert not dialog.query("#activate-view") and not dialog.query(PlotView)
        assert "slope_rpm_per_v" in screen_text(app)


async def test_constant_speed_draws_theta_per_catch_as_points_arrive():
    info = procedure_info(None, step="run 1/3 (3 km/h, 719 g/min, #1): catching",
                          points_total=3)
    link = ProcedureFakeLink(info=info)
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(pilot, lambda: app.procedures.info, what="telemetry")
        await pilot.press("f5")
        await screen_is(pilot, app, ProceduresScreen, what="F5")
        plot = app.screen.query_one("#proc-theta", PlotView)
        await pilot.pause(0.1)
        assert not plot.display  # nothing weighed yet: the table keeps the rows
        link.event("procedure", point_event(1, 98.0))
        await wait_for(pilot, lambda: "1 of 3 weighed" in screen_text(app), what="1st θ")
        assert plot.display and plot.size == (78, 5)
        link.event("procedure", point_event(2, 92.5))
        await wait_for(pilot, lambda: "2 of 3 weighed" in screen_text(app), what="2nd θ")
        lines = screen_text(app).split("\n")
        rows = [line for line in lines if "│" in line and "%" in line.split("│")[0]]
        assert [r.split("│")[0].strip() for r in rows] == ["100 %", "95 %", "90 %"]
        chart = plot.render().plain.split("\n")
        assert all(len(line) <= plot.size.width for line in chart)
        bars = [line[7:] for line in chart[:4]]
        # 71 cells = 3 slots of 47.3 dots: bars at dots 22..24 (cells 11, 12) and 69..71
        # (cells 34, 35). Dot row of θ: 15 - round((θ - 90) / 10 x 15): 98 % -> 3 (the top
        # row's lowest dots), 92.5 % -> 11 (the third row's lowest dots)
        assert bars[0][11:13] == "⣀⡀" and bars[1][11:13] == "⣿⡇" and bars[0][34:36] == "  "
        assert bars[2][34:36] == "⢀⣀"
        assert bars[3][34:36] == "⢸⣿" and bars[3][58:] == " " * 13  # slot 3 still empty
        assert app.screen.query_one("#proc-points", DataTable).row_count == 2


async def test_the_theta_plot_is_for_constant_speed_only():
    info = procedure_info(None, name="calibrate-discharge", step="point 1/18: catching")
    link = ProcedureFakeLink(info=info)
    app = FertibenchApp(link)
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(pilot, lambda: app.procedures.info, what="telemetry")
        await pilot.press("f5")
        await screen_is(pilot, app, ProceduresScreen, what="F5")
        event = point_event(1, 98.0)  # even a point with a θ in it
        event["procedure"] = "calibrate-discharge"
        link.event("procedure", event)
        await wait_for(pilot, lambda: app.procedures.points, what="point")
        await pilot.pause(0.1)
        assert app.procedures.name == "calibrate-discharge"
        assert not app.screen.query_one("#proc-theta", PlotView).display
        assert "weighed" not in screen_text(app)
