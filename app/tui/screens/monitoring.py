"""F4 Monitoring page: live values, trends, alarms and device states.

Values: ground speed [km/h], target and actual flow [g/min per motor], shaft speed and its
error [r/min], control voltage [V], loop lateness p50/p99/max [ms] and overruns (liquid
rig: flows [m³/h] and VFD frequency [Hz]). Trends over the last 60 s of the engine clock:
target (dashed) vs actual flow, and the drive output. The alarm list acknowledges the
highlighted alarm (a) or all (A); the last lines are the state of every device and, on a
bench with a lab database, the lab's (state, backlog, last sync in UTC) and, while the
lab fails, its last error (cut to the width).
"""

from __future__ import annotations

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.widgets import DataTable, Static

from app.i18n import N_, _, render
from app.tui.plot import Series, TrendPlot
from app.tui.screens.base import BenchScreen
from app.tui.state import TREND_WINDOW_S, BenchState, fmt, subtable
from app.tui.widgets import AlarmTable, PlainLabel, Readings, device_text, lab_text


def value_rows(state: BenchState) -> list[tuple[str, str]]:
    """The numeric panel, per rig."""
    t = state.telemetry
    late = subtable(t, "lateness_ms")
    lateness = (f"{fmt(late.get('p50'), '.1f')}/{fmt(late.get('p99'), '.1f')}/"
                f"{fmt(late.get('max'), '.1f')} ms")
    if state.rig == "liquid":
        rows = [(_("Target flow"), fmt(t.get("target_flow_m3_h"), ".3f", "m³/h")),
                (_("Actual flow"), fmt(t.get("flow_m3_h"), ".3f", "m³/h")),
                (_("Flow error"), fmt(t.get("error_m3_h"), "+.3f", "m³/h")),
                (_("VFD frequency"), fmt(t.get("frequency_hz"), ".1f", "Hz"))]
    else:
        rows = [(_("Ground speed"), fmt(t.get("speed_kmh"), ".2f", "km/h")),
                (_("Target flow"), fmt(t.get("target_flow_g_min"), ".1f", "g/min")),
                (_("Actual flow"), fmt(t.get("flow_g_min"), ".1f", "g/min")),
                (_("Shaft speed"), fmt(t.get("shaft_speed_rpm"), ".1f", "r/min")),
                (_("Speed error"), fmt(t.get("error_rpm"), "+.2f", "r/min")),
                (_("Control voltage"), fmt(t.get("voltage_v"), ".2f", "V"))]
    rows += [(_("Lateness p50/99/max"), lateness),
             (_("Overruns"), fmt(t.get("overruns"), "d")),
             (_("Engine clock"), fmt(t.get("t_s"), ".1f", "s"))]
    return rows


class MonitoringScreen(BenchScreen):
    """F4: monitoring (see module doc)."""

    PAGE = "monitoring"
    HOME_FOCUS = "#alarm-table"  # a / A acknowledge the highlighted row / all
    BINDINGS = [
        Binding("a", "ack", N_("Ack")),
        Binding("A", "ack_all", N_("Ack all"), show=False),
    ]

    def compose_body(self) -> ComposeResult:
        with Vertical(classes="page"):
            with Horizontal(id="monitor-top"):
                yield Readings(19, id="monitor-values", classes="panel")
                with Vertical(id="monitor-plots"):
                    yield TrendPlot(window_s=TREND_WINDOW_S, id="flow-plot")
                    yield TrendPlot(window_s=TREND_WINDOW_S, y_range=(0.0, 5.0),
                                    id="drive-plot")
            yield PlainLabel("", id="monitor-run", classes="hint")
            yield AlarmTable(id="alarm-table")
            yield PlainLabel("", id="alarm-detail")
            yield Static("", id="devices")

    def show_body(self, state: BenchState) -> None:
        self.query_one("#monitor-values", Readings).show(value_rows(state))
        times, target, actual, drive = state.trend()
        flow_plot = self.query_one("#flow-plot", TrendPlot)
        drive_plot = self.query_one("#drive-plot", TrendPlot)
        if state.rig == "liquid":
            flow_plot.unit, drive_plot.unit = "m³/h", "Hz"
            drive_plot.y_range = (0.0, 400.0)
            drive_label = _("VFD")
        else:
            flow_plot.unit, drive_plot.unit = "g/min", "V"
            max_v = state.param("calibration", "max_voltage_v", 5.0)
            drive_plot.y_range = (0.0, float(max_v or 5.0))
            drive_label = _("voltage")
        flow_plot.set_data(times, [Series(target, _("target"), "yellow", dashed=True),
                                   Series(actual, _("actual"), "bold cyan")])
        drive_plot.set_data(times, [Series(drive, drive_label, "magenta")])
        run_id = state.get("run_id")
        open_rows, acked = state.alarm_counts()
        self.query_one("#monitor-run", PlainLabel).update(
            _("run {run_id} · alarms {open} open, {acked} acknowledged · a: acknowledge the "
              "row, A: all").format(run_id=run_id if run_id is not None else _("— (stopped)"),
                                    open=open_rows, acked=acked))
        self.query_one(AlarmTable).show(state)
        self._show_detail()
        box = self.query_one("#devices", Static)
        devices = device_text(state)
        lab = lab_text(state, box.size.width or max(1, self.size.width - 2))
        if lab is not None:  # the lab's link beside the devices'
            devices.append("\n")
            devices.append_text(lab)
        box.update(devices)

    def _show_detail(self) -> None:
        """The highlighted alarm's whole message, wrapped (the table's column is cut
        at 80 columns)."""
        key = self.query_one(AlarmTable).selected_key
        alarm = self.bench.state.alarms.get(key) if key is not None else None
        self.query_one("#alarm-detail", PlainLabel).update(
            "" if alarm is None else f"{alarm.code}: {render(alarm.message)}")

    def on_data_table_row_highlighted(self, event: DataTable.RowHighlighted) -> None:
        event.stop()
        self._show_detail()

    def action_ack(self) -> None:
        key = self.query_one(AlarmTable).selected_key
        if key is None:
            self.bench.notify(_("no alarm to acknowledge"))
            return
        self.bench.run_flow(self.bench.acknowledge(key), "ack_alarm")

    def action_ack_all(self) -> None:
        self.bench.run_flow(self.bench.acknowledge_all(), "ack_alarm")
