"""Plant models of the two rigs, advanced by a caller-given step ``dt_s``.

Both plants are discretised *exactly* under a zero-order hold (the input is held
constant over the step, as a DA output or a VFD setpoint is), so a simulation at the
PLC's 100 ms sample time is the true sampled response, not an Euler approximation.
Every step function accepts scalars or numpy arrays: the tuners advance a whole
population of closed loops in lockstep with one call.

Granular metering motor (DOMAIN G6 with the static map G3)::

    T dn/dt = n_ss(Vc) - n,     n_ss(Vc) = max(0, a*Vc + b) if Vc >= V_stop else 0

with a = 15.71 r/min/V, b = -20.32 r/min, T = 1 s, V_stop = 1.5 V. The plant takes the
voltage the DA actually outputs: a value outside [0, max_voltage_v] is a bug in the
caller (the controller owns the 0-5 V clamp), so it is rejected, not clipped.

Liquid line (DOMAIN L1): ``K e^{-tau s} / (T s + 1)``, K = 1, tau = 6 s, T = 3.63 s, input
the pump command expressed as the flow it would give at steady state [m^3/h], limited
to 0..pump_max_m3_h (hose pump max 1 m^3/h).

Dead time: the line keeps the input history as held segments ``(start_time_s, u)``
and integrates the first-order lag exactly over the pieces of the *delayed* input that
fall inside each step. A tau that is not a whole number of steps is therefore exact:
the step that straddles the delay boundary is split at the boundary (equivalent to the
modified z-transform), and dt may even vary between steps.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import overload

import numpy as np

from control import _validate as v
from control.text import Msg

ArrayLike = float | np.ndarray


def _check_inputs(name: str, value: ArrayLike, lo: float, hi: float, unit: str) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(Msg("{name} contains NaN or infinite values", name=name))
    if a.size and (a.min() < lo or a.max() > hi):
        bad = a.min() if a.min() < lo else a.max()
        raise ValueError(
            Msg("{name} must be within [{lo:g}, {hi:g}] {unit} (the plant's physical range), "
                "got {bad:g} {unit}",
                name=name, lo=lo, hi=hi, unit=unit, bad=bad)
        )
    return a


@dataclass(frozen=True)
class GranularMotor:
    """DC metering motor + PWM driver: first-order lag towards the static n(Vc) map.

    ``gain_rpm_per_v`` and ``offset_rpm`` are the n(Vc) calibration (G3), ``lag_s`` the
    motor time constant (G6), ``stop_voltage_v`` the voltage below which the motor does
    not turn, ``max_voltage_v`` the top of the DA range.
    """

    gain_rpm_per_v: float = 15.71
    offset_rpm: float = -20.32
    lag_s: float = 1.0
    stop_voltage_v: float = 1.5
    max_voltage_v: float = 5.0

    def __post_init__(self) -> None:
        v.positive("gain_rpm_per_v", self.gain_rpm_per_v)
        v.finite("offset_rpm", self.offset_rpm)
        v.positive("lag_s", self.lag_s)
        v.non_negative("stop_voltage_v", self.stop_voltage_v)
        v.positive("max_voltage_v", self.max_voltage_v)
        if self.stop_voltage_v >= self.max_voltage_v:
            raise ValueError(
                Msg("stop_voltage_v must be < max_voltage_v ({max_voltage_v:g} V), got "
                    "{stop_voltage_v:g} V",
                    max_voltage_v=self.max_voltage_v, stop_voltage_v=self.stop_voltage_v)
            )

    def static_speed_rpm(self, voltage_v: ArrayLike) -> ArrayLike:
        """Steady-state shaft speed [r/min] held at ``voltage_v`` [V] (dead zone, >= 0)."""
        u = _check_inputs("voltage_v", voltage_v, 0.0, self.max_voltage_v, "V")
        n = np.where(
            u >= self.stop_voltage_v,
            np.maximum(0.0, self.gain_rpm_per_v * u + self.offset_rpm),
            0.0,
        )
        return float(n) if n.ndim == 0 else n

    @property
    def max_speed_rpm(self) -> float:
        """Steady-state speed at full voltage [r/min] (58.23 with the paper's fit)."""
        return float(self.static_speed_rpm(self.max_voltage_v))

    @overload
    def step(self, speed_rpm: float, voltage_v: float, dt_s: float) -> float: ...

    @overload
    def step(self, speed_rpm: ArrayLike, voltage_v: ArrayLike, dt_s: float) -> ArrayLike: ...

    def step(self, speed_rpm: ArrayLike, voltage_v: ArrayLike, dt_s: float) -> ArrayLike:
        """Advance the shaft speed [r/min] by ``dt_s`` [s] with ``voltage_v`` held.

        Exact ZOH: ``n(t+dt) = n_ss + (n(t) - n_ss) * exp(-dt/T)``. Arrays broadcast, so a
        population of N motors steps in one call and equals N single steps.
        """
        dt = v.positive("dt_s", dt_s)
        n = np.asarray(speed_rpm, dtype=float)
        if not np.all(np.isfinite(n)):
            raise ValueError(Msg("speed_rpm contains NaN or infinite values"))
        if n.size and n.min() < 0.0:
            raise ValueError(Msg("speed_rpm must be >= 0 r/min, got {speed_rpm:g}", speed_rpm=n.min()))
        n_ss = np.asarray(self.static_speed_rpm(voltage_v))
        out = n_ss + (n - n_ss) * np.exp(-dt / self.lag_s)
        return float(out) if out.ndim == 0 else out

    def step_response_rpm(self, voltage_v: float, t_s: ArrayLike,
                          speed0_rpm: float = 0.0) -> ArrayLike:
        """Analytic response to a voltage step applied at t = 0 from ``speed0_rpm``."""
        t = np.asarray(t_s, dtype=float)
        if np.any(t < 0) or not np.all(np.isfinite(t)):
            raise ValueError(Msg("t_s must be finite and >= 0 s"))
        n_ss = self.static_speed_rpm(voltage_v)
        return n_ss + (v.non_negative("speed0_rpm", speed0_rpm) - n_ss) * np.exp(-t / self.lag_s)


@dataclass(frozen=True)
class LiquidLine:
    """Liquid fertigation line: first-order lag with dead time (L1).

    ``gain`` K [(m^3/h)/(m^3/h)], ``delay_s`` tau [s], ``lag_s`` T [s], ``pump_max_m3_h``
    the largest flow the pump can command.
    """

    gain: float = 1.0
    delay_s: float = 6.0
    lag_s: float = 3.63
    pump_max_m3_h: float = 1.0

    def __post_init__(self) -> None:
        v.positive("gain", self.gain)
        v.non_negative("delay_s", self.delay_s)
        v.positive("lag_s", self.lag_s)
        v.positive("pump_max_m3_h", self.pump_max_m3_h)

    def check_command(self, command_m3_h: ArrayLike) -> np.ndarray:
        """Reject a pump command outside 0..pump_max_m3_h (the controller clamps)."""
        return _check_inputs("command_m3_h", command_m3_h, 0.0, self.pump_max_m3_h, "m^3/h")

    def simulator(self, population: int | None = None,
                  command0_m3_h: float = 0.0) -> LiquidLineSim:
        """A stateful :class:`LiquidLineSim` starting at steady state for ``command0``."""
        return LiquidLineSim(self, population=population, command0_m3_h=command0_m3_h)


class LiquidLineSim:
    """State of one liquid line (or a population): output flow + delayed-input history.

    ``flow_m3_h`` is a float for a single line, an array of shape (population,) for a
    population. The history holds ``(start_s, command)`` segments back to ``t - tau``.
    """

    def __init__(self, plant: LiquidLine, population: int | None = None,
                 command0_m3_h: float = 0.0) -> None:
        self.plant = plant
        self.population = None if population is None else v.count("population", population, 1)
        shape: tuple[int, ...] = () if self.population is None else (self.population,)
        u0 = np.full(shape, float(plant.check_command(command0_m3_h)))
        self.time_s = 0.0
        self._y = plant.gain * u0
        # Segments (start time, held command). The first one reaches back forever: the
        # line was at steady state before t = 0.
        self._history: deque[tuple[float, np.ndarray]] = deque([(-np.inf, u0)])

    @property
    def flow_m3_h(self) -> ArrayLike:
        """Current output flow [m^3/h]."""
        return float(self._y) if self._y.ndim == 0 else self._y.copy()

    def step(self, command_m3_h: ArrayLike, dt_s: float) -> ArrayLike:
        """Hold ``command_m3_h`` for ``dt_s`` seconds; return the flow at the end [m^3/h]."""
        dt = v.positive("dt_s", dt_s)
        u = self.plant.check_command(command_m3_h)
        u = np.broadcast_to(u, self._y.shape).astype(float)
        t0 = self.time_s
        self._history.append((t0, u))
        tau, lag, k = self.plant.delay_s, self.plant.lag_s, self.plant.gain
        # The plant sees u(t - tau): integrate over the pieces of [t0 - tau, t0 + dt - tau].
        lo, hi = t0 - tau, t0 + dt - tau
        y = self._y
        segs = list(self._history)
        for i, (start, val) in enumerate(segs):
            end = segs[i + 1][0] if i + 1 < len(segs) else np.inf
            a, b = max(start, lo), min(end, hi)
            if b > a:
                decay = np.exp(-(b - a) / lag)
                y = k * val + (y - k * val) * decay
        self._y = np.asarray(y, dtype=float)
        self.time_s = t0 + dt
        # Drop segments that ended before the next step's delayed window opens.
        while len(self._history) > 1 and self._history[1][0] <= self.time_s - tau:
            self._history.popleft()
        return self.flow_m3_h


def fopdt_step_response(t_s: ArrayLike, gain: float, delay_s: float, lag_s: float,
                        amplitude: float = 1.0) -> np.ndarray:
    """Analytic unit-step response of ``K e^{-tau s}/(T s + 1)`` scaled by ``amplitude``."""
    t = np.asarray(t_s, dtype=float)
    shifted = np.maximum(t - delay_s, 0.0)
    return amplitude * gain * (1.0 - np.exp(-shifted / lag_s))
