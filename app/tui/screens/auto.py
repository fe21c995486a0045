"""F1 Auto page: the target rate follows the measured ground speed (G1, G2).

Left: the settings the rate model uses (target rate Q [kg/ha], working width B [m] per
motor and the motor count N, gate width L [mm], the bump step [%]). Right: live values —
both wheel speeds and the one used [km/h], the computed target flow [g/min per motor],
target shaft speed [r/min] and voltage [V], the actual flow and shaft speed, and the
commanded control voltage [V]. Start (s), rate bump ± (+/-), STOP (F10).
"""

from __future__ import annotations

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.content import Content
from textual.validation import Number
from textual.widgets import Button, Input, Label, Select

from app.i18n import N_, _
from app.tui.fields import controller_kind_name
from app.tui.screens.base import BenchScreen
from app.tui.state import BenchState, fmt
from app.tui.widgets import PlainLabel, Readings

SPEED_LIMIT_KMH = 30.0
"""Largest fixed / simulated ground speed the page accepts [km/h]."""


def _speed_validator() -> Number:
    return Number(minimum=0.0, maximum=SPEED_LIMIT_KMH, failure_description=_(
        "ground speed must be a number within [0, {limit_kmh:g}] km/h").format(
            limit_kmh=SPEED_LIMIT_KMH))


#: The engine's speed sources (``speed_source``) as the page names them.
SOURCE_NAMES = {"sensors": N_("wheel sensors"), "fixed": N_("fixed speed")}


def settings_rows(state: BenchState) -> list[tuple[str, str]]:
    """The rate model's settings: live target when running, else the parameters."""
    running = state.telemetry.get("mode") == "auto"
    rate = (state.telemetry.get("target_rate_kg_ha") if running
            else state.param("machine", "target_rate_kg_ha"))
    width = state.param("machine", "width_per_motor_m")
    motors = state.param("machine", "motors")
    swath = width * motors if isinstance(width, int | float) and isinstance(motors, int) else None
    step = state.param("machine", "rate_step_pct")
    kind = state.param("controller_running", "kind") or state.param("controller", "kind")
    return [
        (_("Target rate Q"), fmt(rate, ".1f", "kg/ha")),
        (_("  = total"), fmt(state.telemetry.get("target_rate_kg_h"), ".1f", "kg/h")),
        (_("Width B / motor"), fmt(width, ".2f", "m")),
        (_("Motors N"), fmt(motors, "d")),
        (_("Swath N·B"), fmt(swath, ".2f", "m")),
        (_("Gate width L"), fmt(state.param("machine", "gate_mm"), ".1f", "mm")),
        (_("Slip k_v"), fmt(state.param("machine", "slip"), ".2f")),
        (_("Rate bump step"), "±" + fmt(step, "g", "%")),
        (_("Controller"), controller_kind_name(str(kind)) if kind else "—"),
    ]


def live_rows(state: BenchState) -> list[tuple[str, str]]:
    """Measured and computed values of the running loop."""
    t = state.telemetry
    v1, v2 = t.get("speed_1_kmh"), t.get("speed_2_kmh")
    source = t.get("speed_source")
    if source == "fixed":
        used = _("fixed")
    elif isinstance(v1, int | float) and isinstance(v2, int | float):
        used = _("wheel 1") if v1 >= v2 else _("wheel 2")
    else:
        used = _(SOURCE_NAMES[source]) if source in SOURCE_NAMES else str(source or "—")
    per_motor = _("g/min/mot")
    return [
        (_("Wheel 1 speed V1"), fmt(v1, ".2f", "km/h")),
        (_("Wheel 2 speed V2"), fmt(v2, ".2f", "km/h")),
        # the engine's speed used is auto's: outside auto it is a stale one (the last
        # procedure's fixed speed), so it is not shown
        (_("Speed used V"), f"{fmt(t.get('speed_kmh'), '.2f', 'km/h')} ({used})"
         if state.mode == "auto" else _("— (auto off)")),
        (_("Target flow"), fmt(t.get("target_flow_g_min"), ".1f", per_motor)),
        (_("Target speed"), fmt(t.get("target_speed_rpm"), ".1f", "r/min")),
        (_("Actual flow"), fmt(t.get("flow_g_min"), ".1f", per_motor)),
        (_("Shaft speed"), fmt(t.get("shaft_speed_rpm"), ".1f", "r/min")),
        (_("Control voltage"), fmt(t.get("voltage_v"), ".2f", "V")),
        (_("Target limited"), _("YES (see alarms)") if t.get("target_limited") else _("no")),
    ]


class AutoScreen(BenchScreen):
    """F1: automatic rate control (see module doc)."""

    PAGE = "auto"
    BINDINGS = [
        Binding("s", "start", N_("Start")),
        # priority: no field of this page takes a sign, so + and - always bump the rate
        Binding("plus", "bump(1)", N_("Rate+"), show=False, priority=True),
        Binding("minus", "bump(-1)", N_("Rate-"), show=False, priority=True),
    ]

    def compose_body(self) -> ComposeResult:
        with Vertical(classes="page"):
            yield PlainLabel(_("F1 AUTO · rate follows the measured ground speed"),
                             classes="page-title")
            with Horizontal(classes="columns"):
                yield Readings(16, id="auto-settings", classes="panel")
                yield Readings(16, id="auto-live", classes="panel")
            with Horizontal(classes="form-row"):
                yield PlainLabel(_("Speed source"), classes="form-label")
                yield Select([(_(name), source) for source, name in SOURCE_NAMES.items()],
                             value="sensors", allow_blank=False, id="speed-source",
                             compact=True)
                yield PlainLabel(_("fixed [km/h]"), classes="form-label-short")
                yield Input("5", id="fixed-speed", validators=[_speed_validator()],
                            compact=True, classes="short")
            with Horizontal(classes="form-row", id="sim-row"):
                yield PlainLabel(_("Sim. ground speed"), classes="form-label")
                yield Input(placeholder="km/h ⏎", id="sim-speed",
                            validators=[_speed_validator()], compact=True, classes="short")
            with Horizontal(classes="buttons"):
                yield Button(Content(_("Start auto [s]")), id="start", variant="success",
                             compact=True)
                yield Button(Content(_("Rate + [+]")), id="bump-up", compact=True)
                yield Button(Content(_("Rate - [-]")), id="bump-down", compact=True)
                yield Button(Content(_("STOP [F10]")), id="stop", variant="error",
                             compact=True)
            yield PlainLabel("", id="auto-message", classes="message")

    def show_body(self, state: BenchState) -> None:
        self.query_one("#auto-settings", Readings).show(settings_rows(state))
        self.query_one("#auto-live", Readings).show(live_rows(state))
        self.query_one("#sim-row").display = bool(state.get("simulated"))
        if state.rig == "liquid":
            self.query_one("#auto-message", Label).update(
                _("Auto mode is for the granular rig; use Manual (F2) on the liquid rig."))

    def _message(self, text: str) -> None:
        self.query_one("#auto-message", Label).update(text)

    def _fixed_speed(self) -> float | None | str:
        """The fixed speed [km/h], ``None`` for sensors, or the validation message."""
        if self.query_one("#speed-source", Select).value != "fixed":
            return None
        field = self.query_one("#fixed-speed", Input)
        result = field.validate(field.value)
        if result is not None and not result.is_valid:
            return result.failure_descriptions[0]
        return float(field.value)

    def action_start(self) -> None:
        speed = self._fixed_speed()
        if isinstance(speed, str):
            self._message(speed)
            self.bench.refuse(_("auto"), speed)
            return
        source = "sensors" if speed is None else "fixed"
        self.bench.run_flow(self.bench.start_auto(source, speed), "set_mode")

    def action_bump(self, steps: int) -> None:
        self.bench.run_flow(self.bench.bump_rate(steps), "bump_rate")

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "start":
            self.action_start()
        elif event.button.id == "bump-up":
            self.action_bump(1)
        elif event.button.id == "bump-down":
            self.action_bump(-1)
        elif event.button.id == "stop":
            self.bench.action_stop_bench()

    def on_input_changed(self, event: Input.Changed) -> None:
        result = event.validation_result
        self._message("" if result is None or result.is_valid
                      else result.failure_descriptions[0])

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        if event.input.id != "sim-speed":
            return
        result = event.validation_result
        if result is not None and not result.is_valid:
            self._message(result.failure_descriptions[0])
            return
        self.bench.run_flow(self.bench.set_sim_speed(float(event.value)), "sim_set")
