"""F2 Manual page: fixed rates, free adjustment and a constant-voltage calibration mode.

Four presets (200/150/100/50 kg/h total, keys 1-4), a free rate [kg/h] and a constant
control voltage [V] (granular); on the liquid rig a free flow [m³/h] and a fixed VFD
frequency [Hz]. Every target shows whether the current calibration and gate width can
reach it (the engine's ``check_target``: needed shaft speed [r/min] and voltage [V], or
the reason it cannot); an unreachable target is refused with that reason and not sent.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from rich.text import Text
from textual import on
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.content import Content
from textual.timer import Timer
from textual.validation import Number
from textual.widgets import Button, Input, Label

from app.i18n import N_, _, field
from app.tui.screens.base import BenchScreen
from app.tui.state import BenchState, fmt
from app.tui.widgets import PlainLabel, Readings
from control.rates import MANUAL_PRESETS_KG_H

PRESETS_KG_H = tuple(int(p) for p in MANUAL_PRESETS_KG_H)  # the engine's, as keys

class FreeKind(NamedTuple):
    """A free or constant-output field: the ``check_target`` kind, its label, unit and
    maximum, and its texts (English, marked; shown with ``_()``): the range message,
    the empty-field message and what a start of it is called (``{value}``, ``{unit}``)."""

    kind: str
    label: str
    unit: str
    limit: float
    range_text: str
    empty_text: str
    run_text: str
    name: str


#: Free and constant-output fields per rig. The constant voltage's maximum is the
#: engine's ``calibration.max_voltage_v`` once its parameters are known
#: (:meth:`ManualScreen._limit`); 10 V is the D/A's range.
FREE_KINDS = {
    "granular": (
        FreeKind("rate_kg_h", N_("Free rate"), "kg/h", 1000.0,
                 N_("free rate must be a number within [0, {limit:g}] {unit}"),
                 N_("type a free rate in {unit} first"), N_("free rate {value:g} {unit}"),
                 N_("free rate")),
        FreeKind("voltage_v", N_("Constant voltage"), "V", 10.0,
                 N_("constant voltage must be a number within [0, {limit:g}] {unit}"),
                 N_("type a constant voltage in {unit} first"),
                 N_("constant voltage {value:g} {unit}"), N_("constant voltage"))),
    "liquid": (
        FreeKind("flow_m3_h", N_("Free flow"), "m³/h", 10.0,
                 N_("free flow must be a number within [0, {limit:g}] {unit}"),
                 N_("type a free flow in {unit} first"), N_("free flow {value:g} {unit}"),
                 N_("free flow")),
        FreeKind("frequency_hz", N_("VFD frequency"), "Hz", 400.0,
                 N_("vfd frequency must be a number within [0, {limit:g}] {unit}"),
                 N_("type a vfd frequency in {unit} first"),
                 N_("vfd frequency {value:g} {unit}"), N_("vfd frequency"))),
}


#: What the page shows when the engine has no ``check_target`` for the rig (liquid).
UNCHECKED = {"reachable": None, "reason": None}


def check_text(check: dict[str, Any] | None) -> Text:
    """``ok 48.6 r/min 4.39 V`` or ``NO: <engine's reason>`` (``…`` while unknown)."""
    if check is None:
        return Text("…", style="dim")
    if check.get("reachable") is None:
        return Text(_("checked by the engine when started"), style="dim")
    if check.get("reachable"):
        return Text.assemble((_("ok "), "bold green"),
                             f"{fmt(check.get('target_speed_rpm'), '.1f', 'r/min')}  "
                             f"{fmt(check.get('target_voltage_v'), '.2f', 'V')}")
    return Text.assemble((_("NO: "), "bold reverse red"), reason_text(check))


def reason_text(check: dict[str, Any]) -> str:
    """Why the engine cannot reach a target, in the current language (its code)."""
    return field(check, "reason") or _("target not reachable")


class ManualScreen(BenchScreen):
    """F2: manual rates (see module doc)."""

    PAGE = "manual"
    BINDINGS = [Binding(str(i + 1), f"preset({kg})", f"{kg}", show=False)
                for i, kg in enumerate(PRESETS_KG_H)]

    def __init__(self) -> None:
        super().__init__()
        self.checks: dict[str, dict[str, Any] | None] = {}
        self._rig = "granular"
        self._debounce: dict[str, Timer] = {}
        self._kinds: dict[int, str] = {}
        self._run_text: str | None = None  # what "running ..." in the message line names

    def compose_body(self) -> ComposeResult:
        with Vertical(classes="page"):
            yield PlainLabel(_("F2 MANUAL · fixed rates (keys 1-4), free rate, constant "
                               "voltage"), classes="page-title")
            for i, kg in enumerate(PRESETS_KG_H):
                with Horizontal(classes="form-row preset-row"):
                    yield Button(Content(f"[{i + 1}] {kg:>3} kg/h"), id=f"preset-{kg}",
                                 compact=True, classes="preset")
                    yield PlainLabel("…", id=f"check-preset-{kg}", classes="check")
            for index in range(2):
                with Horizontal(classes="form-row preset-row"):
                    yield PlainLabel("", id=f"free-label-{index}", classes="form-label")
                    yield Input(id=f"free-{index}", compact=True, classes="short")
                    yield Button(Content(_("Start")), id=f"free-start-{index}",
                                 compact=True)
                    yield PlainLabel("…", id=f"check-free-{index}", classes="check")
            yield PlainLabel("", id="manual-message", classes="message")
            yield Readings(17, id="manual-live", classes="panel")

    def on_mount(self) -> None:
        # Textual then runs BenchScreen.on_mount too (handlers run along the MRO)
        self._configure_free_fields(self.bench.state.rig)
        self.params_changed(self.bench.state)

    def _configure_free_fields(self, rig: str) -> None:
        self._rig = rig if rig in FREE_KINDS else "granular"
        for index, free in enumerate(FREE_KINDS[self._rig]):
            limit = self._limit(free.kind, free.limit)
            self.query_one(f"#free-label-{index}", Label).update(
                f"{_(free.label)} [{free.unit}]")
            entry = self.query_one(f"#free-{index}", Input)
            entry.validators = [Number(minimum=0.0, maximum=limit, failure_description=(
                _(free.range_text).format(limit=limit, unit=free.unit)))]
            entry.placeholder = f"0-{limit:g} {free.unit}"
            self._kinds[index] = free.kind
        for kg in PRESETS_KG_H:
            self.query_one(f"#preset-{kg}", Button).disabled = self._rig != "granular"

    def _limit(self, kind: str, default: float) -> float:
        """The field's maximum: the calibration's top voltage for ``voltage_v``."""
        if kind != "voltage_v":
            return default
        vmax = self.bench.state.param("calibration", "max_voltage_v", default)
        return float(vmax) if isinstance(vmax, int | float) and 0 < vmax <= default \
            else default

    # -- rendering -----------------------------------------------------------------------

    def show_body(self, state: BenchState) -> None:
        if state.rig != self._rig and state.rig in FREE_KINDS:
            self._configure_free_fields(state.rig)
            self.params_changed(state)
        t = state.telemetry
        if self._rig == "liquid":
            rows = [(_("Target flow"), fmt(t.get("target_flow_m3_h"), ".3f", "m³/h")),
                    (_("Actual flow"), fmt(t.get("flow_m3_h"), ".3f", "m³/h")),
                    (_("VFD frequency"), fmt(t.get("frequency_hz"), ".1f", "Hz"))]
        else:
            per_motor = _("g/min/motor")
            rows = [(_("Target"), f"{fmt(t.get('target_flow_g_min'), '.1f', per_motor)}  "
                                  f"{fmt(t.get('target_rate_kg_h'), '.1f', 'kg/h')}"),
                    (_("Actual flow"), fmt(t.get("flow_g_min"), ".1f", per_motor)),
                    (_("Shaft speed"), _("{speed} (target {target})").format(
                        speed=fmt(t.get("shaft_speed_rpm"), ".1f", "r/min"),
                        target=fmt(t.get("target_speed_rpm"), ".1f"))),
                    (_("Control voltage"), fmt(t.get("voltage_v"), ".2f", "V"))]
        self.query_one("#manual-live", Readings).show(rows)
        if self._run_text is not None and not state.running:  # F10, an alarm, another client
            self._message(_("stopped (was {what})").format(what=self._run_text))
            self._run_text = None

    def _show_check(self, label_id: str, check: dict[str, Any] | None) -> None:
        self.checks[label_id] = check
        self.query_one(f"#{label_id}", Label).update(check_text(check))

    def _message(self, text: str) -> None:
        self.query_one("#manual-message", Label).update(text)

    # -- reachability --------------------------------------------------------------------

    def params_changed(self, state: BenchState) -> None:
        """Gate width or calibration may have changed: check every target again."""
        if not state.connected:
            return
        self._configure_free_fields(self._rig)  # calibration.max_voltage_v may have changed
        if self._rig == "granular":
            for kg in PRESETS_KG_H:
                self.bench.run_flow(self._check("preset", kg, f"check-preset-{kg}"),
                                    "check_target")
        for index in range(2):
            self._recheck_free(index)

    async def _check(self, kind: str, value: float, label_id: str) -> dict[str, Any] | None:
        if self._rig != "granular":  # the engine checks liquid targets in set_mode itself
            check: dict[str, Any] | None = dict(UNCHECKED)
        else:
            check = await self.bench.check_target(kind, value)
        if self.is_mounted:
            self._show_check(label_id, check)
        return check

    def _free_value(self, index: int) -> tuple[str, float | None, str | None]:
        entry = self.query_one(f"#free-{index}", Input)
        kind = self._kinds.get(index, "")
        if not entry.value.strip():
            return kind, None, None
        result = entry.validate(entry.value)
        if result is not None and not result.is_valid:
            return kind, None, result.failure_descriptions[0]
        return kind, float(entry.value), None

    def _recheck_free(self, index: int) -> None:
        kind, value, error = self._free_value(index)
        label_id = f"check-free-{index}"
        if error is not None:
            self.query_one(f"#{label_id}", Label).update(Text(error, style="bold"))
        elif value is None:
            self.query_one(f"#{label_id}", Label).update("")
        else:
            self.bench.run_flow(self._check(kind, value, label_id), "check_target")

    @on(Input.Changed)
    def _free_changed(self, event: Input.Changed) -> None:
        index = int((event.input.id or "free-0").rsplit("-", 1)[1])
        timer = self._debounce.pop(str(index), None)
        if timer is not None:
            timer.stop()
        self._debounce[str(index)] = self.set_timer(0.3, lambda: self._recheck_free(index))

    # -- starting ------------------------------------------------------------------------

    def action_preset(self, kg_h: int) -> None:
        if self._rig != "granular":
            self.bench.refuse(_("preset {kg_h} kg/h").format(kg_h=kg_h),
                              _("presets are for the granular rig"))
            return
        self.bench.run_flow(self._start("preset", kg_h,
                                        _("preset {kg_h} kg/h").format(kg_h=kg_h),
                                        f"check-preset-{kg_h}"), "set_mode")

    def _start_free(self, index: int) -> None:
        kind, value, error = self._free_value(index)
        free = FREE_KINDS[self._rig][index]
        if error is not None or value is None:
            reason = error or _(free.empty_text).format(unit=free.unit)
            self._message(reason)
            self.bench.refuse(_(free.name), reason)
            return
        self.bench.run_flow(self._start(kind, value,
                                        _(free.run_text).format(value=value, unit=free.unit),
                                        f"check-free-{index}"), "set_mode")

    async def _start(self, kind: str, value: float, description: str, label_id: str) -> None:
        check = await self._check(kind, value, label_id)
        if check is None:
            return
        if check.get("reachable") is False:
            reason = reason_text(check)
            self._message(_("refused {what}: {reason}").format(what=description, reason=reason))
            self.bench.refuse(description, reason)
            return
        self._message(_("starting {what}").format(what=description))
        started = await self.bench.start_manual(kind, value, description, check)
        if self.is_mounted:
            self._message(_("running {what}").format(what=description) if started
                          else _("not started: {what}").format(what=description))
            self._run_text = description if started else None

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        button_id = event.button.id or ""
        if button_id.startswith("preset-"):
            self.action_preset(int(button_id.split("-", 1)[1]))
        elif button_id.startswith("free-start-"):
            self._start_free(int(button_id.rsplit("-", 1)[1]))

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self._start_free(int((event.input.id or "free-0").rsplit("-", 1)[1]))
