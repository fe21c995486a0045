"""The steps of a scripted sequence (``fertibench sequence run FILE``): parsing and checks.

A sequence file is TOML with ``[[step]]`` tables, run in order. Each step is one of:

* a **target step**: exactly one target key and ``hold_s`` [s], the time the target is
  held: ``rate_kg_h`` (manual total [kg/h]), ``speed_rpm`` (closed-loop shaft speed
  [r/min]), ``voltage_v`` (open-loop control voltage [V]), ``flow_m3_h`` (liquid rig's
  line flow [m³/h]) or ``rate_kg_ha`` [kg/ha] in auto mode with a fixed ground speed
  ``speed_kmh`` [km/h] or a recorded ground-speed profile ``speed_trace`` (a CSV of
  ``t_s,speed_kmh``, path relative to the TOML file:
  :func:`app.engine.procedures.sequence_files.parse_trace_csv`); a trace
  step's ``hold_s`` defaults to the trace's length and may not exceed it;
* an **operator wait**: ``wait = "operator"`` and an optional ``prompt`` (the motor is
  stopped until the operator confirms);

and may carry a ``label`` (text for the report). Every key is checked: unknown keys are
refused, every number is finite and within its range, named with the step's 1-based
index, e.g. ``step 3: hold_s must be within [0.5, 3600] s, got 0``.

Over the engine socket (the procedure's options) a trace step carries the trace itself,
``speed_trace = {source, t_s: [...], speed_kmh: [...]}``: the file is read on the client
side (:func:`app.engine.procedures.sequence_files.load_sequence_file`) and a resumed run
replays exactly what it started with.
Whether the rig and its calibration can reach each target is checked when the run starts
(:func:`check_reachable`), before anything moves.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from control.calibration import OutOfRange
from control.rates import per_motor_flow_from_kg_h, per_motor_flow_g_min
from control.text import Msg

if TYPE_CHECKING:
    from app.config import MachineSection
    from control.calibration import Calibration

__all__ = ["BOUNDS", "TARGET_KEYS", "SpeedTrace", "Step", "check_reachable", "parse_steps",
           "MAX_STEPS", "MAX_TRACE_ROWS", "MAX_TOTAL_TRACE_ROWS"]

#: Range and unit of every number a step may hold (closed intervals).
BOUNDS: dict[str, tuple[float, float, str]] = {
    "rate_kg_h": (0.1, 10000.0, "kg/h"),
    "speed_rpm": (0.1, 500.0, "r/min"),
    "voltage_v": (0.0, 10.0, "V"),
    "rate_kg_ha": (1.0, 5000.0, "kg/ha"),
    "flow_m3_h": (0.01, 100.0, "m^3/h"),
    "speed_kmh": (0.1, 30.0, "km/h"),
    "hold_s": (0.5, 3600.0, "s"),
}
TARGET_KEYS = ("rate_kg_h", "speed_rpm", "voltage_v", "rate_kg_ha", "flow_m3_h")
#: Trace bounds: times [s] (a day) and ground speeds [km/h] (the simulator's range).
TRACE_T_MAX_S, TRACE_SPEED_MAX_KMH = 86400.0, 30.0
MAX_STEPS = 200
#: Rows of one trace, and of all traces of a file: the options travel over the engine
#: socket in one request line (64 KiB) and are stored with the run.
MAX_TRACE_ROWS, MAX_TOTAL_TRACE_ROWS = 1000, 2000
MAX_TEXT_CHARS = 200
_COMMON = ("label",)


@dataclass(frozen=True)
class SpeedTrace:
    """A recorded ground-speed profile: times ``t_s`` [s] (strictly increasing) and
    speeds ``speed_kmh`` [km/h]; ``source`` names the file it came from."""

    source: str
    t_s: tuple[float, ...]
    speed_kmh: tuple[float, ...]

    @property
    def duration_s(self) -> float:
        return self.t_s[-1] - self.t_s[0]

    def speed_at(self, elapsed_s: float) -> float:
        """Ground speed [km/h] ``elapsed_s`` after the trace's first sample, linearly
        interpolated (the last speed after the end)."""
        return float(np.interp(self.t_s[0] + elapsed_s, self.t_s, self.speed_kmh))

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "t_s": list(self.t_s), "speed_kmh": list(self.speed_kmh)}


@dataclass(frozen=True)
class Step:
    """One step (module doc). ``kind``: a target key or ``wait``; ``value`` the target in
    the kind's unit (None for a wait); ``hold_s`` [s] (None for a wait); ``speed_kmh``
    [km/h] / ``trace`` only for ``rate_kg_ha``."""

    index: int
    kind: str
    value: float | None = None
    hold_s: float | None = None
    speed_kmh: float | None = None
    trace: SpeedTrace | None = None
    label: str = ""
    prompt: str = ""

    @property
    def unit(self) -> str:
        return "" if self.kind == "wait" else BOUNDS[self.kind][2]

    def describe(self) -> str:
        """One line: ``step 2: speed_rpm 30 r/min for 20 s``."""
        return Msg("step {index}: {action}", index=self.index, action=self.action())

    def target(self) -> str:
        """Where the step goes, without its hold: ``step 2: speed_rpm 30 r/min``."""
        return Msg("step {index}: {action}", index=self.index, action=self.action(hold=False))

    def action(self, hold: bool = True) -> str:
        """What the step does: ``speed_rpm 30 r/min for 20 s`` (``hold``: with its
        duration), ``wait for the operator``."""
        if self.kind == "wait":
            return Msg("wait for the operator")
        args = {"kind": self.kind, "value": self.value, "unit": self.unit,
                "speed_kmh": self.speed_kmh, "hold_s": self.hold_s,
                "source": self.trace.source if self.trace is not None else None}
        at, trace = self.speed_kmh is not None, self.trace is not None
        if hold:
            if at and trace:
                return Msg("{kind} {value:g} {unit} at {speed_kmh:g} km/h on the speed trace "
                           "{source} for {hold_s:g} s", **args)
            if at:
                return Msg("{kind} {value:g} {unit} at {speed_kmh:g} km/h for {hold_s:g} s",
                           **args)
            if trace:
                return Msg("{kind} {value:g} {unit} on the speed trace {source} for "
                           "{hold_s:g} s", **args)
            return Msg("{kind} {value:g} {unit} for {hold_s:g} s", **args)
        if at and trace:
            return Msg("{kind} {value:g} {unit} at {speed_kmh:g} km/h on the speed trace "
                       "{source}", **args)
        if at:
            return Msg("{kind} {value:g} {unit} at {speed_kmh:g} km/h", **args)
        if trace:
            return Msg("{kind} {value:g} {unit} on the speed trace {source}", **args)
        return Msg("{kind} {value:g} {unit}", **args)

    def to_dict(self) -> dict[str, Any]:
        """The step as options (the form :func:`parse_steps` reads back)."""
        out: dict[str, Any] = {}
        if self.kind == "wait":
            out["wait"] = "operator"
            if self.prompt:
                out["prompt"] = self.prompt
        else:
            out[self.kind] = self.value
            out["hold_s"] = self.hold_s
            if self.speed_kmh is not None:
                out["speed_kmh"] = self.speed_kmh
            if self.trace is not None:
                out["speed_trace"] = self.trace.to_dict()
        if self.label:
            out["label"] = self.label
        return out


def _number(where: str, key: str, value: Any, bounds: tuple[float, float, str] | None = None
            ) -> float:
    lo, hi, unit = bounds or BOUNDS[key]
    args = {"where": where, "key": key, "lo": lo, "hi": hi, "unit": unit}
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(Msg("{where}: {key} must be within [{lo:g}, {hi:g}] {unit}, got "
                             "{value!r} (not a number)", value=value, **args))
    x = float(value)
    if not math.isfinite(x):  # NaN/inf are no JSON: the message carries their text
        raise ValueError(Msg("{where}: {key} must be within [{lo:g}, {hi:g}] {unit}, got "
                             "{value}", value=repr(value), **args))
    if not lo <= x <= hi:
        raise ValueError(Msg("{where}: {key} must be within [{lo:g}, {hi:g}] {unit}, got "
                             "{value!r}", value=value, **args))
    return x


def _text(where: str, key: str, value: Any) -> str:
    if not isinstance(value, str) or len(value) > MAX_TEXT_CHARS \
            or not all(c.isprintable() for c in value):
        raise ValueError(Msg("{where}: {key} must be text of at most {max_chars} "
                             "printable characters, got {value!r}",
                             where=where, key=key, max_chars=MAX_TEXT_CHARS, value=value))
    return value


def _trace(where: str, value: Any) -> SpeedTrace:
    if isinstance(value, str):
        raise ValueError(Msg("{where}: speed_trace {value!r} is a file: the sequence file "
                             "loader reads it (over the engine socket give {{source, t_s, "
                             "speed_kmh}})",
                             where=where, value=value))
    if not isinstance(value, Mapping) or set(value) != {"source", "t_s", "speed_kmh"}:
        raise ValueError(Msg("{where}: speed_trace must be a table with exactly source, t_s "
                             "and speed_kmh, got {value!r:.80}",
                             where=where, value=value))
    source = _text(where, "speed_trace.source", value["source"])
    t, v = value["t_s"], value["speed_kmh"]
    for name, col in (("t_s", t), ("speed_kmh", v)):
        if isinstance(col, (str, bytes)) or not isinstance(col, Sequence):
            raise ValueError(Msg("{where}: speed_trace.{name} must be a list of numbers",
                                 where=where, name=name))
    if not 2 <= len(t) <= MAX_TRACE_ROWS or len(v) != len(t):
        raise ValueError(Msg("{where}: speed_trace needs 2 to {max_rows} rows with a "
                             "time and a speed each, got {times} times and {speeds} speeds",
                             where=where, max_rows=MAX_TRACE_ROWS, times=len(t),
                             speeds=len(v)))
    ts = [_number(Msg("{where}: speed_trace row {row}", where=where, row=i + 1), "t_s", x,
                  (0.0, TRACE_T_MAX_S, "s")) for i, x in enumerate(t)]
    vs = [_number(Msg("{where}: speed_trace row {row}", where=where, row=i + 1), "speed_kmh",
                  x, (0.0, TRACE_SPEED_MAX_KMH, "km/h")) for i, x in enumerate(v)]
    for i in range(1, len(ts)):
        if ts[i] <= ts[i - 1]:
            raise ValueError(Msg("{where}: speed_trace row {row}: t_s must increase, got "
                                 "{t_s:g} s after {previous_s:g} s",
                                 where=where, row=i + 1, t_s=ts[i], previous_s=ts[i - 1]))
    if ts[-1] - ts[0] < BOUNDS["hold_s"][0]:
        raise ValueError(Msg("{where}: speed_trace must last at least {min_s:g} s, got "
                             "{duration_s:g} s",
                             where=where, min_s=BOUNDS['hold_s'][0], duration_s=ts[-1] - ts[0]))
    return SpeedTrace(source, tuple(ts), tuple(vs))


def _step(index: int, raw: Any) -> Step:
    where = Msg("step {index}", index=index)
    if not isinstance(raw, Mapping):
        raise ValueError(Msg("{where}: must be a table, got {raw!r:.80}", where=where, raw=raw))
    label = _text(where, "label", raw["label"]) if "label" in raw else ""
    if "wait" in raw:
        unknown = sorted(set(raw) - {"wait", "prompt", *_COMMON})
        if unknown:
            raise ValueError(Msg("{where}: {key} is not allowed in a wait step (allowed: "
                                 "wait, prompt, label)",
                                 where=where, key=unknown[0]))
        if raw["wait"] != "operator":
            raise ValueError(Msg("{where}: wait must be 'operator', got {value!r}",
                                 where=where, value=raw['wait']))
        prompt = _text(where, "prompt", raw["prompt"]) if "prompt" in raw else ""
        return Step(index, "wait", label=label, prompt=prompt)
    targets = [k for k in TARGET_KEYS if k in raw]
    if len(targets) != 1:
        raise ValueError(Msg("{where}: needs exactly one of {keys} or wait = \"operator\", got "
                             "{given}",
                             where=where, keys=', '.join(TARGET_KEYS),
                             given=', '.join(targets) or 'none'))
    kind = targets[0]
    allowed = {kind, "hold_s", *_COMMON} | ({"speed_kmh", "speed_trace"}
                                            if kind == "rate_kg_ha" else set())
    unknown = sorted(set(raw) - allowed)
    if unknown:
        raise ValueError(Msg("{where}: {key} is not allowed in a {kind} step (allowed: {keys})",
                             where=where, key=unknown[0], kind=kind,
                             keys=', '.join(sorted(allowed))))
    value = _number(where, kind, raw[kind])
    speed, trace = None, None
    if kind == "rate_kg_ha":
        if ("speed_kmh" in raw) == ("speed_trace" in raw):
            raise ValueError(Msg("{where}: rate_kg_ha needs exactly one of speed_kmh or "
                                 "speed_trace",
                                 where=where))
        if "speed_kmh" in raw:
            speed = _number(where, "speed_kmh", raw["speed_kmh"])
        else:
            trace = _trace(where, raw["speed_trace"])
    if "hold_s" in raw:
        hold = _number(where, "hold_s", raw["hold_s"])
        if trace is not None and hold > trace.duration_s + 1e-9:
            raise ValueError(Msg("{where}: hold_s must be within [{min_s:g}, {duration_s:g}] s "
                                 "(the speed trace's length), got {value!r}",
                                 where=where, min_s=BOUNDS['hold_s'][0],
                                 duration_s=trace.duration_s, value=raw['hold_s']))
    elif trace is not None:
        hold = trace.duration_s
    else:
        raise ValueError(Msg("{where}: hold_s is missing (how long to hold {kind}, within "
                             "[{min_s:g}, {max_s:g}] s)",
                             where=where, kind=kind, min_s=BOUNDS['hold_s'][0],
                             max_s=BOUNDS['hold_s'][1]))
    return Step(index, kind, value, hold, speed, trace, label)


def parse_steps(raw: Any) -> tuple[Step, ...]:
    """The steps of a sequence from a list of tables (TOML ``[[step]]`` or the
    procedure's ``steps`` option); ``ValueError`` naming the step and the key."""
    if isinstance(raw, (str, bytes, Mapping)) or not isinstance(raw, Sequence):
        raise ValueError(Msg("steps must be a list of [[step]] tables"))
    if not 1 <= len(raw) <= MAX_STEPS:
        raise ValueError(Msg("a sequence needs 1 to {MAX_STEPS} steps, got {raw_len}",
                             MAX_STEPS=MAX_STEPS, raw_len=len(raw)))
    steps = tuple(_step(i, s) for i, s in enumerate(raw, start=1))
    rows = sum(len(s.trace.t_s) for s in steps if s.trace is not None)
    if rows > MAX_TOTAL_TRACE_ROWS:
        raise ValueError(Msg("the speed traces hold {rows} rows together, more than "
                             "{MAX_TOTAL_TRACE_ROWS}: thin them out (one row a second is "
                             "plenty)",
                             rows=rows, MAX_TOTAL_TRACE_ROWS=MAX_TOTAL_TRACE_ROWS))
    if all(s.kind == "wait" for s in steps):
        raise ValueError(Msg("a sequence needs at least one target step besides the waits"))
    return steps


def check_reachable(steps: Sequence[Step], calibration: Calibration | None,
                    machine: MachineSection, rig: str = "granular",
                    max_flow_m3_h: float | None = None) -> None:
    """``ValueError`` naming the first step the rig or ``calibration`` (with the live
    ``machine``) cannot carry out: a voltage above the calibration's maximum, a speed,
    rate or flow outside its reachable range, an auto-mode ground speed below
    ``machine.min_speed_kmh`` (the meter stops there), a line flow not below the pump's
    ``max_flow_m3_h`` (liquid rig) or a step of the other rig."""
    m = machine
    for s in steps:
        if s.kind == "wait":
            continue
        where = s.target()
        if (s.kind == "flow_m3_h") != (rig == "liquid"):
            other = "granular" if rig == "liquid" else "liquid"
            raise ValueError(Msg("{where}: a {kind} step runs on the {other} rig, this bench "
                                 "is the {rig} rig",
                                 where=where, kind=s.kind, other=other, rig=rig))
        if s.kind == "flow_m3_h":
            top = float("inf") if max_flow_m3_h is None else max_flow_m3_h
            if not float(s.value or 0.0) < top:
                raise ValueError(Msg("{where} cannot be reached: flow_m3_h must be below the "
                                     "pump's {top:g} m^3/h",
                                     where=where, top=top))
            continue
        assert calibration is not None, "granular steps need the calibration"
        try:
            if s.kind == "voltage_v":
                vmax = calibration.max_voltage_v
                if s.value is not None and s.value > vmax:
                    raise ValueError(Msg("voltage_v must be within [0, {vmax:g}] V (the "
                                         "calibration's maximum), got {value:g}",
                                         vmax=vmax, value=s.value))
            elif s.kind == "speed_rpm":
                calibration.check_reachable_speed(float(s.value or 0.0))
            elif s.kind == "rate_kg_h":
                flow = per_motor_flow_from_kg_h(float(s.value or 0.0), m.motors)
                calibration.check_reachable_flow(flow, m.gate_mm, motors=m.motors)
            elif s.kind == "rate_kg_ha":
                speeds = [s.speed_kmh] if s.speed_kmh is not None else \
                    [v for v in (s.trace.speed_kmh if s.trace else ()) if v >= m.min_speed_kmh]
                if s.speed_kmh is not None and s.speed_kmh < m.min_speed_kmh:
                    raise ValueError(Msg("speed_kmh must be >= machine.min_speed_kmh = "
                                         "{min_speed_kmh:g} km/h (the meter stops below), got "
                                         "{speed_kmh:g}",
                                         min_speed_kmh=m.min_speed_kmh, speed_kmh=s.speed_kmh))
                if not speeds:
                    raise ValueError(Msg("the speed trace never reaches machine.min_speed_kmh "
                                         "= {min_speed_kmh:g} km/h: the meter would not turn",
                                         min_speed_kmh=m.min_speed_kmh))
                for v in (min(speeds), max(speeds)):  # the flow grows with the speed
                    flow = per_motor_flow_g_min(float(s.value or 0.0), float(v),
                                                m.width_per_motor_m, motors=m.motors,
                                                slip=m.slip)
                    calibration.check_reachable_flow(flow, m.gate_mm, motors=m.motors)
        except OutOfRange as exc:
            raise ValueError(Msg("{where} cannot be reached: {exc}", where=where, exc=exc)) from None
        except ValueError as exc:
            raise ValueError(Msg("{where}: {exc}", where=where, exc=exc)) from None
