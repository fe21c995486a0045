"""Modal dialogs: confirm (with a list of lines, e.g. a parameter diff), quit, prompt,
and the segment editor of the gain schedule. All are keyboard-first (Enter/Escape and a
letter per button) and dismiss with their result. Their texts are shown in the current
language: a question and button words given in English (marked with ``N_``) are
translated when the dialog is composed; lines (a diff) are shown as given."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.content import Content
from textual.screen import ModalScreen
from textual.validation import ValidationResult, Validator
from textual.widgets import Button, Input, Label, Static

from app.engine._checks import person_text
from app.i18n import N_, _, render
from app.tui.i18n import TranslatedBindings
from app.tui.widgets import PlainLabel, mode_name
from control.pid import PIDGains
from control.schedule import GainSegment


class ConfirmScreen(TranslatedBindings, ModalScreen[bool]):
    """Yes/no question; ``lines`` are shown under the question (one per line)."""

    BINDINGS = [
        Binding("y", "answer(True)", N_("Yes"), show=False),
        Binding("n,escape", "answer(False)", N_("No"), show=False),
    ]

    def __init__(self, question: str, lines: Sequence[str] = (), *, yes: str = N_("Yes"),
                 no: str = N_("No")) -> None:
        super().__init__(classes="dialog")
        self.question = question
        self.lines = list(lines)
        self.yes = yes
        self.no = no

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog-box"):
            yield PlainLabel(_(self.question), classes="dialog-title")
            if self.lines:
                with VerticalScroll(classes="dialog-lines"):
                    yield Static("\n".join(self.lines), id="confirm-lines")
            with Horizontal(classes="dialog-buttons"):
                yield Button(Content(f"{_(self.yes)} [y]"), id="yes", variant="warning")
                yield Button(Content(f"{_(self.no)} [n]"), id="no")

    def on_mount(self) -> None:
        self.query_one("#no", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.dismiss(event.button.id == "yes")

    def action_answer(self, value: bool) -> None:
        self.dismiss(value)


class QuitScreen(TranslatedBindings, ModalScreen[str | None]):
    """Closing while a run is active: ``"stop"`` the bench, ``"leave"`` it running, or
    ``None`` to stay."""

    BINDINGS = [
        Binding("s", "choose('stop')", N_("Stop bench"), show=False),
        Binding("l", "choose('leave')", N_("Leave running"), show=False),
        Binding("escape,c", "choose(None)", N_("Cancel"), show=False),
    ]

    def __init__(self, mode: str, run_id: Any) -> None:
        super().__init__(classes="dialog")
        self.mode = mode
        self.run_id = run_id

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog-box"):
            yield PlainLabel(_("Run {run_id} is active (mode {mode}).").format(
                run_id=self.run_id, mode=mode_name(self.mode)), classes="dialog-title")
            yield Static(_("Stop the bench (safe state) before closing, or leave the engine "
                           "running and reattach later with `fertibench attach`?"))
            with Horizontal(classes="dialog-buttons"):
                yield Button(Content(_("Stop bench [s]")), id="stop", variant="error")
                yield Button(Content(_("Leave running [l]")), id="leave", variant="warning")
                yield Button(Content(_("Cancel [c]")), id="cancel")

    def on_mount(self) -> None:
        self.query_one("#cancel", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.dismiss(None if event.button.id == "cancel" else event.button.id)

    def action_choose(self, choice: str | None) -> None:
        self.dismiss(choice)


class PeopleScreen(TranslatedBindings, ModalScreen[tuple[str, str] | None]):
    """Who runs the test and on which fertilizer, asked at a procedure's start (the run
    and its report record them); prefilled with the last values. Enter accepts, Tab
    moves between the two fields, Escape cancels (``None``). Each field is checked with
    the engine's rule as typed (at most 80 printable characters; empty = not recorded)."""

    BINDINGS = [Binding("escape", "cancel", N_("Cancel"), show=False)]

    def __init__(self, title: str, operator: str = "", material: str = "", *,
                 ask_material: bool = True) -> None:
        """``ask_material=False``: the operator only (a commissioning tests no
        fertilizer; the material is then not recorded)."""
        super().__init__(classes="dialog")
        self.title_text = title
        self.operator = operator
        self.material = material if ask_material else ""
        self.ask_material = ask_material

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog-box"):
            yield PlainLabel(_(self.title_text), classes="dialog-title")
            with Horizontal(classes="form-row"):
                yield PlainLabel(_("Operator"), classes="opt-label")
                yield Input(self.operator, placeholder=_("name (recorded in the report)"),
                            id="people-operator", compact=True)
            if self.ask_material:
                with Horizontal(classes="form-row"):
                    yield PlainLabel(_("Material"), classes="opt-label")
                    yield Input(self.material, placeholder=_("fertilizer, e.g. urea 46 %"),
                                id="people-material", compact=True)
            yield PlainLabel("", id="people-error", classes="hint")
            yield PlainLabel(_("Enter to go on, Tab to the other field, Escape to cancel")
                             if self.ask_material else _("Enter to go on, Escape to cancel"),
                             classes="hint")

    def _values(self) -> tuple[str, str] | None:
        try:
            material = (self.query_one("#people-material", Input).value
                        if self.ask_material else "")
            return (person_text(_("operator"),
                                self.query_one("#people-operator", Input).value),
                    person_text(_("material"), material))
        except ValueError as exc:
            self.query_one("#people-error", PlainLabel).update(render(exc))
            return None

    def on_input_changed(self, event: Input.Changed) -> None:
        event.stop()
        self.query_one("#people-error", PlainLabel).update("")
        self._values()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        values = self._values()
        if values is not None:
            self.dismiss(values)

    def action_cancel(self) -> None:
        self.dismiss(None)


class PromptScreen(TranslatedBindings, ModalScreen[str | None]):
    """One line of text (e.g. a file path); ``None`` on Escape."""

    BINDINGS = [Binding("escape", "cancel", N_("Cancel"), show=False)]

    def __init__(self, question: str, value: str = "", placeholder: str = "") -> None:
        super().__init__(classes="dialog")
        self.question = question
        self.value = value
        self.placeholder = placeholder

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog-box"):
            yield PlainLabel(_(self.question), classes="dialog-title")
            yield Input(self.value, placeholder=self.placeholder, id="prompt")
            yield PlainLabel(_("Enter to accept, Escape to cancel"), classes="hint")

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self.dismiss(event.value.strip() or None)

    def action_cancel(self) -> None:
        self.dismiss(None)


_SEGMENT_FIELDS = (
    ("low", N_("Low"), "{unit}"),
    ("high", N_("High"), "{unit}"),
    ("kp", "Kp", "{kp}"),
    ("ki_per_s", "Ki", "{ki}"),
    ("kd_s", "Kd", "{kd}"),
    ("reference_rpm", N_("Reference"), N_("r/min (blank: none)")),
    ("correction", N_("Correction"), N_("0.01-1, predictive (blank: none)")),
)
_OPTIONAL = {"reference_rpm", "correction"}


class _NonNegative(Validator):
    def __init__(self, name: str, optional: bool = False) -> None:
        super().__init__()
        self.name = name
        self.optional = optional

    def validate(self, value: str) -> ValidationResult:
        if self.optional and not value.strip():
            return self.success()
        try:
            number = float(value)
        except ValueError:
            return self.failure(_("{name} must be a number, got {value!r}").format(
                name=self.name, value=value))
        if not number >= 0.0 or number == float("inf"):
            return self.failure(_("{name} must be a finite number >= 0, got {value!r}").format(
                name=self.name, value=value))
        return self.success()


class SegmentEditScreen(TranslatedBindings, ModalScreen[dict[str, Any] | None]):
    """Edit one schedule row (``low, high, kp, ki_per_s, kd_s, reference_rpm`` and the
    predictive controller's ``correction``).

    ``units``: ``{unit, kp, ki, kd}`` texts for the labels. Returns the row, or ``None``.
    The row is checked as a ``GainSegment`` (low < high, gains >= 0); contiguity with the
    neighbours is checked with the whole table before Apply.
    """

    BINDINGS = [Binding("escape", "cancel", N_("Cancel"), show=False)]

    def __init__(self, index: int, row: dict[str, Any], units: dict[str, str]) -> None:
        super().__init__(classes="dialog")
        self.index = index
        self.row = row
        self.units = units

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog-box"):
            yield PlainLabel(_("Segment {number}").format(number=self.index + 1),
                             classes="dialog-title")
            for key, label, unit in _SEGMENT_FIELDS:
                value = self.row.get(key)
                with Horizontal(classes="seg-row"):
                    yield PlainLabel(f"{_(label)} [{_(unit).format(**self.units)}]",
                                     classes="seg-label")
                    yield Input("" if value is None else f"{value:g}", id=f"seg-{key}",
                                validators=[_NonNegative(key, key in _OPTIONAL)],
                                classes="seg-input")
            yield PlainLabel("", id="seg-error", classes="error")
            with Horizontal(classes="dialog-buttons"):
                yield Button(Content(_("OK")), id="ok", variant="primary")
                yield Button(Content(_("Cancel")), id="cancel")

    def _collect(self) -> dict[str, Any] | str:
        row: dict[str, Any] = {}
        for key, _label, _unit in _SEGMENT_FIELDS:
            widget = self.query_one(f"#seg-{key}", Input)
            result = widget.validate(widget.value)
            if result is not None and not result.is_valid:
                return result.failure_descriptions[0]
            if widget.value.strip():
                row[key] = float(widget.value)
        try:
            GainSegment(row["low"], row["high"],
                        PIDGains(row["kp"], row.get("ki_per_s", 0.0), row.get("kd_s", 0.0)),
                        row.get("reference_rpm"), row.get("correction"))
        except KeyError as exc:
            return _("{name} is required").format(name=exc.args[0])
        except ValueError as exc:
            return render(exc)
        return row

    def _finish(self) -> None:
        row = self._collect()
        if isinstance(row, str):
            self.query_one("#seg-error", Label).update(row)
            return
        self.dismiss(row)

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self._finish()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "ok":
            self._finish()
        else:
            self.dismiss(None)

    def action_cancel(self) -> None:
        self.dismiss(None)
