"""Dialogs for the other inputs a procedure awaits, and the resume chooser.

* ``override``: :class:`OverrideScreen`, the reason to save a fit that failed a check
  (required, one line of at most 500 characters: the engine's ``check_reason`` rules);
* ``activate``: :class:`app.tui.procedures.activate.ActivateScreen` (the calibration
  diff; re-exported here);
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
from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.content import Content
from textual.screen import ModalScreen
from textual.widgets import Button, Input, OptionList, Static
from textual.widgets.option_list import Option

from app.engine.procedures.calibration_save import check_reason
from app.i18n import N_, _, field, render
from app.tui.i18n import TranslatedBindings
from app.tui.procedures.model import RunRow
from app.tui.procedures.options import word
from app.tui.widgets import PlainLabel

TACHOMETER_MAX_RPM = 1000.0
"""Largest tachometer reading the engine accepts [r/min]."""


Checker = Callable[[str], tuple[dict[str, Any] | None, str]]
"""A field's text -> ``(data to send, "")`` or ``(None, message)``."""


class _InputDialog(TranslatedBindings, ModalScreen[dict[str, Any] | None]):
    """A prompt, one field, its message line, Send/Cancel; sends input ``kind``.
    ``TITLE_TEXT`` and ``LABEL`` are English (marked ``N_``), shown translated."""

    BINDINGS = [Binding("escape", "cancel", N_("Cancel"), show=False)]
    TITLE_TEXT = ""
    LABEL = ""
    KIND = ""

    def __init__(self, awaiting: Mapping[str, Any], check: Checker) -> None:
        super().__init__(classes="dialog")
        self.awaiting = dict(awaiting)
        self.check = check

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog-box"):
            yield PlainLabel(_(self.TITLE_TEXT) if self.TITLE_TEXT else "",
                             classes="dialog-title")
            yield Static(Text(self.prompt_text()), classes="dialog-lines")
            with Horizontal(classes="form-row"):
                yield PlainLabel(self.label_text(), classes="form-label")
                yield Input(id="dialog-value", compact=True, classes="wide")
            yield Static("", id="dialog-feedback", classes="error")
            with Horizontal(classes="dialog-buttons"):
                yield Button(Content(_("Send ⏎")), id="send", variant="primary", compact=True)
                yield from self.extra_buttons()
                yield Button(Content(_("Cancel")), id="cancel", compact=True)

    def prompt_text(self) -> str:
        """The request's prompt in the client's language (as sent without its code)."""
        return field(self.awaiting, "prompt")

    def label_text(self) -> str:
        return _(self.LABEL) if self.LABEL else ""  # _(""): the catalog's header

    def extra_buttons(self) -> ComposeResult:
        """Buttons between Send and Cancel (none here)."""
        yield from ()

    def on_mount(self) -> None:
        self.query_one("#dialog-value", Input).focus()

    def on_input_changed(self, event: Input.Changed) -> None:
        event.stop()
        __, message = self.check(event.value)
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
        return None, render(exc)


class OverrideScreen(_InputDialog):
    """The override reason (see module doc)."""

    TITLE_TEXT = N_("Override needed to save the calibration")
    LABEL = N_("Reason")
    KIND = "override"
    BINDINGS = [Binding("ctrl+r", "repeat", N_("Repeat the outliers"), show=False)]

    def __init__(self, awaiting: Mapping[str, Any]) -> None:
        super().__init__(awaiting, check_override)

    @property
    def can_repeat(self) -> bool:
        """The procedure offers to catch and weigh the outlier point(s) again."""
        return "repeat" in (self.awaiting.get("accepts") or ())

    def extra_buttons(self) -> ComposeResult:
        if self.can_repeat:
            yield Button(Content(_("Repeat the point(s) ^r")), id="repeat", variant="warning",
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
        return None, _("speed_rpm must be a number within {allowed}, got {text!r}").format(
            allowed=allowed, text=text.strip())
    if not math.isfinite(value) or not 0.0 < value <= TACHOMETER_MAX_RPM:
        return None, _("speed_rpm must be within {allowed}, got {value:g} r/min").format(
            allowed=allowed, value=value)
    return value, ""


class TachometerScreen(_InputDialog):
    """The tachometer reading (see module doc)."""

    TITLE_TEXT = N_("Tachometer reading")
    LABEL = N_("Shaft speed [r/min]")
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
        return None, _("type the reading in {unit}, e.g. 2.5").format(unit=unit)
    if "," in text:
        return None, _("use a decimal point: {fixed}, not {text}").format(
            fixed=text.replace(",", "."), text=text)
    try:
        value = float(text)
    except ValueError:
        return None, _("value must be a number within {allowed}, got {text!r}").format(
            allowed=allowed, text=text)
    if not math.isfinite(value) or not lo <= value <= hi:
        return None, _("value must be within {allowed}, got {value:g} {unit}").format(
            allowed=allowed, value=value, unit=unit)
    return value, ""


class ReadingScreen(_InputDialog):
    """An instrument reading the technician types (commissioning's voltmeter); the
    simulated bench proposes what its voltmeter reads."""

    TITLE_TEXT = N_("Instrument reading")
    KIND = "reading"

    def __init__(self, awaiting: Mapping[str, Any]) -> None:
        proposed = awaiting.get("proposed") or {}
        lo, hi = (proposed.get("range") or (-1.0, 12.0))[:2]
        self.unit = unit = str(proposed.get("unit") or "V")

        def data(text: str) -> tuple[dict[str, Any] | None, str]:
            value, message = check_reading(text, lo, hi, unit)
            return ({"value": value}, "") if value is not None else (None, message)
        super().__init__(awaiting, data)
        self.proposed = proposed
        self.initial = "" if proposed.get("value") is None else f"{proposed['value']:g}"

    def label_text(self) -> str:
        return _("Reading [{unit}]").format(unit=self.unit)

    def prompt_text(self) -> str:
        """The prompt, and what the simulated bench's instrument reads (proposed)."""
        prompt, proposed = super().prompt_text(), self.proposed
        if proposed.get("value") is None or not proposed.get("source"):
            return prompt
        return prompt + "\n" + _("(proposed: the {source} reads {value:g} {unit})").format(
            source=word(proposed["source"]), value=proposed["value"], unit=self.unit)

    def on_mount(self) -> None:
        field = self.query_one("#dialog-value", Input)
        field.value = self.initial
        field.focus()


class RepeatScreen(TranslatedBindings, ModalScreen[dict[str, Any] | None]):
    """A failed step: repeat it, or record it as failed (Escape: decide later)."""

    BINDINGS = [Binding("r", "answer('repeat')", N_("Repeat"), show=False),
                Binding("f", "answer('confirm')", N_("Record as failed"), show=False),
                Binding("escape", "answer('')", N_("Later"), show=False)]

    def __init__(self, awaiting: Mapping[str, Any]) -> None:
        super().__init__(classes="dialog")
        self.awaiting = dict(awaiting)

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog-box"):
            yield PlainLabel(_("The step did not pass"), classes="dialog-title")
            yield Static(Text(field(self.awaiting, "prompt")), classes="dialog-lines")
            with Horizontal(classes="dialog-buttons"):
                yield Button(Content(_("Repeat [r]")), id="repeat", variant="warning",
                             compact=True)
                yield Button(Content(_("Record as failed [f]")), id="confirm", compact=True)

    def on_mount(self) -> None:
        self.query_one("#repeat", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.action_answer(str(event.button.id))

    def action_answer(self, kind: str) -> None:
        self.dismiss({"kind": kind, "data": {}} if kind else None)


class ResumeScreen(TranslatedBindings, ModalScreen[str | None]):
    """Choose an aborted/failed procedure run to resume, or type its id."""

    BINDINGS = [Binding("escape", "cancel", N_("Cancel"), show=False)]

    def __init__(self, runs: Sequence[RunRow], note: str = "") -> None:
        super().__init__(classes="dialog")
        self.runs = list(runs)
        self.note = note

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog-box"):
            yield PlainLabel(_("Resume a procedure run"), classes="dialog-title")
            if self.runs:
                yield OptionList(*[Option(_("{run_id}  {status}, {points} point(s)").format(
                    run_id=r.id, status=word(r.status), points=r.points), id=r.id)
                                   for r in self.runs], id="resume-list")
            else:
                yield PlainLabel(self.note or _("no aborted or failed procedure runs stored"),
                                 classes="hint")
            with Horizontal(classes="form-row"):
                yield PlainLabel(_("or run id"), classes="form-label")
                yield Input(id="resume-id", compact=True, classes="wide",
                            placeholder="constant-speed-20250101-…")
            yield Static("", id="resume-feedback", classes="error")
            yield PlainLabel(_("Enter resumes the highlighted/typed run, Escape cancels"),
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
                _("run id must not be empty (see fertibench history)"))
            return
        self.dismiss(run_id)

    def action_cancel(self) -> None:
        self.dismiss(None)
