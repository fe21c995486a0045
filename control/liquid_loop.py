"""Closed loops of the liquid rig at the controller's sample time (L1, L7-8).

Sample time. The loop runs at the controller's sample time ``sample_time_s`` (default
0.1 s, the STM32 control period assumed throughout this project). The paper identified
the plant from a 1 s sampled open-loop step and simulated its controllers in Matlab at
1 ms; neither is the controller's real period, so the plant is discretised here,
exactly, at whatever sample time the controller uses, and gains are stored per second
(:class:`control.pid.PIDGains`) and converted with ``to_per_sample``.

Plant. ``G(s) = K e^{-tau s}/(T s + 1)`` (:class:`control.plants.LiquidLine`) under a
zero-order hold: the pump command ``u_k`` is held over ``[t_k, t_{k+1})``. The dead time
is a delay line of past commands: with ``tau = (d + f) Ts`` (``d`` whole samples,
``0 <= f < 1``) the plant sees, during step k, ``u_{k-d-1}`` for the first ``f Ts`` and
``u_{k-d}`` for the remaining ``(1 - f) Ts``, so the exact update is::

    y <- K u_{k-d-1} + (y - K u_{k-d-1}) exp(-f Ts / T)        (only when f > 0)
    y <- K u_{k-d}   + (y - K u_{k-d})   exp(-(1 - f) Ts / T)

which is the piecewise integration of :class:`control.plants.LiquidLineSim` (the step
straddling the delay boundary is split at the boundary) in the same order of
operations. A ``tau/Ts`` within 1e-9 of a whole number counts as whole (``f = 0``).
The line starts at rest (command and flow 0, steady state since t = -inf).

Timing. At ``t_k = k Ts`` the controller reads the flow ``y_k`` (ideal sensor), computes
``u_k``, the pump holds it until ``t_{k+1}``. A run of ``N = horizon_s / Ts`` steps gives
the samples ``k = 0..N``; ``output_m3_h[k]`` is the command held after ``t_k`` (the last
one is computed but never applied). The setpoint steps from 0 to the target at t = 0.

Pump limit. The controller clamps its output to ``0..pump_max_m3_h`` (the hose pump's
1 m^3/h); in the incremental form the clamped output is the accumulator (L8), which is
its anti-windup. The PID uses the paper's L7 literally: derivative on the error, so a
setpoint step kicks the output (errors before the first sample count as zero).

Fair baseline (:func:`simulate_positional_pid`). The velocity form's clamp is its
anti-windup, but it also forgets: the derivative kick of a setpoint step
(``Kd e``, 17.7 x 0.6 with the Cohen-Coon gains at 0.1 s) drives the accumulator into
the pump limit, swallowing the proportional share ``Kp e`` with it; the kick's reversal
on the next sample (``-Kd e``) is then taken off the *clamped* value, so the output falls
to about zero and only the integral builds it up again: the proportional action is
cancelled for the rest of the dead time. The positional PID of :class:`control.pid.PID` (``u = Kp e + I + D``, derivative on
the measurement, conditional integration or back-calculation, ``dt`` passed in) has no
such memory; it is the baseline BA-BP-PID should be judged against.

Quality. :func:`settling_bound_s` is the minimum-time bound of a 2 % settling for any
controller limited by the pump: ``tau + T ln(1/(1 - (1 - band) r / (K u_max)))`` (full
pump from rest until the response enters the band; continuous time, not rounded to
the sample grid). :func:`settling_over_bound` is the ratio reported per controller.

The numba kernels advance populations (one closed loop per row) in one call; they are
the same arithmetic, in the same order, as the Python reference (:class:`DelayLine` +
:class:`control.pid.IncrementalPID`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numba import njit

from control import _validate as v
from control._types import FloatArray
from control.metrics import liquid_itae, settling_time_s
from control.pid import PID, IncrementalPID, PIDGains
from control.plants import LiquidLine
from control.text import Msg

__all__ = [
    "DEFAULT_SAMPLE_TIME_S",
    "DelayLine",
    "DiscreteLine",
    "LiquidLoopResult",
    "check_target",
    "discretise",
    "horizon_steps",
    "pid_population",
    "settling_bound_s",
    "settling_over_bound",
    "simulate_pid",
    "simulate_pid_fast",
    "simulate_positional_pid",
]

#: Controller sample time of the liquid rig [s].
DEFAULT_SAMPLE_TIME_S = 0.1
_WHOLE_TOL = 1e-9


@dataclass(frozen=True)
class DiscreteLine:
    """The liquid line sampled at ``sample_time_s``: delay split and ZOH decays.

    ``delay_steps`` d and ``delay_fraction`` f with ``tau = (d + f) Ts``;
    ``decay_first = exp(-f Ts/T)`` (1.0 when f = 0), ``decay_rest = exp(-(1-f) Ts/T)``.
    """

    sample_time_s: float
    gain: float
    delay_steps: int
    delay_fraction: float
    decay_first: float
    decay_rest: float
    pump_max_m3_h: float

    def kernel_args(self) -> tuple[float, int, bool, float, float, float]:
        """Positional plant arguments of the numba kernels: gain, d, has_frac, decay_first,
        decay_rest, pump_max_m3_h."""
        return (self.gain, self.delay_steps, self.delay_fraction > 0.0, self.decay_first,
                self.decay_rest, self.pump_max_m3_h)


def discretise(plant: LiquidLine, sample_time_s: float) -> DiscreteLine:
    """Exact ZOH discretisation of ``plant`` at ``sample_time_s`` [s] (module docstring)."""
    ts = v.positive("sample_time_s", sample_time_s)
    n = plant.delay_s / ts
    d = round(n)
    if abs(n - d) <= _WHOLE_TOL * max(1.0, n):
        frac = 0.0
    else:
        d = math.floor(n)
        frac = n - d
    return DiscreteLine(ts, plant.gain, int(d), frac, math.exp(-frac * ts / plant.lag_s),
                        math.exp(-(1.0 - frac) * ts / plant.lag_s), plant.pump_max_m3_h)


def horizon_steps(horizon_s: float, sample_time_s: float) -> int:
    """Number of steps N of a run: ``horizon_s`` must be a whole number (>= 2) of samples."""
    ts = v.positive("sample_time_s", sample_time_s)
    h = v.positive("horizon_s", horizon_s)
    n = round(h / ts)
    if abs(n * ts - h) > _WHOLE_TOL * max(1.0, h) or n < 2:
        raise ValueError(Msg("horizon_s must be a whole number (>= 2) of sample_time_s = "
                             "{ts:g} s, got {h:g} s",
                             ts=ts, h=h))
    return int(n)


def check_target(target_m3_h: float, plant: LiquidLine) -> float:
    """A setpoint strictly inside ``(0, K * pump_max)`` [m^3/h] (reachable and nonzero)."""
    r = v.finite("target_m3_h", target_m3_h)
    top = plant.gain * plant.pump_max_m3_h
    if not 0.0 < r < top:
        raise ValueError(Msg("target_m3_h must be within (0, {top:g}) m^3/h, got {r:g} m^3/h",
                             top=top, r=r))
    return r


class DelayLine:
    """Python reference of the sampled line: ``step(u_k)`` returns ``y_{k+1}`` [m^3/h].

    Commands outside ``0..pump_max_m3_h`` are rejected unless ``check_commands`` is False
    (linear stability analysis with the clamp removed).
    """

    def __init__(self, plant: LiquidLine, sample_time_s: float, *,
                 check_commands: bool = True) -> None:
        self.plant = plant
        self.check_commands = bool(check_commands)
        self.line = discretise(plant, sample_time_s)
        d = self.line.delay_steps
        # After appending u_k: [u_{k-d-1}, u_{k-d}, ..., u_k]; the line was at rest before.
        self._u: deque[float] = deque([0.0] * (d + 2), maxlen=d + 2)
        self.flow_m3_h = 0.0

    def step(self, command_m3_h: float) -> float:
        if self.check_commands:
            u = float(self.plant.check_command(command_m3_h))
        else:
            u = v.finite("command_m3_h", command_m3_h)
        self._u.append(u)
        k, y = self.line.gain, self.flow_m3_h
        if self.line.delay_fraction > 0.0:
            ua = self._u[0]
            y = k * ua + (y - k * ua) * self.line.decay_first
        ub = self._u[1]
        y = k * ub + (y - k * ub) * self.line.decay_rest
        self.flow_m3_h = y
        return y


@dataclass(frozen=True)
class LiquidLoopResult:
    """Samples of a liquid closed loop (module docstring for the timing).

    ``gains_per_s`` (optional, shape (N+1, 3)) are the per-second gains (kp, ki_per_s,
    kd_s) used at each sample, for adaptive controllers.
    """

    t_s: np.ndarray
    measured_m3_h: np.ndarray
    output_m3_h: np.ndarray
    target_m3_h: float
    sample_time_s: float
    gains_per_s: np.ndarray | None = None

    @property
    def error(self) -> np.ndarray:
        return self.target_m3_h - self.measured_m3_h

    @property
    def itae(self) -> float:
        """The paper's ITAE (L31) of this run."""
        return liquid_itae(self.error, self.sample_time_s)


def simulate_pid(gains: PIDGains, target_m3_h: float, *, plant: LiquidLine | None = None,
                 sample_time_s: float = DEFAULT_SAMPLE_TIME_S, horizon_s: float = 50.0,
                 output_limits: tuple[float, float] | None = None) -> LiquidLoopResult:
    """Python reference: incremental PID (L7-8) on the sampled line, from rest.

    ``gains`` per second (converted with ``to_per_sample``). ``output_limits`` defaults to
    the pump range ``(0, pump_max_m3_h)``; wider limits are for stability analysis only
    (the plant then accepts any command: it is linear).
    """
    plant = plant or LiquidLine()
    n = horizon_steps(horizon_s, sample_time_s)
    r = check_target(target_m3_h, plant)
    limits = (0.0, plant.pump_max_m3_h) if output_limits is None else output_limits
    pid = IncrementalPID(*gains.to_per_sample(sample_time_s), output_limits=limits,
                         output0=min(max(0.0, limits[0]), limits[1]))
    line = DelayLine(plant, sample_time_s, check_commands=output_limits is None)
    y = np.empty(n + 1)
    u = np.empty(n + 1)
    flow = 0.0
    for k in range(n + 1):
        y[k] = flow
        u[k] = pid.update(r, flow)
        if k < n:
            flow = line.step(u[k])
    return LiquidLoopResult(np.arange(n + 1) * sample_time_s, y, u, r, float(sample_time_s))


def simulate_positional_pid(gains: PIDGains, target_m3_h: float, *,
                            plant: LiquidLine | None = None,
                            sample_time_s: float = DEFAULT_SAMPLE_TIME_S,
                            horizon_s: float = 50.0, anti_windup: str = "conditional",
                            ) -> LiquidLoopResult:
    """Positional PID (:class:`control.pid.PID`) on the sampled line, from rest.

    ``gains`` per second; derivative on the measurement (no kick on the setpoint step);
    ``anti_windup`` ``"conditional"`` (default) or ``"back-calculation"``; output clamped
    to the pump range ``0..pump_max_m3_h``; ``dt_s = sample_time_s`` every step. Timing
    as :func:`simulate_pid` (the command computed at ``t_k`` from ``y_k`` is held over
    ``[t_k, t_{k+1})``).
    """
    plant = plant or LiquidLine()
    n = horizon_steps(horizon_s, sample_time_s)
    r = check_target(target_m3_h, plant)
    ts = float(sample_time_s)
    pid = PID(gains, output_limits=(0.0, plant.pump_max_m3_h), derivative_on="measurement",
              anti_windup=anti_windup)
    line = DelayLine(plant, ts)
    y = np.empty(n + 1)
    u = np.empty(n + 1)
    flow = 0.0
    for k in range(n + 1):
        y[k] = flow
        u[k] = pid.update(r, flow, ts)
        if k < n:
            flow = line.step(u[k])
    return LiquidLoopResult(np.arange(n + 1) * ts, y, u, r, ts)


@njit(cache=True)
def line_step(buf: FloatArray, length: int, head: int, u: float, y: float, gain: float,
              has_frac: bool, decay_first: float, decay_rest: float) -> tuple[float, int]:
    """One exact ZOH step of the delayed line inside a kernel; returns (y, new head).

    Ring buffer ``buf[:length]``, length d + 2: u_k goes in at ``head``, u_{k-d-1} sits at head + 1 and
    u_{k-d} at head + 2 (mod d + 2). With a fractional delay the step is split: the
    older input acts for the first part (``decay_first``), the newer for the rest.
    """
    buf[head] = u
    ia = head + 1
    if ia == length:
        ia = 0
    ib = ia + 1
    if ib == length:
        ib = 0
    if has_frac:
        ua = buf[ia]
        y = gain * ua + (y - gain * ua) * decay_first
    ub = buf[ib]
    y = gain * ub + (y - gain * ub) * decay_rest
    return y, ia


@njit(cache=True)
def _pid_kernel(kp: FloatArray, ki: FloatArray, kd: FloatArray, targets: FloatArray,
                n_steps: int, gain: float, d: int, has_frac: bool, decay_first: float,
                decay_rest: float, u_lo: float, u_hi: float, y_out: FloatArray,
                u_out: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Population of incremental-PID loops; row p uses gains/target p (per-sample)."""
    pop = kp.shape[0]
    length = d + 2
    buf = np.zeros(length)
    for p in range(pop):
        buf[:] = 0.0
        r = targets[p]
        y = 0.0
        u = min(max(0.0, u_lo), u_hi)
        e1 = 0.0
        e2 = 0.0
        head = 0  # position of u_k in the ring buffer
        for k in range(n_steps + 1):
            y_out[p, k] = y
            e = r - y
            du = kp[p] * (e - e1) + ki[p] * e + kd[p] * (e - 2.0 * e1 + e2)
            u = min(max(u + du, u_lo), u_hi)
            e2 = e1
            e1 = e
            u_out[p, k] = u
            if k < n_steps:
                y, head = line_step(buf, length, head, u, y, gain, has_frac, decay_first,
                                    decay_rest)
    return y_out, u_out


def pid_population(gains_per_s: np.ndarray, targets_m3_h: np.ndarray, *,
                   plant: LiquidLine | None = None,
                   sample_time_s: float = DEFAULT_SAMPLE_TIME_S, horizon_s: float = 50.0,
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Numba population of PID loops: ``gains_per_s`` (P, 3) per-second, targets (P,).

    Returns ``(measured, output)``, each (P, N+1), equal to :func:`simulate_pid` row by row.
    """
    plant = plant or LiquidLine()
    g = v.array("gains_per_s", gains_per_s, ndim=2)
    if g.shape[1] != 3 or np.any(g < 0):
        raise ValueError(Msg("gains_per_s must be (P, 3) non-negative, got shape {shape}",
                             shape=g.shape))
    r = v.array("targets_m3_h", targets_m3_h)
    if r.shape[0] != g.shape[0]:
        raise ValueError(Msg("targets_m3_h must have {expected} rows, got {count}",
                             expected=g.shape[0], count=r.shape[0]))
    for x in r:
        check_target(x, plant)
    n = horizon_steps(horizon_s, sample_time_s)
    line = discretise(plant, sample_time_s)
    ts = line.sample_time_s
    y = np.empty((g.shape[0], n + 1))
    u = np.empty((g.shape[0], n + 1))
    gain, d, has_frac, a1, a2, umax = line.kernel_args()
    _pid_kernel(np.ascontiguousarray(g[:, 0]), g[:, 1] * ts, g[:, 2] / ts, r, n, gain, d,
                has_frac, a1, a2, 0.0, umax, y, u)
    return y, u


def simulate_pid_fast(gains: PIDGains, target_m3_h: float, *, plant: LiquidLine | None = None,
                      sample_time_s: float = DEFAULT_SAMPLE_TIME_S,
                      horizon_s: float = 50.0) -> LiquidLoopResult:
    """:func:`simulate_pid` through the numba kernel (pump limits only)."""
    y, u = pid_population(np.array([[gains.kp, gains.ki_per_s, gains.kd_s]]),
                          np.array([target_m3_h]), plant=plant, sample_time_s=sample_time_s,
                          horizon_s=horizon_s)
    return LiquidLoopResult(np.arange(y.shape[1]) * sample_time_s, y[0], u[0],
                            float(target_m3_h), float(sample_time_s))


def settling_bound_s(target_m3_h: float, *, plant: LiquidLine | None = None,
                     band: float = 0.02) -> float:
    """Minimum-time 2 % settling bound [s]: ``tau + T ln(1/(1 - (1-band) r/(K u_max)))``.

    Full pump from rest is the fastest any clamped controller can rise; it reaches
    ``(1 - band) r`` at this time (``r_max = K u_max``, 1 m^3/h on the paper's rig).
    """
    plant = plant or LiquidLine()
    r = check_target(target_m3_h, plant)
    b = v.in_range("band", band, 1e-6, 0.5)
    r_max = plant.gain * plant.pump_max_m3_h
    return float(plant.delay_s + plant.lag_s * math.log(1.0 / (1.0 - (1.0 - b) * r / r_max)))


def settling_over_bound(result: LiquidLoopResult, *, plant: LiquidLine | None = None,
                        band: float = 0.02) -> float | None:
    """Settling time (``band``, sample-resolved) of ``result`` over the bound; None if never."""
    ts = settling_time_s(result.t_s, result.measured_m3_h, result.target_m3_h, band=band,
                         initial=0.0)
    if ts is None:
        return None
    return ts / settling_bound_s(result.target_m3_h, plant=plant, band=band)
