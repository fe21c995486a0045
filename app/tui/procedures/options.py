"""The option fields the Procedures page (F5) shows per procedure (the rest keep the
procedure's defaults): key, label, unit and kind. Ranges are not written here: they are
the options class's bounds (app.bounds), read by the page."""

from __future__ import annotations

from dataclasses import dataclass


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
        return f"{self.label} [{self.unit}]" if self.unit else self.label


OPTION_FIELDS: dict[str, tuple[OptionSpec, ...]] = {
    "calibrate-speed": (
        OptionSpec("voltages_v", "Voltages", "V", "list"),
        OptionSpec("measure_s", "Measure for", "s"),
        OptionSpec("speed_source", "Speed from", kind="choice",
                   choices=("hall", "tachometer")),
        OptionSpec("stop_search", "Stop search", kind="bool"),
    ),
    "calibrate-discharge": (
        OptionSpec("speeds_rpm", "Speeds", "r/min", "list"),
        OptionSpec("gates_mm", "Gates", "mm", "list"),
        OptionSpec("catch_s", "Catch", "s"),
        OptionSpec("use_scale", "Use the scale", kind="bool"),
    ),
    "flowmeter-accuracy": (
        OptionSpec("speeds_rpm", "Speeds", "r/min", "list"),
        OptionSpec("gate_mm", "Gate", "mm"),
        OptionSpec("repetitions", "Repetitions", kind="int"),
        OptionSpec("catch_s", "Catch", "s"),
        OptionSpec("use_scale", "Use the scale", kind="bool"),
    ),
    "commission": (
        OptionSpec("watchdog_tolerance_ms", "Watchdog ±", "ms"),
        OptionSpec("da_points_v", "DA points", "V", "list"),
        OptionSpec("da_tolerance_v", "DA ±", "V"),
        OptionSpec("test_mass_g", "Test mass", "g"),
        OptionSpec("scale_tolerance_g", "Scale ±", "g"),
    ),
    "identify": (
        OptionSpec("repetitions", "Step records", kind="int"),
        OptionSpec("hold_s", "Step hold", "s"),
        OptionSpec("dead_zone", "Dead zone", kind="bool"),
        OptionSpec("ramp_rate_v_s", "Ramp rate", "V/s"),
        OptionSpec("flow_hold_s", "Liquid hold", "s"),
    ),
    "compare-bench": (
        # controllers empty: the rig's defaults; speeds on the granular rig, flows liquid
        OptionSpec("controllers", "Controllers", kind="names"),
        OptionSpec("speeds_rpm", "Speeds", "r/min", "list"),
        OptionSpec("speed_hold_s", "Hold", "s"),
        OptionSpec("flows_m3_h", "Flows", "m³/h", "list"),
        OptionSpec("flow_hold_s", "Flow hold", "s"),
        OptionSpec("rest_s", "Rest", "s"),
    ),
    "constant-speed": (
        OptionSpec("speeds_kmh", "Speeds", "km/h", "list"),
        OptionSpec("targets_g_min", "Targets", "g/min", "list"),
        OptionSpec("gate_mm", "Gate", "mm"),
        OptionSpec("repetitions", "Repetitions", kind="int"),
        OptionSpec("catch_s", "Catch", "s"),
        OptionSpec("use_scale", "Use the scale", kind="bool"),
    ),
    "sequence": (OptionSpec("file", "Sequence TOML", kind="file"),),
}
