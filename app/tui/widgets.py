"""Shared widgets: the status bar, a readings panel, the alarm table and device states.

Everything carries its meaning in text (``ALARMS 2``, ``LOST``, ``FAULT``, ``NEW``), so
the screens read the same without colour; colour only repeats it.
"""

from __future__ import annotations

from collections.abc import Sequence

from rich.text import Text
from textual.widgets import DataTable, Label, Static

from app.tui.state import Alarm, BenchState, fmt


def short_run_id(run_id: object) -> str:
    """The distinguishing tail of a run id (``manual-20251212-081500-ab12`` ->
    ``081500-ab12``: time of day and random suffix; the mode is shown beside it)."""
    if run_id is None:
        return "—"
    text = str(run_id)
    parts = text.split("-")
    return "-".join(parts[-2:]) if len(parts) >= 4 else text


def time_scale_text(scale: object, held: bool = False) -> str:
    """``×10``, ``×0.5``, ``×max`` (``paused`` appended while the clock waits for the
    operator); ``""`` in real time or when unknown."""
    if scale == "max":
        text = "×max"
    elif isinstance(scale, int | float) and not isinstance(scale, bool) and scale != 1:
        text = f"×{scale:g}"
    else:
        return ""
    return f"{text} paused" if held else text


def commissioning_part(info: object, compact: bool = False, connected: bool = True
                       ) -> tuple[str, str] | None:
    """The commissioning item: on a real bench always (``NOT COMMISSIONED``, compact
    ``UNCOMMISSIONED``, and a failed one as alerts: runs are refused); on the simulated
    bench (never gated) only once commissioned, and not when the bar is compacted; none
    while the engine is not connected (what it said may be stale)."""
    if not isinstance(info, dict) or not connected:
        return None
    state, simulated = info.get("state"), bool(info.get("simulated"))
    if simulated and compact:
        return None
    if info.get("in_progress"):
        return ("commissioning…", "bold")
    if state == "passed":
        return ("commissioned", "")
    if state == "overridden":
        return ("overridden" if compact else "commission overridden", "bold reverse yellow")
    if simulated:
        return ("commission failed", "") if state == "failed" else None
    if state == "failed":
        return ("UNCOMMISSIONED" if compact else "COMMISSIONING FAILED", "bold reverse red")
    return ("UNCOMMISSIONED" if compact else "NOT COMMISSIONED", "bold reverse red")


def status_parts(state: BenchState, compact: bool = False) -> list[tuple[str, str]]:
    """The status bar's items as ``(text, style)``: rig, mode, the time scale (not in
    real time; ``paused``, compact ``‖``, while the clock waits for the operator), engine
    link, devices, commissioning (:func:`commissioning_part`), open alarm count, run id
    and who holds control (``compact``: shorter
    words, engine and devices in one item when both are fine)."""
    alert = "bold reverse red"
    sim = " sim" if state.get("simulated") else ""
    rig = f"{state.rig[:4] if compact else state.rig}{sim}"
    mode = (state.mode or "?").upper()
    parts = [(rig, "bold"), (mode, "bold reverse green" if state.running else "bold")]
    held = bool(state.get("clock_held"))
    pace = time_scale_text(state.get("time_scale"), held and not compact)
    if pace:  # a bench that is not in real time says so on every screen
        parts.append((f"{pace} ‖" if compact and held else pace, "bold reverse yellow"))
    devices = state.devices()
    bad = [n for n, d in devices.items() if not (isinstance(d, dict) and d.get("ok"))]
    if compact and state.connected and devices and not bad:
        parts.append(("eng/dev ok", ""))
    else:
        if state.connected:
            parts.append(("eng ok", ""))
        else:
            parts.append((f"eng {state.connection_note}", alert))
        if not devices:
            parts.append(("dev ?", ""))
        elif bad:
            parts.append((f"dev FAULT {len(bad)}/{len(devices)}", alert))
        else:
            parts.append(("dev ok", ""))
    commissioning = commissioning_part(state.get("commissioning"), compact,
                                       state.connected)
    if commissioning is not None:
        parts.append(commissioning)
    count = state.alarms_active
    parts.append((f"ALARMS {count}", alert) if count else ("no alarms", ""))
    parts.append((f"run {short_run_id(state.get('run_id'))}", ""))
    control = state.control_text
    if compact and state.controller is not None and not state.have_control:
        control = f"#{state.controller}"
    parts.append((f"ctl {control}", ""))
    return parts


def status_text(state: BenchState, width: int = 80) -> Text:
    """One line of :func:`status_parts` separated by ``│``, compacted to fit ``width``."""
    def fits(parts: list[tuple[str, str]]) -> bool:
        return sum(len(p) + 3 for p, _ in parts) - 1 <= width

    for compact in (False, True):
        parts = status_parts(state, compact)
        if fits(parts):
            break
    else:  # still too wide: the longest mode word shortened last
        parts = [("PROC" if p == "PROCEDURE" else p, style) for p, style in parts]
    text = Text(no_wrap=True, overflow="ellipsis")
    for i, (part, style) in enumerate(parts):
        if i:
            text.append("│", style="dim")
        text.append(f" {part} ", style=style)
    return text


class StatusBar(Static):
    """The top line of every screen (see :func:`status_text`)."""

    def show(self, state: BenchState) -> None:
        self.update(status_text(state, self.size.width or 80))


class Readings(Static):
    """A column of ``label  value`` lines; values are preformatted strings."""

    def __init__(self, label_width: int = 18, *, id: str | None = None,
                 classes: str | None = None) -> None:
        super().__init__(id=id, classes=classes)
        self.label_width = label_width
        self._last: tuple[tuple[str, str], ...] = ()

    def show(self, rows: Sequence[tuple[str, str]]) -> None:
        """Replace the lines (no redraw when nothing changed)."""
        rows = tuple(rows)
        if rows == self._last:
            return
        self._last = rows
        text = Text(no_wrap=True, overflow="ellipsis")
        for i, (label, value) in enumerate(rows):
            if i:
                text.append("\n")
            text.append(f"{label:<{self.label_width}} ", style="dim" if label else "")
            text.append(value, style="bold")
        self.update(text)


def _alarm_time(alarm: Alarm) -> str:
    return fmt(alarm.time_s, ".1f")


class AlarmTable(DataTable):
    """Alarm list: state (``NEW``/``ack``), time [s, engine clock], severity, code,
    message. Row keys are :attr:`Alarm.key`; rebuilt only when the list changed."""

    def __init__(self, *, id: str | None = None, classes: str | None = None) -> None:
        super().__init__(id=id, classes=classes, cursor_type="row", zebra_stripes=False)
        self._signature: tuple = ()

    def on_mount(self) -> None:
        self.add_column("state", key="state", width=5)
        self.add_column("t s", key="t", width=7)
        self.add_column("sev", key="sev", width=4)
        self.add_column("code", key="code", width=14)
        self.add_column("message", key="message")

    def show(self, state: BenchState) -> None:
        alarms = state.sorted_alarms()
        signature = tuple((a.key, a.acknowledged, a.message) for a in alarms)
        if signature == self._signature:
            return
        self._signature = signature
        selected = self.selected_key
        self.clear()
        for alarm in alarms:
            new = not alarm.acknowledged
            style = "bold" if new else "dim"
            self.add_row(Text("NEW" if new else "ack", style=("bold reverse red" if new and
                                                                 alarm.severity == "stop"
                                                                 else style)),
                         Text(_alarm_time(alarm), style=style),
                         Text("STOP" if alarm.severity == "stop" else "warn", style=style),
                         Text(alarm.code, style=style),
                         Text(alarm.message, style=style), key=alarm.key)
        if selected is not None and selected in {a.key for a in alarms}:
            self.move_cursor(row=self.get_row_index(selected))

    @property
    def selected_key(self) -> str | None:
        """Key of the highlighted row, or ``None`` for an empty table."""
        if not self.row_count:
            return None
        try:
            return self.coordinate_to_cell_key(self.cursor_coordinate).row_key.value
        except Exception:  # cursor outside the rows after a rebuild
            return None


def device_text(state: BenchState) -> Text:
    """Every device as ``name ok`` or ``name FAULT: error`` on one or more lines."""
    text = Text()
    devices = state.devices()
    if not devices:
        text.append("devices: no report yet", style="dim")
        return text
    text.append("devices: ", style="dim")
    for i, (name, info) in enumerate(sorted(devices.items())):
        if i:
            text.append("  ")
        ok = isinstance(info, dict) and bool(info.get("ok"))
        if ok:
            text.append(f"{name} ok")
        else:
            error = info.get("error") if isinstance(info, dict) else None
            text.append(f"{name} FAULT", style="bold reverse red")
            if error:
                text.append(f": {error}")
    return text


class PlainLabel(Label):
    """A ``Label`` whose text is never parsed as markup: units like ``[kg/h]`` and the
    engine's messages are shown exactly as written."""

    def __init__(self, content: str | Text = "", *, id: str | None = None,
                 classes: str | None = None) -> None:
        super().__init__(content, id=id, classes=classes, markup=False)
