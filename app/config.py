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
import math
import os
import stat
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from app.bounds import Bound, bounded, check_fields
from app.engine._checks import person_text
from app.lab.settings import LabSection
from control.calibration import PAPER_DISCHARGE_FIT, PAPER_SPEED_FIT
from control.text import Msg, text_of
from devices.errors import DeviceConfigError
from devices.factory import DevicesSettings
from devices.fx3u import PROGRAM_VERSION
from devices.sim import noise


class ConfigError(ValueError):
    """A configuration problem; the message starts with the dotted key."""


def _rng_bound(name: str, value: Any, b: Bound) -> None:
    _rng(name, value, b.lo, b.hi, b.unit)


def _noise(name: str, *, integer: bool = False) -> Any:
    """A simulator noise field: default and range from devices.sim.noise.NOISE_SETTINGS."""
    default, lo, hi, unit = noise.NOISE_SETTINGS[name]
    return bounded(int(default) if integer else default, lo, hi, unit, integer=integer)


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
            raise ValueError(Msg("{field} must be letters, digits, '-' or '_', got {value!r}",
                                 field="name", value=self.name))
        # the defaults a procedure start offers (the last values used win over them)
        object.__setattr__(self, "operator", person_text("operator", self.operator))
        object.__setattr__(self, "material", person_text("material", self.material))


@dataclass(frozen=True)
class MachineSection:
    """Seeder/applicator geometry and the rate model's parameters (G1, G2)."""

    motors: int = bounded(2, 1, 16, integer=True)
    width_per_motor_m: float = bounded(0.6, 0.05, 10.0, "m")
    gate_mm: float = bounded(10.0, 1.0, 100.0, "mm")
    slip: float = bounded(1.05, 0.5, 2.0)
    roller_diameter_m: float = bounded(0.10, 0.01, 2.0, "m")
    target_rate_kg_ha: float = bounded(300.0, 0.0, 5000.0, "kg/ha")
    #: Below this ground speed [km/h] the meter stops in auto mode.
    min_speed_kmh: float = bounded(0.5, 0.0, 10.0, "km/h")
    rate_step_pct: float = bounded(10.0, 0.1, 100.0, "%")

    def __post_init__(self) -> None:
        check_fields(self, _rng_bound)


@dataclass(frozen=True)
class ControllerSection:
    """Which controller runs, where (PC or PLC side), its gains and sample time.

    ``kind``:

    * ``"default"``: the rig's recommended controller -- ``"predictive"`` on the granular
      rig PC-side, ``"pid"`` PLC-side (the FX3U PID instruction) and on the liquid rig
      (Cohen-Coon) (:func:`controller_kind`).
    * ``"predictive"`` (granular): the segmented Hall-predictive PID of
      :mod:`control.hall_control` -- the motor model predicts the shaft speed between
      Hall edges and every edge corrects it; each segment's gains and correction gain
      come from the store's active schedule version (``tune --save``), else from
      ``schedule_file``, else the built-in tuned schedule ``HALL_DEFAULT``. ``model_lag_s``
      is the motor lag the model assumes.
    * ``"pid"``: one PID on the edge-period speed, updated on fresh edges (phase 1's
      controller; ``kp``/``ki_per_s``/``kd_s``; kept for comparison).
    * ``"segmented"``: a PID schedule on the edge-period speed; it needs a schedule:
      ``schedule_file`` or ``schedule_preset = "paper-table2"`` (G Table 2 as printed,
      which does not settle at 100 ms -- a reference you pick on purpose).
    * ``"pid-positional"`` (liquid): the positional PID with derivative on the measurement
      and conditional integration, Cohen-Coon gains (the fair baseline beside the
      incremental ``"pid"``, issue 15).
    * ``"bp-pid"``, ``"ba-bp-pid"``: the liquid rig's controllers.
    """

    kind: Literal["default", "predictive", "pid", "segmented", "pid-positional", "bp-pid",
                  "ba-bp-pid"] = "default"
    side: Literal["pc", "plc"] = "pc"
    kp: float = bounded(0.05, 0.0, 100.0)
    ki_per_s: float = bounded(0.1, 0.0, 100.0, "1/s")
    kd_s: float = bounded(0.0, 0.0, 100.0, "s")
    feedforward: bool = True
    #: TOML schedule written by ``fertibench tune --out``.
    schedule_file: str = ""
    #: A named schedule: "" (none) or "paper-table2".
    schedule_preset: Literal["", "paper-table2"] = ""
    #: Motor lag [s] the predictive controller's model assumes (G6: 1 s).
    model_lag_s: float = bounded(1.0, 0.05, 20.0, "s")
    sample_time_s: float = bounded(0.1, 0.01, 10.0, "s")
    #: SCHED_FIFO priority the engine process asks for its loop thread (1-99; 0: do not
    #: ask). Where it is not permitted the loop asks for nice -10, else runs normally;
    #: ``status`` says what was granted (app.engine.realtime).
    realtime_priority: int = bounded(10, 0, 99, integer=True)

    def __post_init__(self) -> None:
        check_fields(self, _rng_bound)
        if self.schedule_file and self.schedule_preset:
            raise ValueError(Msg("{field} must be empty when schedule_file is set (got "
                                 "both {schedule_file!r} and {schedule_preset!r})",
                                 field="schedule_preset",
                                 schedule_file=self.schedule_file,
                                 schedule_preset=self.schedule_preset))
        if self.kind == "predictive" and self.side == "plc":
            raise ValueError(Msg("{field} must be 'pc' for kind 'predictive' (it runs PC-side "
                                 "only: the FX3U's PID instruction works on the edge period); "
                                 "or use kind = 'pid' / 'segmented'", field="side"))
        if self.kind == "segmented" and not (self.schedule_file or self.schedule_preset):
            raise ValueError(Msg("{field} must name a schedule for kind 'segmented' (a "
                                 "file from 'fertibench tune --out'), or set schedule_preset = "
                                 "'paper-table2'", field="schedule_file"))


@dataclass(frozen=True)
class CalibrationSection:
    """n(Vc) (G3) and q(n, L) (G4) coefficients the controller uses; paper defaults."""

    slope_rpm_per_v: float = bounded(PAPER_SPEED_FIT.slope_rpm_per_v, 0.01, 1000.0,
                                     "r/min/V")
    intercept_rpm: float = bounded(PAPER_SPEED_FIT.intercept_rpm, -1000.0, 1000.0, "r/min")
    c0_g_min: float = bounded(PAPER_DISCHARGE_FIT.c0_g_min, -10000.0, 10000.0, "g/min")
    cn_g_min_per_rpm: float = bounded(PAPER_DISCHARGE_FIT.cn_g_min_per_rpm, 0.0, 10000.0,
                                      "g/min per r/min")
    cl_g_min_per_mm: float = bounded(PAPER_DISCHARGE_FIT.cl_g_min_per_mm, -1000.0, 1000.0,
                                     "g/min per mm")
    stop_voltage_v: float = bounded(1.5, 0.0, 10.0, "V")
    max_voltage_v: float = bounded(5.0, 0.1, 10.0, "V")

    def __post_init__(self) -> None:
        check_fields(self, _rng_bound)
        # Generous bounds (the paper's: -20.32, -28.9, 26.02, 1.11): a typo, not a rig.


@dataclass(frozen=True)
class AlarmsSection:
    """Safety thresholds of the engine."""

    comms_fail_cycles: int = bounded(3, 1, 100, "cycles", integer=True)
    stall_timeout_s: float = bounded(2.0, 0.2, 60.0, "s")
    wheel_disagree_pct: float = bounded(20.0, 1.0, 100.0, "%")
    off_rate_pct: float = bounded(10.0, 1.0, 100.0, "%")
    off_rate_time_s: float = bounded(5.0, 0.1, 600.0, "s")
    scale_unstable_s: float = bounded(10.0, 0.5, 600.0, "s")

    def __post_init__(self) -> None:
        check_fields(self, _rng_bound)


@dataclass(frozen=True)
class SimulatorSection:
    """The embedded simulated bench: its *true* plant, apart from the calibration the
    controller uses, plus seed and noise.

    The true n(Vc) is the calibration's scaled about its zero-speed voltage
    ``u0 = -intercept/slope`` and shifted by ``dead_zone_v``:
    ``n = speed_gain_factor * slope * (Vc - u0 - dead_zone_v)`` above
    ``stop_voltage_v + dead_zone_v`` (else 0); ``lag_s`` the true motor lag;
    ``edge_jitter`` the standard deviation of the 4 shaft magnets' spacing errors (a
    fraction of one spacing, drawn once from ``seed``: the periodic edge-time error of a
    real magnet ring).

    Noise (:mod:`devices.sim.noise`, docs/simulator.md; 0 turns a term off):
    ``speed_noise`` rms speed ripple (fraction of the speed) with correlation time
    ``speed_noise_tau_s``, ``speed_drift`` rms slow speed drift with ``speed_drift_tau_s``
    (both a load-torque disturbance through the motor lag), ``edge_noise_ms`` the
    standard deviation of each shaft edge's random timing error, ``pulsation`` the
    fluted roller's discharge pulsation (amplitude, fraction of the flow) at ``flutes``
    pulses per revolution, ``scale_stable_noise_g`` the flicker of a stable scale reading
    (standard deviation) beside ``scale_noise_g`` while unstable.
    """

    seed: int = bounded(1, 0, 2**32 - 1, integer=True)
    discharge_bias: float = bounded(0.02, -0.5, 0.5)
    discharge_noise: float = bounded(0.01, 0.0, 0.5)
    speed_gain_factor: float = bounded(0.985, 0.5, 1.5)
    dead_zone_v: float = bounded(0.0, -1.0, 1.0, "V")
    lag_s: float = bounded(1.0, 0.05, 20.0, "s")
    edge_jitter: float = bounded(0.005, 0.0, 0.1)
    scale_noise_g: float = bounded(0.05, 0.0, 100.0, "g")
    scale_settle_s: float = bounded(1.0, 0.0, 30.0, "s")
    speed_noise: float = _noise("speed_noise")
    speed_noise_tau_s: float = _noise("speed_noise_tau_s")
    speed_drift: float = _noise("speed_drift")
    speed_drift_tau_s: float = _noise("speed_drift_tau_s")
    edge_noise_ms: float = _noise("edge_noise_ms")
    pulsation: float = _noise("pulsation")
    flutes: int = _noise("flutes", integer=True)
    scale_stable_noise_g: float = bounded(0.005, 0.0, 100.0, "g")
    #: What the simulated PLC's D215 holds: another value plays a PLC loaded with another
    #: program (the engine refuses it at connect, naming both versions).
    plc_program_version: int = bounded(PROGRAM_VERSION, 0, 65535, integer=True)

    def __post_init__(self) -> None:
        check_fields(self, _rng_bound)


@dataclass(frozen=True)
class UiSection:
    """The user's side: ``language`` of the HMI, the messages and the reports (``"en"``,
    ``"zh"``; empty: ``LC_ALL`` / ``LC_MESSAGES`` / ``LANG``). ``--lang`` wins over it."""

    language: str = ""

    def __post_init__(self) -> None:
        if self.language:
            from app.i18n import check_language

            check_language(self.language, "language")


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
    ui: UiSection = field(default_factory=UiSection)
    lab: LabSection = field(default_factory=LabSection)
    source: str = "<embedded default>"

    def as_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d.pop("source")
        return d

    @property
    def hash(self) -> str:
        """Short SHA-256 of the canonical content: recorded with every run and point.
        Without ``[ui]`` and ``[lab]``: the language a result is read in and where it is
        replicated are not bench settings."""
        content = self.as_dict()
        content.pop("ui")
        content.pop("lab")
        blob = json.dumps(content, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:12]

    @property
    def devices_hash(self) -> str:
        """Short SHA-256 of what a commissioning record is for: the rig, whether it is
        simulated, and the whole ``[devices]`` section (ports, addresses, register map,
        scalings). Any change there asks for a new commissioning."""
        blob = json.dumps({"rig": self.bench.rig, "simulated": self.bench.simulated,
                           "devices": dataclasses.asdict(self.devices)},
                          sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:12]


def controller_kind(cfg: Config) -> str:
    """The controller that runs: ``controller.kind``, with ``"default"`` resolved for the
    rig (granular: ``"predictive"``, PLC-side or liquid: ``"pid"``)."""
    kind = cfg.controller.kind
    if kind != "default":
        return kind
    return "predictive" if cfg.bench.rig == "granular" and cfg.controller.side == "pc" \
        else "pid"


def _rng(name: str, value: Any, lo: float, hi: float, unit: str = "") -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not lo <= value <= hi:
        if unit:
            raise ValueError(Msg("{name} must be within [{lo:g}, {hi:g}] {unit}, got {value!r}",
                                 name=name, lo=lo, hi=hi, unit=unit, value=value))
        raise ValueError(Msg("{name} must be within [{lo:g}, {hi:g}], got {value!r}",
                             name=name, lo=lo, hi=hi, value=value))


def _choices(tp: Any) -> str:
    """The values of a ``Literal`` type, as a message lists them: ``'pc', 'plc'``."""
    return ", ".join(repr(a) for a in typing.get_args(tp))


def _coerce(tp: Any, value: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(Msg("{key}: must be one of {choices}, got {value!r}",
                                  key=key, choices=_choices(tp), value=value))
        return value
    if origin in (types.UnionType, typing.Union):
        for arm in typing.get_args(tp):
            if arm is type(None) and value is None:
                return None
            try:
                return _coerce(arm, value, key)
            except ConfigError:
                continue
        raise ConfigError(Msg("{key}: has the wrong type ({type}), got {value!r}",
                              key=key, type=type(value).__name__, value=value))
    if origin is dict or tp is dict or dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise ConfigError(Msg("{key}: must be a table, got {value!r}", key=key, value=value))
        # tp is a class, never a dataclass instance: the isinstance says so to mypy
        if isinstance(tp, type) and dataclasses.is_dataclass(tp):
            return build(tp, value, key)
        return dict(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(Msg("{key}: must be true or false, got {value!r}",
                                  key=key, value=value))
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(Msg("{key}: must be a whole number, got {value!r}",
                                  key=key, value=value))
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(Msg("{key}: must be a number, got {value!r}", key=key, value=value))
        if not math.isfinite(value):  # TOML's nan / inf: never a setting
            raise ConfigError(Msg("{key}: must be a finite number, got {value!r}",
                                  key=key, value=value))
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(Msg("{key}: must be a string, got {value!r}", key=key, value=value))
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(Msg("{key}: must be an array, got {value!r}", key=key, value=value))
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
        key = prefix + unknown[0]
        raise ConfigError(Msg("{key}: unknown key; allowed keys here: {allowed}",
                              key=key, allowed=', '.join(names)))
    kwargs = {k: _coerce(hints[k], v, f"{prefix}{k}") for k, v in data.items()}
    try:
        return cls(**kwargs)
    except (ValueError, TypeError, DeviceConfigError) as exc:
        raise ConfigError(_located(exc, names, prefix, path)) from None


def _located(exc: BaseException, names: list[str], prefix: str, path: str) -> Msg:
    """``exc``'s message under its dotted key: ``controller.kp: must be within [0, 100],
    got -1`` from ``kp must be within ...``. The field's own message (its code) is kept
    as a nested :class:`Msg`, rendered in the reader's language: its field-name argument
    is left empty, since the key in front names the field."""
    found = getattr(exc, "detail", None)
    detail: str = found if isinstance(found, str) and found else text_of(exc)
    first = str(detail).split(" ", 1)[0]
    if first not in names:
        return Msg("{key}: {detail}", key=path or "config", detail=detail)
    key = f"{prefix}{first}"
    if isinstance(detail, Msg):
        for arg, value in detail.args.items():
            if value == first and detail.template.startswith(f"{{{arg}}} "):
                # Translators: {detail} starts with a space (the field's name is {key})
                return Msg("{key}:{detail}", key=key,
                           detail=Msg(detail.template, **{**detail.args, arg: ""}))
    rest = str(detail).split(" ", 1)[1] if " " in str(detail) else ""
    return Msg("{key}: {detail}", key=key, detail=rest)


#: Largest input file (bench config, schedule, weights) read [bytes]: a real one is a
#: few kB; the bound keeps ``--config /dev/zero`` or a wrong big file from eating memory.
MAX_INPUT_BYTES = 1024 * 1024


def read_input_file(path: str | Path, what: str, max_bytes: int = MAX_INPUT_BYTES) -> str:
    """The UTF-8 text of the small input file ``path`` (a leading BOM dropped).

    Refused with a ``ValueError`` starting with ``what`` (e.g. ``config``,
    ``--weights``) and naming the file: not a regular file (a device, a FIFO, a
    directory), larger than ``max_bytes``, unreadable, or not UTF-8. The file is opened
    non-blocking, so a FIFO without a writer cannot hang the read.
    """
    p = Path(path)
    limit = f"{max_bytes // 1024} KiB" if max_bytes % 1024 == 0 else f"{max_bytes} bytes"
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise ValueError(Msg("{what}: cannot read {path}: {strerror}",
                             what=what, path=str(p), strerror=exc.strerror)) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(Msg("{what}: {path} is not a regular file", what=what, path=str(p)))
        if st.st_size > max_bytes:
            raise ValueError(Msg("{what}: {path} is larger than {limit} ({st_size} bytes)",
                                 what=what, path=str(p), limit=limit, st_size=st.st_size))
        with os.fdopen(os.dup(fd), "rb") as f:
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise ValueError(Msg("{what}: cannot read {path}: {strerror}",
                             what=what, path=str(p), strerror=exc.strerror)) from None
    finally:
        os.close(fd)
    if len(data) > max_bytes:  # grew while we looked
        raise ValueError(Msg("{what}: {path} is larger than {limit}", what=what, path=str(p), limit=limit))
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(Msg("{what}: {path} is not UTF-8 text (byte 0x{byte:02x} at offset "
                             "{start})",
                             what=what, path=str(p), byte=data[exc.start], start=exc.start)) from None


def load(path: str | Path | None) -> Config:
    """Read a config file (``None`` = the embedded default; :func:`read_input_file`)."""
    if path is None:
        return Config()
    try:
        text = read_input_file(path, "config")
    except ValueError as exc:
        raise ConfigError(text_of(exc)) from None
    return loads(text, source=str(path))


def loads(text: str, source: str = "<string>") -> Config:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(Msg("config: {source} is not valid TOML: {exc}", source=source, exc=exc)) from None
    cfg = build(Config, data)
    return dataclasses.replace(cfg, source=source)
