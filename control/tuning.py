"""Tuning the granular rig's PID: GA-PID, PSO-PID, PSO-GA-PID, the segmented schedule
(G §2.3-3.4), and the Rastrigin check of the searches (G16).

Everything runs on :class:`control.popsim.PopulationObjective` -- the real loop at the
controller's sample time (default 100 ms, exact ZOH, 0-5 V clamp, dead zone,
conditional anti-windup), not the paper's continuous-time Simulink model.

Decisions (the paper leaves them open):

* Search box: the paper's ``kp in [0, 2] V/(r/min)``, ``ki_per_s in [0, 1] 1/s``,
  ``kd_s in [0, 1] s`` (:data:`PAPER_GAIN_BOUNDS`), read as per-second gains.
* Search sizes (:class:`SearchSettings`): GA 50 x 200 generations, crossover 0.7,
  mutation 0.1; PSO 10 particles x 50 iterations, c1 = c2 = 0.5, inertia 0.9 -> 0.6.
  Plain PSO-PID uses the same 10 x 50 as the PSO stage of PSO-GA, from uniform random
  positions (the paper gives no other size), so it spends 510 evaluations to the GA's
  ~10 000 -- that is the paper's comparison.
* Tuning step: from rest to the target, horizon :data:`TUNING_HORIZON_S` = 5 s
  (samples 0..50): it covers the slowest minimum-time bound (1.9 s at 50 r/min) with
  3 s of tail in which the response must stay in the band.
* Fitness: the paper's J by default (``fitness="j"``), for every method including the
  segmented one: with feed-forward on, J's minimiser settles at the minimum-time bound
  on all four segments (it is the one-step deadbeat FF + P controller, kp ~ 0.605), so J
  does not have to be replaced there. ``fitness="time-optimal"`` (settling time first,
  ITAE as tie-break, overshoot above 2 % penalised) reaches the same bound and ranks
  candidates by what the requirement states; see :mod:`control.popsim` for the
  definitions and for where J is flat. Without feed-forward the steady voltage
  (1.7-4.5 V) has to be built by the integral, which conditional integration freezes
  during the full-voltage rise and ki <= 1 /s builds slowly: PSO-GA with J then settles
  at the bound at 50 r/min but 0.2 s late at 35 and 19 r/min and 0.5 s late at 6.5 r/min
  (ki at its upper bound) -- hence feed-forward on for the segmented schedule.
* On the nominal plant the feed-forward is exact, so every fitness drives ki towards 0
  (an integral only adds transient error when there is no bias to remove); on the rig
  the integral is what removes the calibration bias, so a tuned schedule should be
  checked on the bench, or ki raised by hand (DEFAULT_GAINS uses 0.3 /s).
* Segmented tuning: each of the four segments (:data:`SEGMENT_EDGES_V`) is tuned with
  PSO-GA at its reference speed (:data:`control.schedule.SEGMENT_REFERENCE_RPM`), 5 runs
  each; the run with the lowest fitness is kept. Run ``j`` of segment ``i`` uses
  ``numpy.random.SeedSequence(seed, spawn_key=(i, j))``: independent streams, and the
  same seed always gives the same schedule.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from control import _validate as v
from control._types import FloatArray
from control.calibration import PAPER_CALIBRATION, Calibration
from control.ga import Bounds, Objective, SearchResult, ga
from control.pid import PIDGains
from control.plants import GranularMotor
from control.popsim import ClosedLoop, FitnessSpec, PopulationObjective
from control.pso import pso, pso_ga
from control.schedule import SEGMENT_REFERENCE_RPM, GainSchedule, GainSegment
from control.text import Msg

__all__ = [
    "METHODS", "PAPER_GAIN_BOUNDS", "RASTRIGIN_BOUNDS", "SEGMENT_EDGES_V", "TUNING_HORIZON_S",
    "ConvergenceCurve", "PIDTuning", "SearchSettings", "SegmentTuning", "SegmentedTuning",
    "rastrigin", "rastrigin_check", "tune_pid", "tune_segmented",
]  # fmt: skip

METHODS = ("ga", "pso", "pso-ga")
#: (low, high) of kp [V/(r/min)], ki_per_s [1/s], kd_s [s] (G §2.3).
PAPER_GAIN_BOUNDS = ((0.0, 2.0), (0.0, 1.0), (0.0, 1.0))
#: Voltage edges of the four segments of G §3.4, top down [V].
SEGMENT_EDGES_V = (5.0, 4.0, 3.0, 2.0, 1.5)
TUNING_HORIZON_S = 5.0
RASTRIGIN_BOUNDS = ((-5.12, 5.12), (-5.12, 5.12))

Progress = Callable[[int, int], None] | None


@dataclass(frozen=True)
class SearchSettings:
    """Sizes and coefficients of the searches; defaults are the paper's (G §2.3-2.4)."""

    population: int = 50
    generations: int = 200
    crossover: float = 0.7
    mutation: float = 0.1
    particles: int = 10
    iterations: int = 50
    c1: float = 0.5
    c2: float = 0.5
    w_max: float = 0.9
    w_min: float = 0.6

    def __post_init__(self) -> None:
        v.count("population", self.population, 2)
        v.count("generations", self.generations, 0)
        v.count("particles", self.particles, 1)
        v.count("iterations", self.iterations, 0)

    def run(self, method: str, objective: Objective, bounds: Bounds, rng: np.random.Generator,
            progress: Progress = None) -> SearchResult:
        """Run ``method`` ("ga", "pso" or "pso-ga"); PSO-GA returns its final stage."""
        if method == "ga":
            return ga(objective, bounds, rng, population=self.population,
                      generations=self.generations, crossover=self.crossover,
                      mutation=self.mutation, progress=progress)
        if method == "pso":
            return pso(objective, bounds, rng, particles=self.particles,
                       iterations=self.iterations, c1=self.c1, c2=self.c2,
                       w_max=self.w_max, w_min=self.w_min, progress=progress)
        if method == "pso-ga":
            hybrid = pso_ga(objective, bounds, rng, population=self.population,
                            generations=self.generations, seeds=self.particles,
                            iterations=self.iterations, c1=self.c1, c2=self.c2,
                            w_max=self.w_max, w_min=self.w_min, crossover=self.crossover,
                            mutation=self.mutation, progress=progress)
            pso_stage = hybrid.pso
            history = np.concatenate([hybrid.ga.history, pso_stage.history[1:]])
            return SearchResult(pso_stage.best_x, pso_stage.best_value, history,
                                pso_stage.top_x, pso_stage.top_values, hybrid.evaluations)
        raise ValueError(Msg("method must be one of {choices}, got {method!r}",
                             choices=list(METHODS), method=method))


def _seed(seed: int) -> int:
    return v.count("seed", seed, 0)


@dataclass(frozen=True)
class PIDTuning:
    """One tuned gain set: the loop it was tuned on, the gains, the fitness reached and
    its history (best so far after each generation/iteration)."""

    method: str
    seed: int
    fitness: str
    loop: ClosedLoop
    gains: PIDGains
    fitness_value: float
    history: np.ndarray
    evaluations: int


def tune_pid(target_rpm: float, *, seed: int, method: str = "pso-ga",
             fitness: str | FitnessSpec = "j", feedforward: bool = False,
             sample_time_s: float = 0.1, horizon_s: float = TUNING_HORIZON_S,
             settings: SearchSettings | None = None, bounds: Bounds = PAPER_GAIN_BOUNDS,
             motor: GranularMotor | None = None, calibration: Calibration = PAPER_CALIBRATION,
             progress: Progress = None) -> PIDTuning:
    """Tune one PID gain set at ``target_rpm`` with GA, PSO or PSO-GA (seeded).

    Defaults reproduce the paper's setting: fitness J, no feed-forward (the paper's plain
    PID loop), the paper's box and search sizes, at the PLC's 100 ms.
    """
    if method not in METHODS:
        raise ValueError(Msg("method must be one of {choices}, got {method!r}",
                             choices=list(METHODS), method=method))
    s = _seed(seed)
    loop = ClosedLoop(target_rpm, sample_time_s=sample_time_s, horizon_s=horizon_s,
                      feedforward=feedforward, motor=motor or GranularMotor(),
                      calibration=calibration)
    objective = PopulationObjective(loop, fitness)
    result = (settings or SearchSettings()).run(method, objective, bounds,
                                                np.random.default_rng(s), progress)
    kp, ki, kd = (float(g) for g in result.best_x)
    return PIDTuning(method, s, objective.spec.name, loop, PIDGains(kp, ki, kd),
                     result.best_value, result.history, result.evaluations)


@dataclass(frozen=True)
class SegmentTuning:
    """A tuned segment: voltage range [V], reference speed [r/min], the kept gains and
    fitness, and every run's best fitness (the kept one is ``run_values[best_run]``)."""

    low_v: float
    high_v: float
    reference_rpm: float
    gains: PIDGains
    fitness_value: float
    run_values: tuple[float, ...]
    best_run: int


@dataclass(frozen=True)
class SegmentedTuning:
    """The tuned schedule (key ``voltage_v``) and how each segment was obtained."""

    schedule: GainSchedule
    segments: tuple[SegmentTuning, ...]
    seed: int
    fitness: str
    feedforward: bool
    runs: int
    evaluations: int = field(default=0)


def tune_segmented(seed: int, *, fitness: str | FitnessSpec = "j", feedforward: bool = True,
                   runs: int = 5, references_rpm: Sequence[float] = SEGMENT_REFERENCE_RPM,
                   edges_v: Sequence[float] = SEGMENT_EDGES_V, sample_time_s: float = 0.1,
                   horizon_s: float = TUNING_HORIZON_S, settings: SearchSettings | None = None,
                   bounds: Bounds = PAPER_GAIN_BOUNDS, motor: GranularMotor | None = None,
                   calibration: Calibration = PAPER_CALIBRATION,
                   progress: Progress = None) -> SegmentedTuning:
    """Tune the segmented schedule (G §3.4): PSO-GA per segment, ``runs`` seeded runs each.

    ``edges_v`` are the segment edges top down (5, 4, 3, 2, 1.5 V) and ``references_rpm``
    the tuning target of each segment, top down; each reference must lie in its segment
    (its calibration voltage in ``[low, high)``, the top segment closed).
    """
    s = _seed(seed)
    n_runs = v.count("runs", runs, 1)
    edges = [v.finite(f"edges_v[{i}]", e) for i, e in enumerate(edges_v)]
    refs = [v.positive(f"references_rpm[{i}]", r) for i, r in enumerate(references_rpm)]
    if len(edges) != len(refs) + 1 or any(a <= b for a, b in zip(edges, edges[1:], strict=False)):
        raise ValueError(Msg("edges_v must be strictly decreasing with one more entry than "
                             "references_rpm ({refs_len} references, {edges_len} edges)",
                             refs_len=len(refs), edges_len=len(edges)))
    settings = settings or SearchSettings()
    motor = motor or GranularMotor()
    total = len(refs) * n_runs * (settings.generations + settings.iterations)
    done = 0
    segments, evaluations = [], 0
    for i, ref in enumerate(refs):
        high, low = edges[i], edges[i + 1]
        volts = calibration.check_reachable_speed(ref).voltage_v
        if not (low <= volts < high or (i == 0 and volts == high)):
            raise ValueError(Msg("references_rpm[{i}] = {ref:g} r/min needs {volts:.3f} V, "
                                 "outside its segment [{low:g}, {high:g}) V",
                                 i=i, ref=ref, volts=volts, low=low, high=high))
        loop = ClosedLoop(ref, sample_time_s=sample_time_s, horizon_s=horizon_s,
                          feedforward=feedforward, motor=motor, calibration=calibration)
        objective = PopulationObjective(loop, fitness)
        best, values = None, []
        for j in range(n_runs):
            rng = np.random.default_rng(np.random.SeedSequence(s, spawn_key=(i, j)))

            def tick(k: int, _n: int, base: int = done) -> None:
                if progress is not None:
                    progress(base + k, total)

            result = settings.run("pso-ga", objective, bounds, rng, tick)
            done += settings.generations + settings.iterations
            values.append(result.best_value)
            if best is None or result.best_value < best.best_value:
                best, best_run = result, j
        evaluations += objective.evaluations
        assert best is not None  # n_runs >= 1: the loop above ran
        kp, ki, kd = (float(g) for g in best.best_x)
        segments.append(SegmentTuning(low, high, ref, PIDGains(kp, ki, kd),
                                      best.best_value, tuple(values), best_run))
    schedule = GainSchedule([GainSegment(sg.low_v, sg.high_v, sg.gains, sg.reference_rpm)
                             for sg in segments], key="voltage_v")
    name = fitness.name if isinstance(fitness, FitnessSpec) else str(fitness)
    return SegmentedTuning(schedule, tuple(segments), s, name, bool(feedforward), n_runs,
                           evaluations)


# ----------------------------------------------------------------------------- Rastrigin
def rastrigin(x: np.ndarray) -> np.ndarray:
    """Rastrigin function per row of ``x[N, D]``: ``10 D + sum(z^2 - 10 cos 2 pi z)``.

    For D = 2 this is G16, ``20 + z1^2 + z2^2 - 10 (cos 2 pi z1 + cos 2 pi z2)``; minimum 0
    at the origin. Values are clipped at 0 from below (round-off near the optimum).
    """
    z = np.asarray(x, dtype=float)
    if z.ndim != 2:
        raise ValueError(Msg("x must have shape (N, D), got {shape}", shape=z.shape))
    f: FloatArray = 10.0 * z.shape[1] + np.sum(z * z - 10.0 * np.cos(2.0 * np.pi * z), axis=1)
    return np.maximum(f, 0.0)


@dataclass(frozen=True)
class ConvergenceCurve:
    """Best value so far per iteration (index 0 = the initial population), the final
    error and the first iteration below ``threshold`` (None if never)."""

    method: str
    history: np.ndarray
    threshold: float

    @property
    def final_error(self) -> float:
        return float(self.history[-1])

    @property
    def iterations_to_threshold(self) -> int | None:
        below = np.flatnonzero(self.history < self.threshold)
        return int(below[0]) if below.size else None


def rastrigin_check(seed: int, *, population: int = 50, iterations: int = 100,
                    c1: float = 0.5, c2: float = 0.5, seeds: int = 10,
                    threshold: float = 1e-6) -> dict[str, ConvergenceCurve]:
    """GA vs PSO vs PSO-GA on the 2-D Rastrigin function in [-5.12, 5.12]^2 (G16).

    GA: ``population`` individuals x ``iterations`` generations (paper's GA operators).
    PSO: ``population`` particles x ``iterations`` iterations, uniform start.
    PSO-GA: the PSO stage of the hybrid, seeded with the GA run's ``seeds`` best distinct
    individuals at zero velocity, ``iterations`` iterations; its curve starts (index 0)
    at the GA's best, so its iteration count is counted after the GA stage, as the
    paper's "converges in 13 iterations" is. The three use independent streams spawned
    from ``seed``.
    """
    s = _seed(seed)
    ga_rng, pso_rng, hybrid_rng = (np.random.default_rng(c)
                                   for c in np.random.SeedSequence(s).spawn(3))
    thr = v.positive("threshold", threshold)
    g = ga(rastrigin, RASTRIGIN_BOUNDS, ga_rng, population=population, generations=iterations,
           keep=seeds)
    p = pso(rastrigin, RASTRIGIN_BOUNDS, pso_rng, particles=population, iterations=iterations,
            c1=c1, c2=c2)
    h = pso(rastrigin, RASTRIGIN_BOUNDS, hybrid_rng, iterations=iterations, c1=c1, c2=c2,
            init_x=g.top_x, init_values=g.top_values)
    return {"ga": ConvergenceCurve("ga", g.history, thr),
            "pso": ConvergenceCurve("pso", p.history, thr),
            "pso-ga": ConvergenceCurve("pso-ga", h.history, thr)}
