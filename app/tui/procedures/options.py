"""The option fields the Procedures page (F5) shows per procedure (the rest keep the
procedure's defaults): key, label, unit and kind. Ranges are not written here: they are
the options class's bounds (app.bounds), read by the page."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from app.i18n import N_, _


@dataclass(frozen=True)
class OptionSpec:
    """One option field: ``key`` (the option's name), the ``label`` the operator reads,
    its ``unit`` and ``kind``: ``number`` | ``int`` | ``list`` (comma list of numbers) |
    ``names`` (comma list of names, empty for none) | ``bool`` | ``choice`` (one of
    ``choices``) | ``file`` (a sequence TOML, read here)."""

    key: str
    label: str
    unit: str = ""
    kind: str = "number"
    choices: tuple[str, ...] = ()

    @property
    def title(self) -> str:
        """The field's label in the current language, with its unit."""
        label = _(self.label)
        return f"{label} [{self.unit}]" if self.unit else label


OPTION_FIELDS: dict[str, tuple[OptionSpec, ...]] = {
    "calibrate-speed": (
        OptionSpec("voltages_v", N_("Voltages"), "V", "list"),
        OptionSpec("measure_s", N_("Measure for"), "s"),
        OptionSpec("speed_source", N_("Speed from"), kind="choice",
                   choices=("hall", "tachometer")),
        OptionSpec("stop_search", N_("Stop search"), kind="bool"),
    ),
    "calibrate-discharge": (
        OptionSpec("speeds_rpm", N_("Speeds"), "r/min", "list"),
        OptionSpec("gates_mm", N_("Gates"), "mm", "list"),
        OptionSpec("catch_s", N_("Catch"), "s"),
        OptionSpec("use_scale", N_("Use the scale"), kind="bool"),
    ),
    "flowmeter-accuracy": (
        OptionSpec("speeds_rpm", N_("Speeds"), "r/min", "list"),
        OptionSpec("gate_mm", N_("Gate"), "mm"),
        OptionSpec("repetitions", N_("Repetitions"), kind="int"),
        OptionSpec("catch_s", N_("Catch"), "s"),
        OptionSpec("use_scale", N_("Use the scale"), kind="bool"),
    ),
    "commission": (
        OptionSpec("watchdog_tolerance_ms", N_("Watchdog ±"), "ms"),
        OptionSpec("da_points_v", N_("DA points"), "V", "list"),
        OptionSpec("da_tolerance_v", N_("DA ±"), "V"),
        OptionSpec("test_mass_g", N_("Test mass"), "g"),
        OptionSpec("scale_tolerance_g", N_("Scale ±"), "g"),
    ),
    "identify": (
        OptionSpec("repetitions", N_("Step records"), kind="int"),
        OptionSpec("hold_s", N_("Step hold"), "s"),
        OptionSpec("dead_zone", N_("Dead zone"), kind="bool"),
        OptionSpec("ramp_rate_v_s", N_("Ramp rate"), "V/s"),
        OptionSpec("flow_hold_s", N_("Liquid hold"), "s"),
    ),
    "compare-bench": (
        # controllers empty: the rig's defaults; speeds on the granular rig, flows liquid
        OptionSpec("controllers", N_("Controllers"), kind="names"),
        OptionSpec("speeds_rpm", N_("Speeds"), "r/min", "list"),
        OptionSpec("speed_hold_s", N_("Hold"), "s"),
        OptionSpec("flows_m3_h", N_("Flows"), "m³/h", "list"),
        OptionSpec("flow_hold_s", N_("Flow hold"), "s"),
        OptionSpec("rest_s", N_("Rest"), "s"),
    ),
    "constant-speed": (
        OptionSpec("speeds_kmh", N_("Speeds"), "km/h", "list"),
        OptionSpec("targets_g_min", N_("Targets"), "g/min", "list"),
        OptionSpec("gate_mm", N_("Gate"), "mm"),
        OptionSpec("repetitions", N_("Repetitions"), kind="int"),
        OptionSpec("catch_s", N_("Catch"), "s"),
        OptionSpec("use_scale", N_("Use the scale"), kind="bool"),
    ),
    "sequence": (OptionSpec("file", N_("Sequence TOML"), kind="file"),),
}

#: The procedures' names as the page shows them (the English is the engine's name).
PROCEDURE_TITLES = {
    "calibrate-speed": N_("calibrate-speed"), "calibrate-discharge": N_("calibrate-discharge"),
    "flowmeter-accuracy": N_("flowmeter-accuracy"), "constant-speed": N_("constant-speed"),
    "commission": N_("commission"), "identify": N_("identify"), "sequence": N_("sequence"),
    "compare-bench": N_("compare-bench"),
}

#: The words of a run's state and of what the engine names in a point (machine words
#: the engine sends; the page shows them in the client's language).
WORDS = {
    "idle": N_("idle"), "running": N_("running"), "waiting_input": N_("waiting_input"),
    "completed": N_("completed"), "aborted": N_("aborted"), "failed": N_("failed"),
    "ended": N_("ended"), "interrupted": N_("interrupted"), "typed": N_("typed"),
    "scale": N_("scale"), "hall": N_("hall"), "tachometer": N_("tachometer"),
    "stop": N_("stop"), "point": N_("point"), "procedure": N_("procedure"),
    "weight": N_("weight"), "confirm": N_("confirm"), "reading": N_("reading"),
    "override": N_("override"), "activate": N_("activate"), "repeat": N_("repeat"),
    "simulated voltmeter": N_("simulated voltmeter"),
}


def procedure_title(name: Any) -> str:
    """A procedure's name in the current language (an unknown name as it is)."""
    text = "" if name is None else str(name)
    return _(PROCEDURE_TITLES[text]) if text in PROCEDURE_TITLES else text


def word(value: Any) -> str:
    """A machine word the engine sends (a state, a source) in the current language."""
    text = "" if value is None else str(value)
    return _(WORDS[text]) if text in WORDS else text


#: What an awaited input asks for, by the kind the request accepts.
INPUT_WORDS = {"weight": N_("a weight"), "confirm": N_("a confirmation"),
               "reading": N_("a reading"), "tachometer": N_("a tachometer reading"),
               "override": N_("a reason"), "activate": N_("a decision"),
               "repeat": N_("repeat or record")}
