"""Dialogs for the other inputs a procedure awaits, and the resume chooser.

* ``override``: :class:`OverrideScreen`, the reason to save a fit that failed a check
  (required, one line of at most 500 characters: the engine's ``check_reason`` rules);
* ``activate``: :class:`ActivateScreen`, the calibration diff (``proposed`` =
  ``calibration_diff``): old and new coefficients side by side and what they mean at the
  current target -- flow, shaft speed, voltage -- then Activate or Keep current. When the
  diff has the fit (``fit``, ``calibration_save.fit_plot``) the dialog opens on its
  picture instead: the measured points with the fitted line(s) and the residuals
  (:mod:`app.tui.procedures.scatter`); ``v`` switches between the picture and the numbers;
* ``tachometer``: :class:`TachometerScreen`, the shaft speed read with a tachometer
  [r/min] > 0;
* ``confirm`` (an operator step: place the container, set the gate) uses the plain
  :class:`app.tui.dialogs.ConfirmScreen`.

Each dismisses with the input to send, ``{"kind", "data"}``, or ``None``.
:class:`ResumeScreen` lists recent aborted/failed procedure runs (or takes a typed id) and
dismisses with the run id.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from typing import Any

from rich.console import JustifyMethod
from rich.table import Table
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.content import Content
from textual.screen import ModalScreen
from textual.widgets import Button, ContentSwitcher, Input, OptionList, Static
from textual.widgets.option_list import Option

from app.engine.procedures.calibration_save import check_reason
from app.tui.plot import PlotView
from app.tui.procedures.model import RunRow
from app.tui.procedures.scatter import FitData, render_fit, render_residuals
from app.tui.state import fmt, subtable
from app.tui.widgets import PlainLabel

TACHOMETER_MAX_RPM = 1000.0
"""Largest tachometer reading the engine accepts [r/min]."""


Checker = Callable[[str], tuple[dict[str, Any] | None, str]]
"""A field's text -> ``(data to send, "")`` or ``(None, message)``."""


class _InputDialog(ModalScreen[dict[str, Any] | None]):
    """A prompt, one field, its message line, Send/Cancel; sends input ``kind``."""

    BINDINGS = [Binding("escape", "cancel", "Cancel", show=False)]
    TITLE_TEXT = ""
    LABEL = ""
    KIND = ""

    def __init__(self, awaiting: Mapping[str, Any], check: Checker) -> None:
        super().__init__(classes="dialog")
        self.awaiting = dict(awaiting)
        self.check = check

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog-box"):
            yield PlainLabel(self.TITLE_TEXT, classes="dialog-title")
            yield Static(Text(str(self.awaiting.get("prompt") or "")), classes="dialog-lines")
            with Horizontal(classes="form-row"):
                yield PlainLabel(self.LABEL, classes="form-label")
                yield Input(id="dialog-value", compact=True, classes="wide")
            yield Static("", id="dialog-feedback", classes="error")
            with Horizontal(classes="dialog-buttons"):
                yield Button(Content("Send ⏎"), id="send", variant="primary", compact=True)
                yield from self.extra_buttons()
                yield Button(Content("Cancel"), id="cancel", compact=True)

    def extra_buttons(self) -> ComposeResult:
        """Buttons between Send and Cancel (none here)."""
        yield from ()

    def on_mount(self) -> None:
        self.query_one("#dialog-value", Input).focus()

    def on_input_changed(self, event: Input.Changed) -> None:
        event.stop()
        _, message = self.check(event.value)
        self.query_one("#dialog-feedback", Static).update(message)

    def _send(self) -> None:
        data, message = self.check(self.query_one("#dialog-value", Input).value)
        if data is None:
            self.query_one("#dialog-feedback", Static).update(message)
            return
        for key in ("point_key", "repetition"):
            if self.awaiting.get(key) is not None:
                data[key] = self.awaiting[key]
        self.dismiss({"kind": self.KIND, "data": data})

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self._send()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "send":
            self._send()
        else:
            self.dismiss(None)

    def action_cancel(self) -> None:
        self.dismiss(None)


def check_override(text: str) -> tuple[dict[str, Any] | None, str]:
    """The override reason, checked like the engine (non-empty, one line, <= 500)."""
    try:
        return {"reason": check_reason({"reason": text})}, ""
    except ValueError as exc:
        return None, str(exc)


class OverrideScreen(_InputDialog):
    """The override reason (see module doc)."""

    TITLE_TEXT = "Override needed to save the calibration"
    LABEL = "Reason"
    KIND = "override"
    BINDINGS = [Binding("ctrl+r", "repeat", "Repeat the outliers", show=False)]

    def __init__(self, awaiting: Mapping[str, Any]) -> None:
        super().__init__(awaiting, check_override)

    @property
    def can_repeat(self) -> bool:
        """The procedure offers to catch and weigh the outlier point(s) again."""
        return "repeat" in (self.awaiting.get("accepts") or ())

    def extra_buttons(self) -> ComposeResult:
        if self.can_repeat:
            yield Button(Content("Repeat the point(s) ^r"), id="repeat", variant="warning",
                         compact=True)

    def action_repeat(self) -> None:
        if self.can_repeat:
            self.dismiss({"kind": "repeat", "data": {}})

    def on_button_pressed(self, event: Button.Pressed) -> None:
        # Textual also runs the base class's handler (Send/Cancel) unless prevented
        if event.button.id == "repeat":
            event.stop()
            event.prevent_default()
            self.action_repeat()


def check_tachometer(text: str) -> tuple[float | None, str]:
    """A typed tachometer reading [r/min]: ``(value, "")`` or ``(None, message)``."""
    allowed = f"(0, {TACHOMETER_MAX_RPM:g}] r/min"
    try:
        value = float(text.strip())
    except ValueError:
        return None, f"speed_rpm must be a number within {allowed}, got {text.strip()!r}"
    if not math.isfinite(value) or not 0.0 < value <= TACHOMETER_MAX_RPM:
        return None, f"speed_rpm must be within {allowed}, got {value:g} r/min"
    return value, ""


class TachometerScreen(_InputDialog):
    """The tachometer reading (see module doc)."""

    TITLE_TEXT = "Tachometer reading"
    LABEL = "Shaft speed [r/min]"
    KIND = "tachometer"

    def __init__(self, awaiting: Mapping[str, Any]) -> None:
        super().__init__(awaiting, _tachometer_data)


def _tachometer_data(text: str) -> tuple[dict[str, Any] | None, str]:
    value, message = check_tachometer(text)
    return ({"speed_rpm": value}, "") if value is not None else (None, message)


def check_reading(text: str, lo: float = -1.0, hi: float = 12.0, unit: str = "V"
                  ) -> tuple[float | None, str]:
    """A typed instrument reading (a voltmeter): ``(value, "")`` or ``(None, message)``,
    with the engine's range."""
    allowed = f"[{lo:g}, {hi:g}] {unit}"
    text = text.strip()
    if not text:
        return None, f"type the reading in {unit}, e.g. 2.5"
    if "," in text:
        return None, f"use a decimal point: {text.replace(',', '.')}, not {text}"
    try:
        value = float(text)
    except ValueError:
        return None, f"value must be a number within {allowed}, got {text!r}"
    if not math.isfinite(value) or not lo <= value <= hi:
        return None, f"value must be within {allowed}, got {value:g} {unit}"
    return value, ""


class ReadingScreen(_InputDialog):
    """An instrument reading the technician types (commissioning's voltmeter); the
    simulated bench proposes what its voltmeter reads."""

    TITLE_TEXT = "Instrument reading"
    KIND = "reading"

    def __init__(self, awaiting: Mapping[str, Any]) -> None:
        proposed = awaiting.get("proposed") or {}
        lo, hi = (proposed.get("range") or (-1.0, 12.0))[:2]
        unit = str(proposed.get("unit") or "V")
        self.LABEL = f"Reading [{unit}]"

        def data(text: str) -> tuple[dict[str, Any] | None, str]:
            value, message = check_reading(text, lo, hi, unit)
            return ({"value": value}, "") if value is not None else (None, message)
        if proposed.get("value") is not None and proposed.get("source"):
            awaiting = {**awaiting, "prompt": f"{awaiting.get('prompt') or ''}\n(proposed: "
                        f"the {proposed['source']} reads {proposed['value']:g} {unit})"}
        super().__init__(awaiting, data)
        self.initial = "" if proposed.get("value") is None else f"{proposed['value']:g}"

    def on_mount(self) -> None:
        field = self.query_one("#dialog-value", Input)
        field.value = self.initial
        field.focus()


class RepeatScreen(ModalScreen[dict[str, Any] | None]):
    """A failed step: repeat it, or record it as failed (Escape: decide later)."""

    BINDINGS = [Binding("r", "answer('repeat')", "Repeat", show=False),
                Binding("f", "answer('confirm')", "Record as failed", show=False),
                Binding("escape", "answer('')", "Later", show=False)]

    def __init__(self, awaiting: Mapping[str, Any]) -> None:
        super().__init__(classes="dialog")
        self.awaiting = dict(awaiting)

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog-box"):
            yield PlainLabel("The step did not pass", classes="dialog-title")
            yield Static(Text(str(self.awaiting.get("prompt") or "")), classes="dialog-lines")
            with Horizontal(classes="dialog-buttons"):
                yield Button(Content("Repeat [r]"), id="repeat", variant="warning",
                             compact=True)
                yield Button(Content("Record as failed [f]"), id="confirm", compact=True)

    def on_mount(self) -> None:
        self.query_one("#repeat", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.action_answer(str(event.button.id))

    def action_answer(self, kind: str) -> None:
        self.dismiss({"kind": kind, "data": {}} if kind else None)


def _num(value: Any, spec: str = ".4g") -> str:
    return fmt(value, spec) if isinstance(value, int | float) else "—"


def diff_table(diff: Mapping[str, Any]) -> Table:
    """The coefficients that change, old vs new, with the change (the unchanged ones are
    named in one last row)."""
    table = Table(box=None, pad_edge=False, show_edge=False, expand=False)
    columns: tuple[tuple[str, JustifyMethod], ...] = (
        ("coefficient", "left"), ("old", "right"), ("new", "right"), ("change", "right"),
        ("unit", "left"))
    for name, justify in columns:
        table.add_column(name, justify=justify)
    same = []
    for row in diff.get("coefficients") or ():
        if not isinstance(row, dict):
            continue
        if row.get("old") == row.get("new"):
            same.append(str(row.get("name")))
            continue
        pct = row.get("change_pct")
        change = _num(row.get("change"), "+.4g")
        if isinstance(pct, int | float):
            change += f" ({pct:+.1f} %)"
        table.add_row(Text(str(row.get("name")), style="bold"), _num(row.get("old")),
                      _num(row.get("new")), change, str(row.get("unit")))
    if same:
        table.caption = f"unchanged: {', '.join(same)}"
        table.caption_justify = "left"
    return table


def meaning_lines(diff: Mapping[str, Any]) -> list[str]:
    """What the change means at the current target: speed and voltage each calibration
    commands for it, and what the old settings actually deliver if the new one is right."""
    at = subtable(diff, "at")
    lines = [f"At the target {fmt(at.get('flow_g_min'), '.1f', 'g/min')} per motor, gate "
             f"{fmt(at.get('gate_mm'), 'g', 'mm')}:"]
    for label in ("old", "new"):
        point = subtable(diff, label)
        text = (f"  {label}: shaft {fmt(point.get('speed_rpm'), '.2f', 'r/min')}, "
                f"voltage {fmt(point.get('voltage_v'), '.3f', 'V')}")
        if point.get("reachable") is False:
            text += f" — NOT reachable: {point.get('reason')}"
        lines.append(text)
    delivered = diff.get("delivered_with_old_g_min")
    if isinstance(delivered, int | float):
        lines.append(f"  with the old calibration the rig delivers "
                     f"{delivered:.1f} g/min ({fmt(diff.get('delivered_error_pct'), '+.1f', '%')}"
                     " off the target), if the new one is right")
    return lines


def fit_summary(diff: Mapping[str, Any], fit: FitData) -> list[str]:
    """Two lines over the fit's picture: points, R², outliers (at which x); and the
    change at the target (voltage and shaft speed, old -> new)."""
    outliers = [f"{p.x:.4g} {fit.x.unit}".strip()
                + (f" ({p.group:g} {fit.group.unit})" if fit.group and p.group is not None
                   else "") for p in fit.points if p.outlier]
    first = (f"{len(fit.points)} points, R² {fmt(fit.r2, '.5f')}, "
             + (f"outlier(s) at {', '.join(outliers[:3])}" if outliers else "no outliers")
             + (f" and {len(outliers) - 3} more" if len(outliers) > 3 else ""))
    old, new = subtable(diff, "old"), subtable(diff, "new")
    second = (f"At the target: voltage {_num(old.get('voltage_v'), '.3f')} → "
              f"{_num(new.get('voltage_v'), '.3f')} V, shaft {_num(old.get('speed_rpm'), '.2f')}"
              f" → {_num(new.get('speed_rpm'), '.2f')} r/min")
    if new.get("reachable") is False:
        second += " (NOT reachable)"
    return [first, second]


class ActivateScreen(ModalScreen[dict[str, Any] | None]):
    """Activate a saved calibration or keep the current one (see module doc)."""

    BINDINGS = [
        Binding("a", "answer(True)", "Activate", show=False),
        Binding("k", "answer(False)", "Keep current", show=False),
        Binding("v", "switch_view", "Picture/numbers", show=False),
        Binding("escape", "cancel", "Later", show=False),
    ]

    def __init__(self, awaiting: Mapping[str, Any]) -> None:
        super().__init__(classes="dialog")
        self.awaiting = dict(awaiting)
        proposed = awaiting.get("proposed")
        self.diff: dict[str, Any] = proposed if isinstance(proposed, dict) else {}
        self.fit = FitData.from_payload(self.diff.get("fit"))

    def compose(self) -> ComposeResult:
        version = self.diff.get("version")
        fit = self.fit
        with Vertical(classes="dialog-box fit-box" if fit else "dialog-box"):
            yield PlainLabel(f"Activate calibration version {version}?", classes="dialog-title")
            with ContentSwitcher(initial="activate-fit" if fit else "activate-numbers",
                                 id="activate-views"):
                if fit is not None:
                    with Vertical(id="activate-fit"):
                        yield PlainLabel("\n".join(fit_summary(self.diff, fit)),
                                         id="activate-fit-summary")
                        yield PlotView(partial(render_fit, fit.points, x=fit.x, y=fit.y,
                                               group=fit.group), id="activate-fit-plot")
                        yield PlotView(partial(render_residuals, fit.points, x=fit.x, y=fit.y),
                                       id="activate-residual-plot")
                with VerticalScroll(id="activate-numbers", classes="dialog-lines"):
                    yield Static(Text(str(self.awaiting.get("prompt") or ""), style="dim"))
                    yield Static("\n".join(meaning_lines(self.diff)), id="activate-meaning")
                    yield Static(diff_table(self.diff), id="activate-diff")
            with Horizontal(classes="dialog-buttons"):
                if fit is not None:
                    yield Button(Content("Numbers [v]"), id="activate-view", compact=True)
                yield Button(Content("Activate [a]"), id="activate", variant="warning", compact=True)
                yield Button(Content("Keep current [k]"), id="keep", compact=True)

    def on_mount(self) -> None:
        self.query_one("#keep", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "activate-view":
            self.action_switch_view()
            return
        self.action_answer(event.button.id == "activate")

    def action_switch_view(self) -> None:
        """The fit's picture <-> the numbers (only when the diff has the fit)."""
        if self.fit is None:
            return
        views = self.query_one("#activate-views", ContentSwitcher)
        picture = views.current != "activate-fit"
        views.current = "activate-fit" if picture else "activate-numbers"
        self.query_one("#activate-view", Button).label = Content(
            "Numbers [v]" if picture else "Picture [v]")

    def action_answer(self, activate: bool) -> None:
        self.dismiss({"kind": "activate", "data": {"activate": activate}})

    def action_cancel(self) -> None:
        self.dismiss(None)


class ResumeScreen(ModalScreen[str | None]):
    """Choose an aborted/failed procedure run to resume, or type its id."""

    BINDINGS = [Binding("escape", "cancel", "Cancel", show=False)]

    def __init__(self, runs: Sequence[RunRow], note: str = "") -> None:
        super().__init__(classes="dialog")
        self.runs = list(runs)
        self.note = note

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog-box"):
            yield PlainLabel("Resume a procedure run", classes="dialog-title")
            if self.runs:
                yield OptionList(*[Option(f"{r.id}  {r.status}, {r.points} point(s)", id=r.id)
                                   for r in self.runs], id="resume-list")
            else:
                yield PlainLabel(self.note or "no aborted or failed procedure runs stored",
                                 classes="hint")
            with Horizontal(classes="form-row"):
                yield PlainLabel("or run id", classes="form-label")
                yield Input(id="resume-id", compact=True, classes="wide",
                            placeholder="constant-speed-20250101-…")
            yield Static("", id="resume-feedback", classes="error")
            yield PlainLabel("Enter resumes the highlighted/typed run, Escape cancels",
                             classes="hint")

    def on_mount(self) -> None:
        if self.runs:
            options = self.query_one("#resume-list", OptionList)
            options.highlighted = 0
            options.focus()
        else:
            self.query_one("#resume-id", Input).focus()

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        event.stop()
        self.dismiss(event.option.id)

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        run_id = event.value.strip()
        if not run_id:
            self.query_one("#resume-feedback", Static).update(
                "run id must not be empty (see fertibench history)")
            return
        self.dismiss(run_id)

    def action_cancel(self) -> None:
        self.dismiss(None)
