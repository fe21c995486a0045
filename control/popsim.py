"""Population closed-loop simulator of the granular rig: N PID controllers x N motors.

What is simulated (the same loop as :func:`control.granular.simulate_granular` with a
:class:`control.granular.GranularController`, step for step):

* at ``t_k = k*Ts``, ``k = 0..K`` with ``K = round(horizon/Ts)``, the controller reads the
  exact speed ``y_k`` and computes ``u_k``; the plant holds ``u_k`` over ``[t_k, t_{k+1})``
  (exact zero-order hold of the first-order lag, ``decay = exp(-Ts/T)``);
* the PID is :class:`control.pid.PID` with its defaults -- positional form
  ``u = ff + kp e + I + D``, backward-rectangle integral ``I += ki e Ts`` (stored in volts),
  derivative on measurement ``D = -kd (y_k - y_{k-1})/Ts`` (0 on the first sample),
  clamp to ``[0, max_voltage_v]`` and **conditional integration** (the integral is not
  advanced on a step whose unclamped output is beyond a limit while the error pushes
  further out); back-calculation and derivative-on-error are not reproduced here;
* feed-forward (optional) is the target voltage from the calibration inverse (G3), as
  :class:`GranularController` adds it;
* the motor's dead zone: ``n_ss = max(0, a u + b)`` for ``u >= V_stop`` else 0.

Two numba kernels (``@njit(cache=True)``, fastmath off so the arithmetic is IEEE and in
the same order as the runtime classes): :func:`simulate_population` returns the
trajectories, :func:`population_fitness` only the fitness terms, accumulated in the same
pass (no trajectory is stored), which is what the tuners call thousands of times. The
time loop is outside and the population loop inside, so one call advances the whole
population with independent per-individual chains (the CPU overlaps them) and no Python
per step. The first call compiles (seconds) or loads the on-disk cache; :func:`warm_up`
does it on demand so that it stays out of timed paths.

Fitness terms per individual, on the same sampled trajectory and with the definitions of
:mod:`control.metrics` (trapezoid rule, ``t`` from the step instant, 2 % band of the step
change): ITSE, ITAE, IAE, settling time (NaN if the last sample is outside the band) and
overshoot %. The fitness functions built on them are in :data:`FITNESS_NAMES`:

``"j"`` -- the paper's J (G8), :func:`control.metrics.granular_fitness_j` semantics:
    ``w1 ITSE + w2 ITAE + w3 t_s`` with (0.001, 0.999, 2.0) on true integrals; an unsettled
    response scores ``t_s = 2 x horizon`` (finite). This is the default everywhere.
``"time-optimal"`` -- settling time first, ties broken by ITAE:
    ``t_s + Ts * q/(1+q)`` with ``q = ITAE / (|step| * 1 s^2)``; the tie-break is below one
    sample period, and settling times are whole multiples of Ts, so the order is
    lexicographic (before the overshoot penalty). Overshoot beyond
    ``overshoot_limit_pct`` (2 %) adds 1 s per percent.
``"itae"`` -- plain ITAE (true integral), for comparison.

J and the minimum-time bound (measured, see tests/control/test_tuning.py): on the paper's
plant *with feed-forward*, J's minimiser is the one-step deadbeat FF + P point
(kp ~ 0.605, ki = kd = 0), which also settles at the bound, so J-tuned segments reach
it. J is still a poor search objective: the ``2 t_s`` term is a staircase in 0.1 s
steps, flat inside each step, and its share of J runs from 17 % at 50 r/min (where the
ITAE of the unavoidable full-voltage rise dominates) to 98 % at 6.5 r/min (where
J ~ 2 t_s is flat almost everywhere); and by construction J accepts one more sample of
settling for 0.2 less ITAE. ``"time-optimal"`` states the requirement itself (settle
first, ITAE only to break ties, overshoot penalised); it gives the same schedule here
and does not depend on the ITAE/t_s balance when plant, band or horizon change. Without
feed-forward neither reaches the bound on the low segments inside the paper's gain box
(see :mod:`control.tuning`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TypeAlias

import numpy as np
import numpy.typing as npt
from numba import njit

from control import _validate as v
from control._types import FloatArray
from control.calibration import PAPER_CALIBRATION, Calibration
from control.metrics import PAPER_J_WEIGHTS
from control.plants import GranularMotor
from control.text import Msg

__all__ = [
    "FITNESS_NAMES", "TERM_NAMES", "ClosedLoop", "FitnessSpec", "PopulationRun",
    "PopulationObjective", "population_fitness", "simulate_population", "warm_up",
]  # fmt: skip

FITNESS_NAMES = ("j", "time-optimal", "itae")
#: Columns of the fitness-terms array returned by :func:`population_fitness`.
TERM_NAMES = ("itse", "itae", "iae", "settling_time_s", "overshoot_pct")
_MODE = {name: i for i, name in enumerate(FITNESS_NAMES)}
#: The kernels' plant arguments (:meth:`ClosedLoop._plant_args`): target, ff, steps, ts,
#: gain, offset, stop voltage, max voltage, decay, speed0.
_PlantArgs: TypeAlias = tuple[float, float, int, float, float, float, float, float, float,
                              float]
#: The fitness kernel's arguments (:func:`_fitness_args`): the plant's, then band, mode,
#: w1, w2, w3, unsettled penalty, overshoot limit and weight.
_FitnessArgs: TypeAlias = tuple[float, float, int, float, float, float, float, float, float,
                                float, float, int, float, float, float, float, float, float]


@dataclass(frozen=True)
class FitnessSpec:
    """A named fitness and its parameters (see the module docstring).

    ``unsettled_penalty_s``: the settling time charged to a response whose last sample is
    outside the band (``None`` -> 2 x horizon, as :func:`control.metrics.granular_fitness_j`).
    ``overshoot_limit_pct`` / ``overshoot_weight_s_per_pct``: the time-optimal fitness's
    overshoot penalty (seconds added per percent of overshoot above the limit).
    """

    name: str = "j"
    weights: tuple[float, float, float] = PAPER_J_WEIGHTS
    unsettled_penalty_s: float | None = None
    overshoot_limit_pct: float = 2.0
    overshoot_weight_s_per_pct: float = 1.0

    def __post_init__(self) -> None:
        if self.name not in _MODE:
            raise ValueError(Msg("fitness must be one of {choices}, got {name!r}",
                                 choices=list(FITNESS_NAMES), name=self.name))
        for i, w in enumerate(self.weights):
            v.non_negative(f"weights[{i}]", w)
        if self.unsettled_penalty_s is not None:
            v.non_negative("unsettled_penalty_s", self.unsettled_penalty_s)
        v.non_negative("overshoot_limit_pct", self.overshoot_limit_pct)
        v.non_negative("overshoot_weight_s_per_pct", self.overshoot_weight_s_per_pct)


def _spec(fitness: str | FitnessSpec) -> FitnessSpec:
    return fitness if isinstance(fitness, FitnessSpec) else FitnessSpec(str(fitness))


@dataclass(frozen=True)
class ClosedLoop:
    """One step test of the granular loop: target [r/min], Ts [s], horizon [s], plant.

    Raises :class:`control.calibration.OutOfRange` for a target the drive cannot hold
    (the runtime controller refuses it too). ``steps`` = K, the samples are ``0..K``.
    """

    target_rpm: float
    sample_time_s: float = 0.1
    horizon_s: float = 5.0
    feedforward: bool = True
    motor: GranularMotor = field(default_factory=GranularMotor)
    calibration: Calibration = PAPER_CALIBRATION
    speed0_rpm: float = 0.0
    band: float = 0.02
    #: Feed-forward voltage of the target (set by __post_init__, not an argument).
    _ff_v: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        ts = v.positive("sample_time_s", self.sample_time_s)
        horizon = v.positive("horizon_s", self.horizon_s)
        if int(round(horizon / ts)) < 2:
            raise ValueError(Msg("horizon_s must cover at least 2 samples of {ts:g} s, got "
                                 "{horizon:g}",
                                 ts=ts, horizon=horizon))
        v.non_negative("speed0_rpm", self.speed0_rpm)
        if not 0.0 < v.finite("band", self.band) < 1.0:
            raise ValueError(Msg("band must be a fraction in (0, 1), got {band:g}",
                                 band=self.band))
        reach = self.calibration.check_reachable_speed(self.target_rpm)
        if reach.speed_rpm == self.speed0_rpm:
            raise ValueError(Msg("target_rpm must differ from speed0_rpm (zero step change)"))
        object.__setattr__(self, "_ff_v", reach.voltage_v)

    @property
    def steps(self) -> int:
        return int(round(self.horizon_s / self.sample_time_s))

    @property
    def feedforward_v(self) -> float:
        """The feed-forward voltage added to the PID output (0 when feed-forward is off)."""
        return self._ff_v if self.feedforward else 0.0

    @property
    def t_s(self) -> np.ndarray:
        return np.arange(self.steps + 1) * self.sample_time_s

    def _plant_args(self) -> _PlantArgs:
        m = self.motor
        return (float(self.target_rpm), float(self.feedforward_v), self.steps,
                float(self.sample_time_s), float(m.gain_rpm_per_v), float(m.offset_rpm),
                float(m.stop_voltage_v), float(self.calibration.max_voltage_v),
                float(np.exp(-self.sample_time_s / m.lag_s)), float(self.speed0_rpm))


# ----------------------------------------------------------------------------- kernels
@njit(cache=True)
def _step(e: float, y: float, y_prev: float, integral: float, kp: float, ki: float, kd: float,
          ff: float, ts: float, u_hi: float) -> tuple[float, float]:
    """One PID update (control.pid.PID, conditional anti-windup): (u, new integral).

    Written with selects instead of ``and``/``or`` branches: which branch is taken differs
    from individual to individual, and mispredicted branches cost more than the update.
    On the first sample ``y_prev == y``, so the derivative term is zero as in PID.
    """
    rate = -(y - y_prev) / ts
    d = kd * rate
    p = kp * e
    candidate = integral + ki * e * ts
    raw = ff + p + candidate + d
    u = raw if raw > 0.0 else 0.0
    u = u if u < u_hi else u_hi
    pushing_out = ((raw > u_hi) & (e > 0.0)) | ((raw < 0.0) & (e < 0.0))
    return u, (integral if pushing_out else candidate)


@njit(cache=True)
def _plant(y: float, u: float, gain: float, offset: float, stop_v: float,
           decay: float) -> float:
    """Exact ZOH step of the motor (control.plants.GranularMotor.step), dead zone included."""
    linear = gain * u + offset
    linear = linear if linear > 0.0 else 0.0
    n_ss = linear if u >= stop_v else 0.0
    return n_ss + (y - n_ss) * decay


@njit(cache=True)
def _trajectory_kernel(kp: FloatArray, ki: FloatArray, kd: FloatArray, target: float,
                       ff: float, steps: int, ts: float, gain: float, offset: float,
                       stop_v: float, u_hi: float, decay: float, speed0: float,
                       y_out: FloatArray, u_out: FloatArray) -> None:
    n_pop = kp.shape[0]
    y = np.full(n_pop, speed0)
    y_prev = np.full(n_pop, speed0)
    integral = np.zeros(n_pop)
    for k in range(steps + 1):
        for i in range(n_pop):
            yi = y[i]
            u, integral[i] = _step(target - yi, yi, y_prev[i], integral[i],
                                   kp[i], ki[i], kd[i], ff, ts, u_hi)
            y_out[i, k] = yi
            u_out[i, k] = u
            y_prev[i] = yi
            y[i] = _plant(yi, u, gain, offset, stop_v, decay)


@njit(cache=True)
def _fitness_kernel(kp: FloatArray, ki: FloatArray, kd: FloatArray, target: float, ff: float,
                    steps: int, ts: float, gain: float, offset: float, stop_v: float,
                    u_hi: float, decay: float, speed0: float, band: float, mode: int,
                    w1: float, w2: float, w3: float, penalty_s: float, os_limit: float,
                    os_weight: float, terms: FloatArray, fitness: FloatArray) -> None:
    n_pop = kp.shape[0]
    step = target - speed0
    sign = 1.0 if step > 0.0 else -1.0
    tol = band * abs(step)
    y = np.full(n_pop, speed0)
    y_prev = np.full(n_pop, speed0)
    integral = np.zeros(n_pop)
    s_se = np.zeros(n_pop)  # running trapezoid sums of t e^2, t |e|, |e|
    s_ae = np.zeros(n_pop)
    s_a = np.zeros(n_pop)
    f_se = np.zeros(n_pop)  # the previous sample's integrands (trapezoid left ends)
    f_ae = np.zeros(n_pop)
    f_a = np.zeros(n_pop)
    peak = np.full(n_pop, -np.inf)  # largest excursion (y - y0) * sign in the step direction
    last_out = np.full(n_pop, -1)  # last sample outside the band
    t_prev = 0.0
    for k in range(steps + 1):
        t = k * ts
        dt = t - t_prev  # 0 at k = 0, so the first sample adds nothing (exactly)
        for i in range(n_pop):
            yi = y[i]
            e = target - yi
            ae = abs(e)
            g_se = t * e * e
            g_ae = t * ae
            # Same expression as numpy.trapezoid: d * (y[1:] + y[:-1]) / 2.
            s_se[i] += dt * (g_se + f_se[i]) / 2.0
            s_ae[i] += dt * (g_ae + f_ae[i]) / 2.0
            s_a[i] += dt * (ae + f_a[i]) / 2.0
            f_se[i] = g_se
            f_ae[i] = g_ae
            f_a[i] = ae
            last_out[i] = k if ae > tol else last_out[i]
            x = (yi - speed0) * sign
            peak[i] = x if x > peak[i] else peak[i]
            u, integral[i] = _step(e, yi, y_prev[i], integral[i],
                                   kp[i], ki[i], kd[i], ff, ts, u_hi)
            y_prev[i] = yi
            y[i] = _plant(yi, u, gain, offset, stop_v, decay)
        t_prev = t
    for i in range(n_pop):
        settled = last_out[i] < steps
        if last_out[i] < 0:
            settle = 0.0
        elif settled:
            settle = (last_out[i] + 1) * ts
        else:
            settle = np.nan
        # metrics.step_metrics: z = (y - y0)/step at the peak, overshoot max(0, z - 1) %.
        overshoot = max(0.0, ((peak[i] * sign) / step - 1.0) * 100.0)
        terms[i, 0] = s_se[i]
        terms[i, 1] = s_ae[i]
        terms[i, 2] = s_a[i]
        terms[i, 3] = settle
        terms[i, 4] = overshoot
        t_set = settle if settled else penalty_s
        if mode == 0:
            j = 0.0  # metrics.granular_fitness_j: a zero weight drops its term
            if w1 > 0.0:
                j += w1 * s_se[i]
            if w2 > 0.0:
                j += w2 * s_ae[i]
            if w3 > 0.0:
                j += w3 * t_set
            fitness[i] = j
        elif mode == 1:
            q = s_ae[i] / abs(step)
            fitness[i] = t_set + ts * q / (1.0 + q) + os_weight * max(0.0, overshoot - os_limit)
        else:
            fitness[i] = s_ae[i]


# ----------------------------------------------------------------------------- wrappers
def _gain_arrays(kp: npt.ArrayLike, ki: npt.ArrayLike,
                 kd: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    arrays = []
    for name, x in (("kp", kp), ("ki_per_s", ki), ("kd_s", kd)):
        a = np.ascontiguousarray(np.atleast_1d(np.asarray(x, dtype=np.float64)))
        if a.ndim != 1 or not np.all(np.isfinite(a)) or (a.size and a.min() < 0.0):
            raise ValueError(Msg("{name} must be a 1-D array of finite gains >= 0", name=name))
        arrays.append(a)
    n = {a.size for a in arrays}
    if len(n) != 1 or 0 in n:
        raise ValueError(Msg("kp, ki_per_s, kd_s must be non-empty and of equal length, got "
                             "{lengths}",
                             lengths=[a.size for a in arrays]))
    return arrays[0], arrays[1], arrays[2]


@dataclass(frozen=True)
class PopulationRun:
    """Trajectories of N loops: ``t_s[K+1]``, ``speed_rpm[N, K+1]`` (at the sample
    instants), ``voltage_v[N, K+1]`` (held over ``[t_k, t_{k+1})``)."""

    t_s: np.ndarray
    speed_rpm: np.ndarray
    voltage_v: np.ndarray
    target_rpm: float


def simulate_population(loop: ClosedLoop, kp: npt.ArrayLike, ki_per_s: npt.ArrayLike,
                        kd_s: npt.ArrayLike) -> PopulationRun:
    """Closed-loop trajectories of N gain sets (per-second gains, arrays of length N)."""
    kp, ki, kd = _gain_arrays(kp, ki_per_s, kd_s)
    y = np.empty((kp.size, loop.steps + 1))
    u = np.empty_like(y)
    _trajectory_kernel(kp, ki, kd, *loop._plant_args(), y, u)
    return PopulationRun(loop.t_s, y, u, float(loop.target_rpm))


def _fitness_args(loop: ClosedLoop, spec: FitnessSpec) -> _FitnessArgs:
    penalty = (2.0 * loop.steps * loop.sample_time_s if spec.unsettled_penalty_s is None
               else float(spec.unsettled_penalty_s))
    w1, w2, w3 = (float(w) for w in spec.weights)
    return (*loop._plant_args(), float(loop.band), _MODE[spec.name], w1, w2, w3, penalty,
            float(spec.overshoot_limit_pct), float(spec.overshoot_weight_s_per_pct))


def population_fitness(loop: ClosedLoop, kp: npt.ArrayLike, ki_per_s: npt.ArrayLike,
                       kd_s: npt.ArrayLike,
                       fitness: str | FitnessSpec = "j") -> tuple[np.ndarray, np.ndarray]:
    """Fitness [N] and terms [N, 5] (columns :data:`TERM_NAMES`) of N gain sets."""
    kp, ki, kd = _gain_arrays(kp, ki_per_s, kd_s)
    terms = np.empty((kp.size, len(TERM_NAMES)))
    out = np.empty(kp.size)
    _fitness_kernel(kp, ki, kd, *_fitness_args(loop, _spec(fitness)), terms, out)
    return out, terms


class PopulationObjective:
    """Vectorised objective ``f(X[N, 3]) -> fitness[N]`` for the tuners.

    Columns of X are (kp, ki_per_s, kd_s). The arguments of the kernel are prepared once;
    a call validates X (finite, >= 0), runs the fitness kernel and counts evaluations.
    """

    def __init__(self, loop: ClosedLoop, fitness: str | FitnessSpec = "j") -> None:
        self.loop = loop
        self.spec = _spec(fitness)
        self._args = _fitness_args(loop, self.spec)
        self.evaluations = 0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(Msg("X must have shape (N, 3) (kp, ki_per_s, kd_s), got {shape}",
                                 shape=x.shape))
        if x.size and not (x.min() >= 0.0 and x.max() < np.inf):  # NaN fails both
            raise ValueError(Msg("X must hold finite gains >= 0"))
        n = x.shape[0]
        terms = np.empty((n, len(TERM_NAMES)))
        out = np.empty(n)
        xt = np.ascontiguousarray(x.T)
        _fitness_kernel(xt[0], xt[1], xt[2], *self._args, terms, out)
        self.evaluations += n
        return out


def warm_up() -> None:
    """Compile (or load from the cache) both kernels with a tiny problem."""
    loop = ClosedLoop(35.0, horizon_s=0.3)
    simulate_population(loop, [0.5], [0.1], [0.0])
    population_fitness(loop, [0.5], [0.1], [0.0])
