"""The gain-schedule part of the Parameters page: an editable segment table.

Rows are ``[low, high]`` in the schedule's key unit (V or r/min), ``kp`` and the
per-second ``ki_per_s`` [1/s] and ``kd_s`` [s] gains (PIDGains), the reference speed
[r/min] a row was tuned at ("ref") and the predictive controller's edge correction gain
("corr"). Enter on a row edits it; Ctrl+O loads a ``fertibench tune
--out`` TOML. Edits stay here until the page's Apply sends them.
"""

from __future__ import annotations

import copy
from typing import Any

from rich.cells import cell_len
from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.content import Content
from textual.message import Message
from textual.widgets import Button, DataTable, Label

from app.i18n import N_, _, render
from app.tui.dialogs import PromptScreen, SegmentEditScreen
from app.tui.fields import (
    check_schedule,
    load_schedule_file,
    same_schedule,
    schedule_rows,
)
from app.tui.widgets import PlainLabel

KEY_UNITS = {"voltage_v": "V", "speed_rpm": "r/min"}
#: The schedule's key as the page names it (English: the config's own name).
KEY_NAMES = {"voltage_v": N_("voltage_v"), "speed_rpm": N_("speed_rpm")}


class ScheduleEditor(Vertical):
    """Pending copy of the engine's schedule; posts ``Edited`` after every change."""

    class Edited(Message):
        """The pending schedule changed (edit or load)."""

    def __init__(self, *, id: str | None = None) -> None:
        super().__init__(id=id)
        self.engine: dict[str, Any] = {}
        self.pending: dict[str, Any] = {}
        self.gain_units = {"kp": "V/(r/min)", "ki": "1/s × kp", "kd": "s × kp"}

    def compose(self) -> ComposeResult:
        yield PlainLabel("", id="schedule-key", classes="hint")
        yield DataTable(id="schedule-table", cursor_type="row", zebra_stripes=False)
        with Horizontal(classes="buttons"):
            yield Button(Content(_("Edit row [Enter]")), id="schedule-edit", compact=True)
            yield Button(Content(_("Load file [ctrl+o]")), id="schedule-load", compact=True)
        yield PlainLabel("", id="schedule-status", classes="message")

    def on_mount(self) -> None:
        table = self.query_one(DataTable)
        for label, width in (("#", 2), (_("low"), 5), (_("high"), 5), ("kp", 7),
                             ("ki 1/s", 7), ("kd s", 7), (_("ref"), 5), (_("corr"), 6),
                             ("", max(7, cell_len(_("edited"))))):
            table.add_column(label, width=width)

    @property
    def unit(self) -> str:
        return KEY_UNITS.get(str(self.pending.get("key")), "")

    @property
    def dirty(self) -> bool:
        return bool(self.pending) and not same_schedule(self.pending, self.engine)

    @property
    def error(self) -> str | None:
        return check_schedule(self.pending) if self.pending else None

    def set_engine(self, schedule: dict[str, Any], keep_edits: bool) -> None:
        """The engine's schedule; replaces the pending copy unless it holds edits."""
        self.engine = copy.deepcopy(schedule) if isinstance(schedule, dict) else {}
        if not (keep_edits and self.dirty):
            self.pending = copy.deepcopy(self.engine)
        self._redraw()

    def revert(self) -> None:
        self.pending = copy.deepcopy(self.engine)
        self._redraw()
        self.post_message(self.Edited())

    def _redraw(self) -> None:
        table = self.query_one(DataTable)
        cursor = table.cursor_row
        table.clear()
        engine_rows = schedule_rows(self.engine)
        for i, row in enumerate(schedule_rows(self.pending)):
            changed = i >= len(engine_rows) or engine_rows[i] != row
            ref, corr = row.get("reference_rpm"), row.get("correction")
            table.add_row(str(i + 1), f"{row.get('low', 0):g}", f"{row.get('high', 0):g}",
                          f"{row.get('kp', 0):.4g}", f"{row.get('ki_per_s', 0):.4g}",
                          f"{row.get('kd_s', 0):.4g}", "—" if ref is None else f"{ref:g}",
                          "—" if corr is None else f"{corr:.3g}",
                          Text(_("edited"), style="bold") if changed else "")
        if table.row_count:
            table.move_cursor(row=min(cursor, table.row_count - 1))
        key = self.pending.get("key")
        self.query_one("#schedule-key", Label).update(
            _("key {key} (segments in {unit})").format(
                key=_(KEY_NAMES[key]) if key in KEY_NAMES else key, unit=self.unit) if key
            else _("no schedule reported"))
        error = self.error
        self.query_one("#schedule-status", Label).update(
            Text(f"✗ {render(error)}", style="bold") if error else
            (_("edited, not applied") if self.dirty else ""))

    # -- editing -------------------------------------------------------------------------

    def edit_selected(self) -> None:
        rows = schedule_rows(self.pending)
        table = self.query_one(DataTable)
        if not rows:
            self.app.notify(_("no schedule rows to edit"), severity="warning")
            return
        index = min(table.cursor_row, len(rows) - 1)
        units = {"unit": self.unit or "?", "kp": self.gain_units["kp"],
                 "ki": self.gain_units["ki"], "kd": self.gain_units["kd"]}
        self.app.push_screen(SegmentEditScreen(index, rows[index], units),
                             callback=lambda row: self._edited(index, row))

    def _edited(self, index: int, row: dict[str, Any] | None) -> None:
        if row is None:
            return
        rows = schedule_rows(self.pending)
        rows[index] = row
        self.pending = {"key": self.pending.get("key", "voltage_v"), "segments": rows}
        self._redraw()
        self.post_message(self.Edited())

    def load_file(self) -> None:
        self.app.push_screen(PromptScreen(_("Load gain schedule (TOML from fertibench tune "
                                            "--out)"), placeholder="path/to/schedule.toml"),
                             callback=self._load)

    def _load(self, path: str | None) -> None:
        if not path:
            return
        try:
            self.pending = load_schedule_file(path)
        except ValueError as exc:
            self.query_one("#schedule-status", Label).update(Text(f"✗ {render(exc)}",
                                                                  style="bold"))
            self.app.notify(render(exc), title=_("schedule not loaded"), severity="error",
                            markup=False)
            return
        self._redraw()
        self.query_one("#schedule-status", Label).update(
            _("loaded {count} segments from {path}; Apply to send").format(
                count=len(self.pending["segments"]), path=path))
        self.post_message(self.Edited())

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        event.stop()
        self.edit_selected()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "schedule-edit":
            self.edit_selected()
        elif event.button.id == "schedule-load":
            self.load_file()
