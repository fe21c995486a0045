"""The weigh-scale entry form: the catch mass a procedure awaits (a ``weight`` input).

Validated as typed with the engine's own rules and messages
(``app.engine.procedures.weighing.validate_weight``): a positive, finite number in the
unit shown (g or kg, decimal point), at most the scale's capacity; a mass more than
±50 % off the expected one is plausible only as a slip (g vs kg, a spilled catch), so
the form shows the warning and sends it only after a second, explicit confirmation
(``confirm: true``). Once a mass is acceptable the form previews the precision
θ = 100·(1 − |G1 − G2| / G2) (G1 the typed mass, G2 the expected one) and the
deviation |G1 − G2| / G2 · 100 [%] -- against G2 like θ, as G17 does (the earlier
"error" divided by G1, so 2409 g against 240.9 g read θ −800 % beside "error 90 %").
G Table 3's error (flowmeter test, against the weighed mass) stays in that test's
report, where the paper defines it.

While the scale is being polled (``required`` False) the form says so, shows the live
reading when the engine offers one (``proposed.mass_g``/``stable``; an unstable reading
is never final) and still accepts a typed mass. A stable reading outside the tolerance
(``accepts`` also ``confirm``, ``proposed.mass_g``) can be accepted as is.

``WeighFormScreen(awaiting, capacity_g, source)`` dismisses with the input to send,
``{"kind": "weight", "data": {value, unit, confirm?, point_key?, repetition?}}`` or
``{"kind": "confirm", "data": {}}``, or ``None`` (cancelled, or the input is no longer
awaited: ``source()`` returns the current request).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.content import Content
from textual.screen import ModalScreen
from textual.widgets import Button, Input, Select, Static

from app.engine.procedures.weighing import WeightCheck, validate_weight
from app.i18n import N_, _, field, render
from app.tui.i18n import TranslatedBindings
from app.tui.procedures.model import awaiting_signature
from app.tui.state import fmt, subtable
from app.tui.widgets import PlainLabel
from control.text import Msg

FIELD = "catch mass"
"""The field name the messages use (the form's label)."""

POLLING_TEXT = N_("reading the scale… (unstable readings are not final)")
"""The polling notice (English; shown translated)."""


def field_name() -> Msg:
    """:data:`FIELD` as a message argument: rendered in the client's language."""
    return Msg("catch mass")


def check_weight(text: str, unit: str, expected_g: float | None,
                 capacity_g: float | None) -> tuple[WeightCheck | None, str]:
    """``(check, message)``: the WeightCheck of a typed mass (``None`` when refused) and
    the line the form shows: the refusal, the ±50 % warning or the θ/error preview."""
    if not text.strip():
        return None, _("type the catch mass in {unit}").format(unit=unit)
    try:
        check = validate_weight(text, unit, expected_g, capacity_g, field=field_name())
    except ValueError as exc:
        return None, render(exc)
    if check.warning:
        return check, render(check.warning)
    return check, preview_text(check)


def preview_text(check: WeightCheck) -> str:
    """``θ 98.73 %  off G2 1.27 %  (G1 118.3 g, expected G2 119.8 g)``."""
    if check.theta_pct is None or check.expected_g is None:
        return _("catch mass {mass_g:.6g} g (no expected mass to compare with)").format(
            mass_g=check.mass_g)
    off = abs(check.mass_g - check.expected_g) / check.expected_g * 100.0
    return _("θ {theta_pct:.2f} %  off G2 {off_pct:.2f} %  (G1 {mass_g:.6g} g, expected G2 "
             "{expected_g:.1f} g)").format(theta_pct=check.theta_pct, off_pct=off,
                                           mass_g=check.mass_g, expected_g=check.expected_g)


def scale_text(awaiting: Mapping[str, Any]) -> str | None:
    """The scale line: polling notice and the live reading (``None``: not polling and no
    reading offered)."""
    proposed = subtable(awaiting, "proposed")
    mass = proposed.get("mass_g")
    polling = not awaiting.get("required", True)
    if not isinstance(mass, int | float) or isinstance(mass, bool):
        return _(POLLING_TEXT) if polling else None
    stable = proposed.get("stable", not polling)
    line = (_("scale reads {mass_g:.6g} g (stable)") if stable else
            _("scale reads {mass_g:.6g} g (UNSTABLE, not final)")).format(mass_g=mass)
    return f"{_(POLLING_TEXT)}\n{line}" if polling else line


class WeighFormScreen(TranslatedBindings, ModalScreen[dict[str, Any] | None]):
    """The catch-mass form (see module doc)."""

    BINDINGS = [Binding("escape", "cancel", N_("Cancel"), show=False)]

    def __init__(self, awaiting: Mapping[str, Any], capacity_g: float | None = None,
                 source: Callable[[], Mapping[str, Any] | None] | None = None, *,
                 value: str = "", unit: str = "g", engine_message: str | None = None) -> None:
        super().__init__(classes="dialog")
        self.awaiting = dict(awaiting)
        self.capacity_g = capacity_g
        self.source = source
        self.value = value
        self.unit = unit if unit in ("g", "kg") else "g"
        self.engine_message = engine_message
        self.check: WeightCheck | None = None
        self.confirming = engine_message is not None
        """The warning was shown: the next Send goes with ``confirm: true``."""

    @property
    def expected_g(self) -> float | None:
        value = self.awaiting.get("expected_g")
        return float(value) if isinstance(value, int | float) and value > 0 else None

    @property
    def reading(self) -> float | None:
        proposed = self.awaiting.get("proposed")
        mass = proposed.get("mass_g") if isinstance(proposed, dict) else None
        return float(mass) if isinstance(mass, int | float) else None

    def compose(self) -> ComposeResult:
        a = self.awaiting
        with Vertical(classes="dialog-box", id="weigh-box"):
            yield PlainLabel(_("Weigh the catch"), classes="dialog-title")
            yield Static(Text(field(a, "prompt")), id="weigh-prompt")
            point = a.get("point_key")
            rep = a.get("repetition")
            where = _("point {point} #{rep} · ").format(point=point, rep=rep) if point else ""
            capacity = fmt(self.capacity_g, "g", "g") if self.capacity_g else "—"
            yield PlainLabel(where + _("expected G2 {expected} · scale capacity {capacity}")
                             .format(expected=fmt(self.expected_g, ".1f", "g"),
                                     capacity=capacity), id="weigh-expected", classes="hint")
            yield Static("", id="weigh-scale")
            with Horizontal(classes="form-row"):
                yield PlainLabel(self._label(), id="weigh-label", classes="form-label")
                yield Input(self.value, id="weigh-value", compact=True, classes="short",
                            placeholder=self.unit)
                yield Select([("g", "g"), ("kg", "kg")], value=self.unit, allow_blank=False,
                             id="weigh-unit", compact=True)
            yield Static("", id="weigh-feedback")
            with Horizontal(classes="dialog-buttons"):
                if "confirm" in (a.get("accepts") or ()):
                    yield Button(Content(_("Accept reading") if self.reading is not None
                                         else _("Repeat the catch")), id="weigh-confirm")
                yield Button(Content(_("Send ⏎")), id="weigh-send", variant="primary",
                             compact=True)
                yield Button(Content(_("Cancel")), id="weigh-cancel", compact=True)

    def _label(self) -> str:
        return _("Catch mass [{unit}]").format(unit=self.unit)

    def on_mount(self) -> None:
        self._show_scale()
        self._validate()
        self.query_one("#weigh-value", Input).focus()
        if self.source is not None:
            self.set_interval(0.25, self._follow)

    # -- live request -----------------------------------------------------------------------

    def _follow(self) -> None:
        current = self.source() if self.source is not None else self.awaiting
        if awaiting_signature(current) != awaiting_signature(self.awaiting) \
                or current is None or "weight" not in (current.get("accepts") or ()):
            self.app.notify(_("the weight is no longer awaited (the procedure moved on)"),
                            severity="warning")
            self.dismiss(None)
            return
        if current.get("proposed") != self.awaiting.get("proposed"):
            self.awaiting = dict(current)
            self._show_scale()

    def _show_scale(self) -> None:
        text = scale_text(self.awaiting)
        widget = self.query_one("#weigh-scale", Static)
        widget.display = text is not None
        widget.update(Text(text or "", style="bold"))

    # -- validation ---------------------------------------------------------------------------

    def _validate(self) -> None:
        value = self.query_one("#weigh-value", Input).value
        self.check, message = check_weight(value, self.unit, self.expected_g, self.capacity_g)
        feedback = self.query_one("#weigh-feedback", Static)
        send = self.query_one("#weigh-send", Button)
        if self.check is None:
            feedback.update(Text(message, style="bold red" if value.strip() else "dim"))
            send.label = Content(_("Send ⏎"))
            return
        if self.check.warning or self.engine_message:
            warning = self.engine_message or render(self.check.warning or "")
            lines = [warning]
            if self.check.theta_pct is not None:
                lines.append(preview_text(self.check))
            lines.append(_("Send again to confirm this mass (sent with confirm)")
                         if self.confirming else _("Send to review it, then confirm"))
            feedback.update(Text("\n".join(lines), style="bold yellow"))
            send.label = Content(_("Confirm & send") if self.confirming else _("Send ⏎"))
            return
        feedback.update(Text(message, style="bold green"))
        send.label = Content(_("Send ⏎"))

    def on_input_changed(self, event: Input.Changed) -> None:
        event.stop()
        if event.value == self.value:
            return  # the initial value (also posted on mount): keep the engine's message
        self.value = event.value
        self.confirming = False
        self.engine_message = None
        self._validate()

    def on_select_changed(self, event: Select.Changed) -> None:
        event.stop()
        if event.value in ("g", "kg") and event.value != self.unit:
            self.unit = str(event.value)
            self.confirming = False
            self.engine_message = None
            self.query_one("#weigh-label", PlainLabel).update(self._label())
            self.query_one("#weigh-value", Input).placeholder = self.unit
            self._validate()

    # -- answers ------------------------------------------------------------------------------

    def _send(self) -> None:
        self._validate()
        check = self.check
        if check is None:
            self.query_one("#weigh-value", Input).focus()
            return
        needs_confirm = bool(check.warning or self.engine_message)
        if needs_confirm and not self.confirming:
            self.confirming = True  # second step: show the warning, ask again
            self._validate()
            return
        data: dict[str, Any] = {"value": float(self.query_one("#weigh-value", Input).value),
                                "unit": self.unit}
        if needs_confirm:
            data["confirm"] = True
        for key in ("point_key", "repetition"):
            if self.awaiting.get(key) is not None:
                data[key] = self.awaiting[key]
        self.dismiss({"kind": "weight", "data": data})

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self._send()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "weigh-send":
            self._send()
        elif event.button.id == "weigh-confirm":
            self.dismiss({"kind": "confirm", "data": {}})
        else:
            self.dismiss(None)

    def action_cancel(self) -> None:
        self.dismiss(None)
