"""Robust segmented PSO-GA tuning of the Hall-predictive PID on the sensor-faithful kernel.

The paper's structure is kept -- one parameter set per voltage segment (G §3.4), each
tuned by PSO-GA at its reference speed -- but every candidate is scored on
:mod:`control.hall_sim`: the compiled controller that the engine runs, fed by simulated
Hall edges and PLC registers, on a *grid of plants* around the calibration, with the
metrics taken on the true speed.

Decisions:

* Parameters per segment: ``kp`` [V per r/min] in [0, 2], ``ki_per_s`` in [0, 1],
  ``kd_s`` in [0, 1] (the paper's box, :data:`control.tuning.PAPER_GAIN_BOUNDS`) and the
  edge correction gain ``correction`` in [0.05, 1].
* Plant grid (:class:`RobustSpec`): the nominal plant and the 8 corners of gain ±5 %,
  dead zone ±0.05 V, lag ±20 % (the issue's narrow grid), each at two starting shaft
  phases, with the magnet ring's spacing errors drawn from ``seed`` at ``edge_jitter``.
* Cases: from rest to the reference and from each neighbouring segment's reference
  (after 4 s + 4 edge periods there under the same parameters), and from rest to each
  manual preset whose voltage falls in the segment (:data:`DEFAULT_PRESETS_RPM`: the
  operating points a technician uses most), each over ``bound + 20`` edge periods at its
  target (capped at 60 s), the band 2 % of the step.
* Cost of one plant (dimensionless, 1 = exactly at its allowance):
  ``settling / allowance`` (an unsettled response counts 3) ``+ overshoot beyond its
  allowance / 2 % + |steady error| beyond 0.5 % / 0.5 % + tail peak-to-peak beyond 1 % /
  1 %``. The settling allowance is ``bound + 0.3 s`` on the nominal plant and
  ``bound + 4 edge periods + 1 s`` elsewhere; the overshoot allowance (in % of the step)
  is 2 % plus what
  the plant forces open loop before the first edge period can be measured: the
  feed-forward mismatch ``|g (n* - a dz) - n*| / n*`` (the issue's figure) or, where it is
  larger, the overshoot of the minimum-time rise on a plant with a shorter lag or a
  higher gain (:func:`boost_mismatch_pct`: at 35 r/min with gain +5 %, dead zone
  -0.05 V and lag -20 % the rise is 19.6 % past the target when the model arrives, 7.4 %
  is the feed-forward mismatch -- the issue's allowance alone is not reachable by any
  controller that meets the nominal bound). A nominal plant's cost beyond 1 weighs
  :data:`NOMINAL_PENALTY` times more (its bound is a requirement, not one plant among
  many). The robust fitness is the *number* of (case, plant) pairs whose cost exceeds 1
  (each misses its allowance) plus the mean cost (which ranks candidates with as many
  misses). The worst plant's cost plus the mean was used first: it spent the search on
  one plant nothing passes and left others failing that could pass.
* The paper's J (G8) of the chosen parameters on the nominal plant is reported beside
  the robust fitness (on the true speed: ITSE, ITAE, settling time).
* Search sizes (:data:`ROBUST_SEARCH`): GA 30 x 20 generations, then PSO 10 particles x
  20 iterations -- smaller than the paper's 50 x 200 because each evaluation is 18
  closed loops of up to 60 s per case; both cores run the population (numba
  ``prange``); the issue's budget is 10 s of wall time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from control import _validate as v
from control import hall_sim as hs
from control._types import FloatArray
from control.calibration import PAPER_CALIBRATION, Calibration
from control.granular import minimum_time_bound_s
from control.hall_control import model_vector
from control.metrics import PAPER_J_WEIGHTS
from control.pid import PIDGains
from control.plants import GranularMotor
from control.rates import per_motor_flow_from_kg_h
from control.schedule import SEGMENT_REFERENCE_RPM, GainSchedule, GainSegment
from control.tuning import PAPER_GAIN_BOUNDS, SEGMENT_EDGES_V, Progress, SearchSettings

ROBUST_BOUNDS = (*PAPER_GAIN_BOUNDS, (0.05, 1.0))
ROBUST_SEARCH = SearchSettings(population=30, generations=20, particles=10, iterations=20)
UNSETTLED_COST = 3.0
#: Shaft speeds [r/min] of the manual presets 150 / 100 / 50 kg/h on the paper's
#: calibration with the default machine (2 motors, gate 10 mm): the operating points a
#: technician uses most, tuned as cases of their segments.
DEFAULT_PRESETS_RPM = tuple(
    PAPER_CALIBRATION.speed_for_flow_rpm(per_motor_flow_from_kg_h(q, 2), 10.0)
    for q in (150.0, 100.0, 50.0))
#: Extra weight of the nominal plant's cost beyond 1 (its allowance).
NOMINAL_PENALTY = 10.0


def edge_period_s(speed_rpm: float) -> float:
    """Time between two shaft edges at ``speed_rpm`` (4 magnets) [s]."""
    return 60.0 / (4.0 * v.positive("speed_rpm", speed_rpm))


@dataclass(frozen=True)
class RobustSpec:
    """The plant grid and window of the robust fitness (module docstring)."""

    gain_pct: float = 5.0
    dead_zone_v: float = 0.05
    lag_pct: float = 20.0
    phases: tuple[float, ...] = (0.25, 0.75)
    edge_jitter: float = 0.005
    window_edges: int = 20
    max_horizon_s: float = 60.0

    def __post_init__(self) -> None:
        v.in_range("gain_pct", self.gain_pct, 0.0, 50.0, "%")
        v.in_range("dead_zone_v", self.dead_zone_v, 0.0, 1.0, "V")
        v.in_range("lag_pct", self.lag_pct, 0.0, 80.0, "%")
        v.in_range("edge_jitter", self.edge_jitter, 0.0, 0.1)
        v.count("window_edges", self.window_edges, 2)

    def plants(self, seed: int) -> list[hs.HallPlant]:
        rng = np.random.default_rng([v.count("seed", seed), 4])
        jitter = np.clip(rng.normal(0.0, self.edge_jitter, 4), -0.3, 0.3)
        offsets = (float(jitter[0]), float(jitter[1]), float(jitter[2]), float(jitter[3]))
        return hs.plant_grid(self.gain_pct, self.dead_zone_v, self.lag_pct,
                             phases=self.phases, magnet_offsets=offsets)

    def case(self, target_rpm: float, calibration: Calibration,
             speed0_rpm: float = 0.0) -> hs.HallCase:
        bound = step_bound_s(speed0_rpm, target_rpm, calibration)
        horizon = min(self.max_horizon_s, bound + self.window_edges * edge_period_s(target_rpm))
        warm = min(self.max_horizon_s, 4.0 + 4 * edge_period_s(speed0_rpm)) \
            if speed0_rpm > 0 else 0.0
        return hs.HallCase(target_rpm, horizon_s=round(horizon, 1), speed0_rpm=speed0_rpm,
                           warm_s=round(warm, 1))


def nominal_bound_s(target_rpm: float, calibration: Calibration, lag_s: float = 1.0) -> float:
    """Minimum-time bound (2 %, full voltage from rest) on the calibration's own plant."""
    motor = GranularMotor(gain_rpm_per_v=calibration.speed.slope_rpm_per_v,
                          offset_rpm=calibration.speed.intercept_rpm, lag_s=lag_s,
                          stop_voltage_v=calibration.stop_voltage_v,
                          max_voltage_v=calibration.max_voltage_v)
    return minimum_time_bound_s(target_rpm, motor=motor)


def step_bound_s(speed0_rpm: float, target_rpm: float, calibration: Calibration,
                 lag_s: float = 1.0, sample_time_s: float = 0.1) -> float:
    """Minimum-time bound [s] of a step ``speed0 -> target`` (2 % of the step) with 0-5 V
    on the calibration's plant: full voltage up, 0 V down, whole samples."""
    n0 = v.non_negative("speed0_rpm", speed0_rpm)
    n1 = v.positive("target_rpm", target_rpm)
    if n0 == 0.0:
        return nominal_bound_s(n1, calibration, lag_s)
    band = 0.02 * abs(n1 - n0)
    n_max = calibration.speed.slope_rpm_per_v * calibration.max_voltage_v \
        + calibration.speed.intercept_rpm
    if n1 > n0:
        t = -lag_s * np.log((n_max - (n1 - band)) / (n_max - n0))
    else:
        t = -lag_s * np.log((n1 + band) / n0)
    return float(np.ceil(max(float(t), 0.0) / sample_time_s - 1e-9) * sample_time_s)


def ff_mismatch_pct(plant: hs.HallPlant, target_rpm: float, calibration: Calibration) -> float:
    """|n_plant(u_ff) - n*| / n* [%]: the error the feed-forward makes before any edge."""
    a = calibration.speed.slope_rpm_per_v
    n = plant.gain_factor * (target_rpm - a * plant.dead_zone_v)
    return abs(n - target_rpm) / target_rpm * 100.0


def boost_mismatch_pct(plant: hs.HallPlant, target_rpm: float, calibration: Calibration,
                       model_lag_s: float = 1.0, speed0_rpm: float = 0.0) -> float:
    """Overshoot [% of the step] the minimum-time move forces on this plant before any
    edge period can tell.

    The model-based controller holds full voltage (up) or 0 V (down) until its *model*
    reaches the target (``t_sw = -T ln((n_lim - n*)/(n_lim - n0))``), then the
    feed-forward. A plant with a shorter lag or a higher gain is already past the target
    at ``t_sw``; nothing can undo that before the shaft has turned two pulse spacings
    (the first period). This, or the feed-forward mismatch if larger, is the open-loop
    part of the overshoot.
    """
    a, b = calibration.speed.slope_rpm_per_v, calibration.speed.intercept_rpm
    vmax = calibration.max_voltage_v
    n0, n1 = speed0_rpm, target_rpm
    up = n1 > n0
    lim_model = a * vmax + b if up else 0.0
    lim_true = plant.gain_factor * a * (vmax + b / a - plant.dead_zone_v) if up else 0.0
    if (lim_model - n1) * (lim_model - n0) <= 0.0 or lim_model == n0:
        return 0.0
    t_sw = -model_lag_s * np.log((lim_model - n1) / (lim_model - n0))
    n_sw = lim_true + (n0 - lim_true) * np.exp(-t_sw / (model_lag_s * plant.lag_factor))
    past = (n_sw - n1) if up else (n1 - n_sw)
    return float(max(0.0, past / abs(n1 - n0)) * 100.0)


def overshoot_allowance_pct(plant: hs.HallPlant, target_rpm: float,
                            calibration: Calibration, model_lag_s: float = 1.0,
                            speed0_rpm: float = 0.0) -> float:
    """2 % (of the step) plus the open-loop overshoot this plant forces: the feed-forward
    mismatch at the target or the minimum-time move's, whichever is larger."""
    if _nominal(plant):
        return 2.0
    step = abs(target_rpm - speed0_rpm)
    ff = ff_mismatch_pct(plant, target_rpm, calibration) * target_rpm / step
    return 2.0 + max(ff, boost_mismatch_pct(plant, target_rpm, calibration, model_lag_s,
                                            speed0_rpm))


def plant_costs(metrics: np.ndarray, plants: Sequence[hs.HallPlant], target_rpm: float,
                calibration: Calibration, speed0_rpm: float = 0.0) -> np.ndarray:
    """Cost [N, P] of metrics [N, P, 6] (module docstring)."""
    bound = step_bound_s(speed0_rpm, target_rpm, calibration)
    pe = edge_period_s(target_rpm)
    allow_ts = np.array([bound + 0.3 if _nominal(p) else bound + 4 * pe + 1.0
                         for p in plants])
    allow_os = np.array([overshoot_allowance_pct(p, target_rpm, calibration,
                                                 speed0_rpm=speed0_rpm) for p in plants])
    ts = metrics[..., 0]
    settle = np.where(np.isnan(ts), UNSETTLED_COST, ts / allow_ts)
    over = np.maximum(0.0, metrics[..., 1] - allow_os) / 2.0
    steady = np.maximum(0.0, np.abs(metrics[..., 2]) - 0.5) / 0.5
    tail = np.maximum(0.0, metrics[..., 3] - 1.0) / 1.0
    cost = settle + over + steady + tail
    # The nominal plant's bound is a hard requirement, not one plant among many.
    nominal = np.array([_nominal(p) for p in plants])
    penalty = np.where(nominal, NOMINAL_PENALTY * np.maximum(0.0, cost - 1.0), 0.0)
    total: FloatArray = cost + penalty
    return total


def _nominal(p: hs.HallPlant) -> bool:
    return p.gain_factor == 1.0 and p.dead_zone_v == 0.0 and p.lag_factor == 1.0


class RobustObjective:
    """``f(X[N, 4]) -> fitness[N]`` over the plant grid at one reference speed: from rest
    and from each neighbouring reference in ``from_rpm`` (a change between segments)."""

    def __init__(self, target_rpm: float, spec: RobustSpec, seed: int, *,
                 calibration: Calibration = PAPER_CALIBRATION, model_lag_s: float = 1.0,
                 from_rpm: Sequence[float] = (),
                 extra_steps: Sequence[tuple[float, float]] = ()):
        self.target_rpm = target_rpm
        self.calibration = calibration
        self.plants = spec.plants(seed)
        self.cases = [spec.case(target_rpm, calibration)] + [
            spec.case(target_rpm, calibration, speed0_rpm=n0) for n0 in from_rpm] + [
            spec.case(n1, calibration, speed0_rpm=n0) for n0, n1 in extra_steps]
        self.case = self.cases[0]
        self.model = model_vector(calibration, model_lag_s)
        self.evaluations = 0

    def metrics(self, x: np.ndarray, case: hs.HallCase | None = None) -> np.ndarray:
        return hs.population_metrics(self.model, self.plants, x, case or self.case)

    def costs(self, x: np.ndarray) -> np.ndarray:
        """Cost [N, cases x plants]."""
        return np.concatenate([
            plant_costs(self.metrics(x, c), self.plants, c.target_rpm, self.calibration,
                        c.speed0_rpm) for c in self.cases], axis=1)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        costs = self.costs(x)
        self.evaluations += x.shape[0]
        fitness: FloatArray = (costs > 1.0 + 1e-9).sum(axis=1) + costs.mean(axis=1)
        return fitness


@dataclass(frozen=True)
class RobustSegment:
    """One tuned segment: range [V], reference [r/min], parameters, robust fitness, the
    paper's J on the nominal plant and the worst plant's metrics."""

    low_v: float
    high_v: float
    reference_rpm: float
    gains: PIDGains
    correction: float
    fitness_value: float
    paper_j: float
    worst: dict[str, float]


@dataclass(frozen=True)
class RobustTuning:
    schedule: GainSchedule
    segments: tuple[RobustSegment, ...]
    seed: int
    spec: RobustSpec
    evaluations: int


def tune_robust_segmented(seed: int, *, spec: RobustSpec | None = None,
                          settings: SearchSettings | None = None,
                          calibration: Calibration = PAPER_CALIBRATION,
                          model_lag_s: float = 1.0,
                          references_rpm: Sequence[float] = SEGMENT_REFERENCE_RPM,
                          edges_v: Sequence[float] = SEGMENT_EDGES_V,
                          presets_rpm: Sequence[float] = DEFAULT_PRESETS_RPM,
                          progress: Progress = None) -> RobustTuning:
    """PSO-GA per segment on the robust fitness (module docstring); seeded, reproducible:
    segment ``i`` uses ``numpy.random.SeedSequence(seed, spawn_key=(i,))``. Each preset
    speed in ``presets_rpm`` is also a case of the segment its voltage falls in: from rest
    and from every other preset."""
    s = v.count("seed", seed, 0)
    spec = spec or RobustSpec()
    settings = settings or ROBUST_SEARCH
    segments, evaluations = [], 0
    total = len(references_rpm) * (settings.generations + settings.iterations)
    for i, ref in enumerate(references_rpm):
        high, low = edges_v[i], edges_v[i + 1]
        neighbours = [references_rpm[j] for j in (i - 1, i + 1)
                      if 0 <= j < len(references_rpm)]
        steps = [(n0, p) for p in presets_rpm
                 if low <= calibration.voltage_for_speed_v(p) < high
                 for n0 in (0.0,)]
        objective = RobustObjective(ref, spec, s, calibration=calibration,
                                    model_lag_s=model_lag_s, from_rpm=neighbours,
                                    extra_steps=steps)
        rng = np.random.default_rng(np.random.SeedSequence(s, spawn_key=(i,)))
        base = i * (settings.generations + settings.iterations)

        def tick(k: int, _n: int, base: int = base) -> None:
            if progress is not None:
                progress(base + k, total)

        result = settings.run("pso-ga", objective, ROBUST_BOUNDS, rng, tick)
        evaluations += objective.evaluations
        best = np.asarray(result.best_x, dtype=float)
        m = objective.metrics(best[None, :])[0]
        costs = plant_costs(m[None], objective.plants, ref, calibration)[0]
        worst = int(np.argmax(costs))
        nominal = m[0]
        w1, w2, w3 = PAPER_J_WEIGHTS
        t_s = nominal[0] if np.isfinite(nominal[0]) else 2 * objective.case.horizon_s
        paper_j = float(w1 * nominal[5] + w2 * nominal[4] + w3 * t_s)
        segments.append(RobustSegment(
            low, high, float(ref), PIDGains(*(float(x) for x in best[:3])), float(best[3]),
            float(result.best_value), paper_j,
            {name: float(val) for name, val in zip(hs.METRIC_NAMES, m[worst], strict=True)}))
    schedule = GainSchedule([GainSegment(sg.low_v, sg.high_v, sg.gains, sg.reference_rpm,
                                         sg.correction) for sg in segments], key="voltage_v")
    return RobustTuning(schedule, tuple(segments), s, spec, evaluations)
