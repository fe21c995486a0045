"""Parameter fields of the Parameters screen: labels, units, validation, diffs, schedules.

Ranges and units are not repeated here: each comes from the config field's bound
(``app.bounds``: ``gate_mm: float = bounded(10.0, 1, 100, "mm")`` in
``app.config.MachineSection``), and a typed value is checked by building the config
section with it, so the TUI accepts exactly what a config file accepts and the message
is the config's own, prefixed with the section, e.g. ``machine.gate_mm must be within
[1, 100] mm, got 200``. The engine checks again on ``set_params`` and its reply is shown.

A gain schedule (``fertibench tune --out`` TOML: ``key`` + ``segments`` rows with
``low, high, kp, ki_per_s, kd_s, reference_rpm``) is read with ``tomllib`` and checked by
``control.schedule.GainSchedule.from_dict``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from textual.validation import ValidationResult, Validator

from app.bounds import Bound, bound_of
from app.config import AlarmsSection, ControllerSection, MachineSection, read_input_file
from app.i18n import N_, _, render
from control.schedule import GainSchedule
from control.text import Msg, text_of

SECTION_CLASSES: dict[str, type] = {
    "machine": MachineSection,
    "controller": ControllerSection,
    "alarms": AlarmsSection,
}

#: Controllers per rig (``controller.kind``).
CONTROLLER_KINDS = {
    "granular": ("default", "predictive", "pid", "segmented"),
    "liquid": ("default", "pid", "pid-positional", "bp-pid", "ba-bp-pid"),
}

#: The controllers as the pages name them (the engine's ``controller.kind`` is sent).
CONTROLLER_KIND_NAMES = {
    "default": N_("default"), "predictive": N_("predictive"), "pid": N_("pid"),
    "segmented": N_("segmented"), "pid-positional": N_("pid-positional"),
    "bp-pid": N_("bp-pid"), "ba-bp-pid": N_("ba-bp-pid"),
}


def controller_kind_name(kind: str) -> str:
    """``controller.kind`` in the current language (an unknown kind as it is)."""
    name = CONTROLLER_KIND_NAMES.get(kind)
    return _(name) if name else kind


#: Units of the config that are words, not symbols (shown in the current language).
UNIT_WORDS = {"cycles": N_("cycles")}


def unit_text(unit: str) -> str:
    """A unit as the page shows it: symbols as they are, words translated."""
    return _(UNIT_WORDS[unit]) if unit in UNIT_WORDS else unit


#: Gain units per rig: error unit -> output unit (PIDGains are per second).
GAIN_UNITS = {
    "granular": ("V/(r/min)", "V/(r/min·s)", "V·s/(r/min)"),
    "liquid": ("Hz/(m³/h)", "Hz/(m³/h·s)", "Hz·s/(m³/h)"),
}


@dataclass(frozen=True)
class FieldSpec:
    """A numeric parameter: ``section.key`` and what the technician reads (``label``,
    English, marked with ``N_``: :attr:`text` is it in the current language); its range,
    unit ('' for ratios) and whole-number-ness are the config field's (:attr:`bound`)."""

    section: str
    key: str
    label: str

    @property
    def bound(self) -> Bound:
        b = bound_of(SECTION_CLASSES[self.section], self.key)
        if b is None:  # every parameter field is a bounded config field (a test checks)
            raise KeyError(Msg("{path} has no range in app.config", path=self.path))
        return b

    @property
    def text(self) -> str:
        """The label in the current language."""
        return _(self.label)

    @property
    def unit(self) -> str:
        return self.bound.unit

    @property
    def integer(self) -> bool:
        return self.bound.integer

    @property
    def path(self) -> str:
        """Dotted name as the engine and the config file spell it."""
        return f"{self.section}.{self.key}"

    @property
    def dom_id(self) -> str:
        return f"f-{self.section}-{self.key}"

    @property
    def allowed(self) -> str:
        """The allowed range as the config states it, e.g. ``[1, 100] mm``."""
        return self.bound.text

    @property
    def allowed_text(self) -> str:
        """:attr:`allowed` with its unit in the current language (the field's hint)."""
        b = self.bound
        return f"[{b.lo:g}, {b.hi:g}]{' ' + unit_text(b.unit) if b.unit else ''}"


MACHINE_FIELDS = (
    FieldSpec("machine", "target_rate_kg_ha", N_("Target rate Q")),
    FieldSpec("machine", "width_per_motor_m", N_("Working width B / motor")),
    FieldSpec("machine", "gate_mm", N_("Gate width L")),
    FieldSpec("machine", "motors", N_("Motor count N")),
    FieldSpec("machine", "slip", N_("Slip factor k_v")),
    FieldSpec("machine", "roller_diameter_m", N_("Roller diameter D")),
    FieldSpec("machine", "min_speed_kmh", N_("Auto stops below")),
    FieldSpec("machine", "rate_step_pct", N_("Rate bump step")),
)
CONTROLLER_FIELDS = (
    FieldSpec("controller", "sample_time_s", N_("Sample time Ts")),
    FieldSpec("controller", "kp", N_("PID Kp")),
    FieldSpec("controller", "ki_per_s", N_("PID Ki")),
    FieldSpec("controller", "kd_s", N_("PID Kd")),
)
ALARM_FIELDS = (
    FieldSpec("alarms", "comms_fail_cycles", N_("Comms lost after")),
    FieldSpec("alarms", "stall_timeout_s", N_("Stall after")),
    FieldSpec("alarms", "wheel_disagree_pct", N_("Wheels disagree by")),
    FieldSpec("alarms", "off_rate_pct", N_("Off-rate band")),
    FieldSpec("alarms", "off_rate_time_s", N_("Off-rate for")),
    FieldSpec("alarms", "scale_unstable_s", N_("Scale unstable for")),
)
ALL_FIELDS = MACHINE_FIELDS + CONTROLLER_FIELDS + ALARM_FIELDS


def gain_unit(spec: FieldSpec, rig: str) -> str:
    """The unit of a PID gain field on ``rig`` (``spec.unit`` for other fields)."""
    index = {"kp": 0, "ki_per_s": 1, "kd_s": 2}.get(spec.key)
    if spec.section != "controller" or index is None:
        return spec.unit
    return GAIN_UNITS.get(rig, GAIN_UNITS["granular"])[index]


def check_value(spec: FieldSpec, value: float | int) -> str | None:
    """``None`` if ``value`` is allowed for ``spec``, else the config's message (a
    :class:`Msg`: ``app.i18n.render`` shows it in the current language)."""
    try:
        SECTION_CLASSES[spec.section](**{spec.key: value})
    except (ValueError, TypeError) as exc:
        return Msg("{section}.{message}", section=spec.section, message=text_of(exc))
    return None


def parse_value(spec: FieldSpec, text: str) -> tuple[float | int | None, str | None]:
    """``(value, None)`` for valid ``text``, else ``(None, message)`` naming the range
    (the message is a :class:`Msg`; its ``str`` is the English text)."""
    raw = text.strip()
    try:
        value: float | int = int(raw) if spec.integer else float(raw)
    except ValueError:
        if spec.integer:
            return None, Msg("{path} must be a whole number within {allowed}, got {raw!r}",
                             path=spec.path, allowed=spec.allowed, raw=raw)
        return None, Msg("{path} must be a number within {allowed}, got {raw!r}",
                         path=spec.path, allowed=spec.allowed, raw=raw)
    if not spec.integer and not math.isfinite(value):
        return None, Msg("{path} must be a finite number within {allowed}, got {raw!r}",
                         path=spec.path, allowed=spec.allowed, raw=raw)
    message = check_value(spec, value)
    return (None, message) if message else (value, None)


class ParamValidator(Validator):
    """Textual ``Input`` validator for one :class:`FieldSpec` (message = range + unit)."""

    def __init__(self, spec: FieldSpec) -> None:
        super().__init__()
        self.spec = spec

    def validate(self, value: str) -> ValidationResult:
        _value, message = parse_value(self.spec, value)
        return self.failure(render(message), value) if message else self.success()


def format_value(value: Any) -> str:
    """A parameter value as the input field shows it."""
    if isinstance(value, float):
        return f"{value:g}" if abs(value) < 1e6 else repr(value)
    return str(value)


def diff_section(section: str, current: dict[str, Any],
                 pending: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    """``(section.key, old, new)`` for every pending value that differs from the engine."""
    changes = []
    for key, new in pending.items():
        old = current.get(key)
        same = (old == new if not (isinstance(old, float) or isinstance(new, float))
                else isinstance(old, int | float) and math.isclose(old, new, rel_tol=1e-12,
                                                                    abs_tol=1e-12))
        if not same:
            changes.append((f"{section}.{key}", old, new))
    return changes


def schedule_rows(schedule: dict[str, Any]) -> list[dict[str, Any]]:
    """The segment rows of a ``{key, segments}`` schedule, sorted by ``low``."""
    rows = schedule.get("segments") if isinstance(schedule, dict) else None
    if not isinstance(rows, list):
        return []
    return sorted((dict(r) for r in rows if isinstance(r, dict)), key=lambda r: r.get("low", 0))


def check_schedule(schedule: dict[str, Any]) -> str | None:
    """``None`` if ``schedule`` is a valid gain schedule, else why not."""
    try:
        GainSchedule.from_dict(schedule)
    except (ValueError, TypeError) as exc:
        return Msg("schedule: {problem}", problem=text_of(exc))
    return None


def load_schedule_file(path: str | Path) -> dict[str, Any]:
    """Read a ``tune --out`` schedule TOML into ``{key, segments}``.

    Raises ``ValueError`` with one line naming the file and the problem.
    """
    p = Path(path).expanduser()
    try:
        data = tomllib.loads(read_input_file(p, "schedule file"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(Msg("{path} is not valid TOML: {problem}", path=str(p),
                             problem=str(exc))) from None
    try:
        schedule = GainSchedule.from_dict(data)
    except (ValueError, TypeError) as exc:
        raise ValueError(Msg("{path}: {problem}", path=str(p), problem=text_of(exc))) from None
    return schedule.to_dict()


def same_schedule(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """True if two ``{key, segments}`` schedules hold the same table."""
    try:
        return GainSchedule.from_dict(a) == GainSchedule.from_dict(b)
    except (ValueError, TypeError):
        return False


def describe_schedule_change(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """Lines for the Apply confirmation: one per changed or new segment row (in the
    current language)."""
    unit = {"voltage_v": "V", "speed_rpm": "r/min"}.get(str(new.get("key")), "")
    old_rows, new_rows = schedule_rows(old), schedule_rows(new)
    lines = []
    if old.get("key") != new.get("key"):
        lines.append(f"schedule.key: {old.get('key')} → {new.get('key')}")  # names
    for i, row in enumerate(new_rows):
        before = old_rows[i] if i < len(old_rows) else None
        if before == row:
            continue
        text = (f"[{row.get('low'):g}, {row.get('high'):g}] {unit}: kp {row.get('kp', 0):g}, "
                f"ki {row.get('ki_per_s', 0):g}/s, kd {row.get('kd_s', 0):g} s")
        lines.append(_("schedule segment {number}: {row}").format(number=i + 1, row=text))
    if len(old_rows) > len(new_rows):
        lines.append(_("schedule: {count} segment(s) removed").format(
            count=len(old_rows) - len(new_rows)))
    return lines
