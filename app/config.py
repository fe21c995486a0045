"""Bench configuration: one TOML file describing rig, devices, calibration and limits.

The embedded default (a simulated granular rig) needs no file. A file is read
strictly: an unknown key is an error, as is a value of the wrong type or outside its
range; the message names the dotted key, the bad value and what is allowed, e.g.
``controller.kp: must be >= 0, got -1``. Sections map onto dataclasses; device
sections reuse the drivers' own settings classes, so a driver validates its own
parameters once, whether they come from a file or from code.

``fertibench init`` writes :data:`TEMPLATE`, a commented file that loads to exactly the
embedded default (a test checks it).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from control.calibration import PAPER_DISCHARGE_FIT, PAPER_SPEED_FIT
from devices.errors import DeviceConfigError
from devices.factory import DevicesSettings


class ConfigError(ValueError):
    """A configuration problem; the message starts with the dotted key."""


@dataclass(frozen=True)
class BenchSection:
    """Which rig this is and whether its devices are simulated."""

    name: str = "default"
    rig: Literal["granular", "liquid"] = "granular"
    simulated: bool = True
    operator: str = ""
    material: str = ""

    def __post_init__(self) -> None:
        if not self.name or not all(c.isalnum() or c in "-_" for c in self.name):
            raise ValueError(f"name must be letters, digits, '-' or '_', got {self.name!r}")


@dataclass(frozen=True)
class MachineSection:
    """Seeder/applicator geometry and the rate model's parameters (G1, G2)."""

    motors: int = 2
    width_per_motor_m: float = 0.6
    gate_mm: float = 10.0
    slip: float = 1.05
    roller_diameter_m: float = 0.10
    target_rate_kg_ha: float = 300.0
    #: Below this ground speed [km/h] the meter stops in auto mode.
    min_speed_kmh: float = 0.5
    rate_step_pct: float = 10.0

    def __post_init__(self) -> None:
        _rng("motors", self.motors, 1, 16)
        _rng("width_per_motor_m", self.width_per_motor_m, 0.05, 10.0, "m")
        _rng("gate_mm", self.gate_mm, 1.0, 100.0, "mm")
        _rng("slip", self.slip, 0.5, 2.0)
        _rng("roller_diameter_m", self.roller_diameter_m, 0.01, 2.0, "m")
        _rng("target_rate_kg_ha", self.target_rate_kg_ha, 0.0, 5000.0, "kg/ha")
        _rng("min_speed_kmh", self.min_speed_kmh, 0.0, 10.0, "km/h")
        _rng("rate_step_pct", self.rate_step_pct, 0.1, 100.0, "%")


@dataclass(frozen=True)
class ControllerSection:
    """Which controller runs, where (PC or PLC side), its gains and sample time.

    The default gains are gentle on purpose: on the bench the shaft speed comes from the
    period between Hall edges (4 per revolution, ~0.45 s apart at 33 r/min), a delay
    that makes the ideal-sensor deadbeat gains (control.granular.DEFAULT_GAINS, kp 0.55)
    oscillate. Feed-forward supplies the voltage; kp 0.05 and ki 0.1/s trim the bias
    (measured on the simulated bench: steady within 0.1 r/min, no limit cycle).
    """

    kind: Literal["pid", "segmented", "bp-pid", "ba-bp-pid"] = "pid"
    side: Literal["pc", "plc"] = "pc"
    kp: float = 0.05
    ki_per_s: float = 0.1
    kd_s: float = 0.0
    feedforward: bool = True
    #: TOML schedule written by ``fertibench tune --out``; empty = paper Table 2.
    schedule_file: str = ""
    sample_time_s: float = 0.1

    def __post_init__(self) -> None:
        _rng("kp", self.kp, 0.0, 100.0)
        _rng("ki_per_s", self.ki_per_s, 0.0, 100.0, "1/s")
        _rng("kd_s", self.kd_s, 0.0, 100.0, "s")
        _rng("sample_time_s", self.sample_time_s, 0.01, 10.0, "s")


@dataclass(frozen=True)
class CalibrationSection:
    """n(Vc) (G3) and q(n, L) (G4) coefficients the controller uses; paper defaults."""

    slope_rpm_per_v: float = PAPER_SPEED_FIT.slope_rpm_per_v
    intercept_rpm: float = PAPER_SPEED_FIT.intercept_rpm
    c0_g_min: float = PAPER_DISCHARGE_FIT.c0_g_min
    cn_g_min_per_rpm: float = PAPER_DISCHARGE_FIT.cn_g_min_per_rpm
    cl_g_min_per_mm: float = PAPER_DISCHARGE_FIT.cl_g_min_per_mm
    stop_voltage_v: float = 1.5
    max_voltage_v: float = 5.0

    def __post_init__(self) -> None:
        _rng("slope_rpm_per_v", self.slope_rpm_per_v, 0.01, 1000.0, "r/min/V")
        _rng("stop_voltage_v", self.stop_voltage_v, 0.0, 10.0, "V")
        _rng("max_voltage_v", self.max_voltage_v, 0.1, 10.0, "V")


@dataclass(frozen=True)
class AlarmsSection:
    """Safety thresholds of the engine."""

    comms_fail_cycles: int = 3
    stall_timeout_s: float = 2.0
    wheel_disagree_pct: float = 20.0
    off_rate_pct: float = 10.0
    off_rate_time_s: float = 5.0
    scale_unstable_s: float = 10.0

    def __post_init__(self) -> None:
        _rng("comms_fail_cycles", self.comms_fail_cycles, 1, 100)
        _rng("stall_timeout_s", self.stall_timeout_s, 0.2, 60.0, "s")
        _rng("wheel_disagree_pct", self.wheel_disagree_pct, 1.0, 100.0, "%")
        _rng("off_rate_pct", self.off_rate_pct, 1.0, 100.0, "%")
        _rng("off_rate_time_s", self.off_rate_time_s, 0.1, 600.0, "s")
        _rng("scale_unstable_s", self.scale_unstable_s, 0.5, 600.0, "s")


@dataclass(frozen=True)
class SimulatorSection:
    """The embedded simulated bench: seed, true-vs-calibration bias, noise."""

    seed: int = 1
    discharge_bias: float = 0.02
    discharge_noise: float = 0.01
    speed_gain_factor: float = 0.985
    scale_noise_g: float = 0.05
    scale_settle_s: float = 1.0

    def __post_init__(self) -> None:
        _rng("seed", self.seed, 0, 2**32 - 1)
        _rng("discharge_bias", self.discharge_bias, -0.5, 0.5)
        _rng("discharge_noise", self.discharge_noise, 0.0, 0.5)
        _rng("speed_gain_factor", self.speed_gain_factor, 0.5, 1.5)
        _rng("scale_noise_g", self.scale_noise_g, 0.0, 100.0, "g")
        _rng("scale_settle_s", self.scale_settle_s, 0.0, 30.0, "s")


@dataclass(frozen=True)
class Config:
    """The whole file; ``[devices]`` uses the drivers' own settings classes."""

    bench: BenchSection = field(default_factory=BenchSection)
    machine: MachineSection = field(default_factory=MachineSection)
    controller: ControllerSection = field(default_factory=ControllerSection)
    calibration: CalibrationSection = field(default_factory=CalibrationSection)
    alarms: AlarmsSection = field(default_factory=AlarmsSection)
    simulator: SimulatorSection = field(default_factory=SimulatorSection)
    devices: DevicesSettings = field(default_factory=DevicesSettings)
    source: str = "<embedded default>"

    def as_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("source")
        return d

    @property
    def hash(self) -> str:
        """Short SHA-256 of the canonical content: recorded with every run and point."""
        blob = json.dumps(self.as_dict(), sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:12]


def _rng(name: str, value: Any, lo: float, hi: float, unit: str = "") -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not lo <= value <= hi:
        u = f" {unit}" if unit else ""
        raise ValueError(f"{name} must be within [{lo:g}, {hi:g}]{u}, got {value!r}")


def _type_name(tp: Any) -> str:
    if typing.get_origin(tp) is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    return getattr(tp, "__name__", str(tp))


def _coerce(tp: Any, value: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{key}: must be {_type_name(tp)}, got {value!r}")
        return value
    if origin in (types.UnionType, typing.Union):
        for arm in typing.get_args(tp):
            if arm is type(None) and value is None:
                return None
            try:
                return _coerce(arm, value, key)
            except ConfigError:
                continue
        raise ConfigError(f"{key}: has the wrong type ({type(value).__name__}), got {value!r}")
    if origin is dict or tp is dict or dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: must be a table, got {value!r}")
        return build(tp, value, key) if dataclasses.is_dataclass(tp) else dict(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: must be a whole number, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key}: must be a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: must be a string, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}: must be an array, got {value!r}")
        (arm, *_rest) = typing.get_args(tp)
        return tuple(_coerce(arm, x, f"{key}[{i}]") for i, x in enumerate(value))
    return value


def build(cls: type, data: Mapping[str, Any], path: str = "") -> Any:
    """Instantiate dataclass ``cls`` from a TOML table, strictly (see module doc)."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init and f.name != "source"]
    unknown = sorted(set(data) - set(names))
    prefix = f"{path}." if path else ""
    if unknown:
        raise ConfigError(f"{prefix}{unknown[0]}: unknown key; allowed keys here: "
                          f"{', '.join(names)}")
    kwargs = {k: _coerce(hints[k], v, f"{prefix}{k}") for k, v in data.items()}
    try:
        return cls(**kwargs)
    except (ValueError, TypeError, DeviceConfigError) as exc:
        detail = getattr(exc, "detail", None) or str(exc)
        first = detail.split(" ", 1)[0]
        where = f"{prefix}{first}" if first in names else (path or "config")
        rest = detail.split(" ", 1)[1] if first in names and " " in detail else detail
        raise ConfigError(f"{where}: {rest}") from None


def load(path: str | Path | None) -> Config:
    """Read a config file (``None`` = the embedded default)."""
    if path is None:
        return Config()
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"config: cannot read {p}: {exc.strerror}") from None
    return loads(text, source=str(p))


def loads(text: str, source: str = "<string>") -> Config:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config: {source} is not valid TOML: {exc}") from None
    cfg = build(Config, data)
    return dataclasses.replace(cfg, source=source)
