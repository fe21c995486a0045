"""Bat algorithm (L24-29) searching the BP-PID network's initial weights (BA-BP-PID).

Each bat is a vector of the 35 initial weights of :mod:`control.bppid` (layout there);
its fitness is the paper's ITAE (L31, :func:`control.metrics.liquid_itae`) of the
closed-loop BP-PID -- the network learning online from those weights -- on the
sampled liquid line (:mod:`control.liquid_loop`), summed over the tuning setpoints.
Smaller is better.

Per iteration t = 1..iterations, for every bat i (paper's settings in brackets):

* frequency ``f_i = f_min + (f_max - f_min) beta``, beta ~ U[0, 1] (L24) [f in [0, 1]];
* velocity and position ``v_i += (z_i - z*) f_i``, ``z_new = z_i + v_i`` (L25-26);
* with probability ``1 - r_i`` a local walk replaces it:
  ``z_new = z* + eps <A>``, eps ~ U[-1, 1] per weight, ``<A>`` the mean loudness (L27);
* acceptance (Yang 2010, the canonical rule; the paper does not state one): the bat
  moves to ``z_new`` if ``F(z_new) <= F(z_i)`` **and** ``U[0,1] < A_i``; only then are
  its loudness and pulse rate updated, ``A_i <- alpha A_i`` (L28) and
  ``r_i <- r_i(0) (1 - exp(-gamma t))`` -- the canonical form of L29, whose printed
  version omits the iteration count t; initial ``A_i = 0.25``, ``r_i = r_i(0) = 0.5``,
  ``alpha = gamma = 0.9``;
* the global best ``z*`` is replaced by ``z_new`` whenever ``F(z_new) <= F(z*)``, accepted
  or not (as in Yang's reference code).

Decisions where the paper is silent:

* **Synchronous moves**: all bats of an iteration move relative to the best at the start
  of the iteration and are evaluated together -- one numba call per iteration
  evaluates the whole population (Yang's code updates z* inside the loop over bats).
  Acceptance and best updates then run in bat order.
* **Bounds**: the canonical velocity update has no inertia term and diverges unless the
  search is bounded, so positions are clipped to ``[-weight_bound, weight_bound]``
  (default 1: the range the paper draws initial weights from; Yang's "simple bounds")
  and velocities to the box width. The initial population is uniform in the box.
* **Early stop of a run** (exact, a speed-up only): a candidate's ITAE is needed exactly
  only if it can be accepted (``U < A_i``: threshold its bat's fitness) or become the
  best (threshold ``F(z*)``); the kernel stops a run once its partial sum, which only
  grows, passes that threshold. Every decision and the result are those of full runs.
* Every random number comes from ``numpy.random.default_rng(seed)`` in a fixed order,
  so a seed reproduces the weights exactly.

As the issue warns, with A = 0.25 and alpha = 0.9 the loudness, hence the acceptance
probability and the local-walk step, collapse after a few acceptances and the search
stagnates; the result is a good network, not the global optimum.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from control import _validate as v
from control.bppid import N_WEIGHTS, BPSettings, bp_pid_population
from control.liquid_loop import DEFAULT_SAMPLE_TIME_S, check_target, horizon_steps
from control.plants import LiquidLine
from control.text import Msg

__all__ = ["BatResult", "BatSettings", "tune_ba_bp_pid"]


@dataclass(frozen=True)
class BatSettings:
    """The paper's BA parameters (L §3) and the search box half-width."""

    loudness: float = 0.25
    pulse_rate: float = 0.5
    f_min: float = 0.0
    f_max: float = 1.0
    alpha: float = 0.9
    gamma: float = 0.9
    weight_bound: float = 1.0

    def __post_init__(self) -> None:
        v.in_range("loudness", self.loudness, 0.0, 1.0)
        v.in_range("pulse_rate", self.pulse_rate, 0.0, 1.0)
        v.finite("f_min", self.f_min)
        if v.finite("f_max", self.f_max) < self.f_min:
            raise ValueError(Msg("f_max must be >= f_min ({f_min:g}), got {f_max:g}",
                                 f_min=self.f_min, f_max=self.f_max))
        v.in_range("alpha", self.alpha, 0.0, 1.0)
        v.positive("gamma", self.gamma)
        v.positive("weight_bound", self.weight_bound)


@dataclass(frozen=True)
class BatResult:
    """Best initial weights (35,), their fitness, and the best fitness per iteration.

    ``convergence[0]`` is the best of the initial population, ``convergence[t]`` the
    best after iteration t. ``itae`` is the fitness of ``weights``: the L31 ITAE summed
    over ``targets_m3_h``. ``accepted`` counts the accepted moves (each one lowered a
    bat's loudness).
    """

    weights: np.ndarray
    itae: float
    convergence: np.ndarray
    seed: int
    population: int
    iterations: int
    targets_m3_h: tuple[float, ...]
    horizon_s: float
    sample_time_s: float
    accepted: int


def _targets(target_m3_h: float | Sequence[float], plant: LiquidLine) -> tuple[float, ...]:
    # np.ndim() tells a number (or 0-d array) from a sequence; mypy cannot narrow on it.
    values = ([cast(float, target_m3_h)] if np.ndim(target_m3_h) == 0
              else list(cast(Sequence[float], target_m3_h)))
    if not values:
        raise ValueError(Msg("target_m3_h needs at least one setpoint"))
    return tuple(check_target(r, plant) for r in values)


def tune_ba_bp_pid(seed: int, population: int = 50, iterations: int = 1000,
                   horizon_s: float = 50.0, sample_time_s: float = DEFAULT_SAMPLE_TIME_S,
                   target_m3_h: float | Sequence[float] = 0.6, *,
                   plant: LiquidLine | None = None, settings: BatSettings | None = None,
                   bp_settings: BPSettings | None = None) -> BatResult:
    """Search BP-PID initial weights with the bat algorithm (module docstring).

    ``seed`` seeds the only random generator; ``target_m3_h`` is one setpoint or a
    sequence (fitness = sum of their ITAEs), ``horizon_s`` the fitness horizon at
    ``sample_time_s``.
    """
    seed = v.count("seed", seed, 0)
    n_bats = v.count("population", population, 2)
    n_iter = v.count("iterations", iterations, 0)
    plant = plant or LiquidLine()
    targets = _targets(target_m3_h, plant)
    horizon_steps(horizon_s, sample_time_s)
    s = settings or BatSettings()
    bound = s.weight_bound

    def fitness(z: np.ndarray, thresholds: np.ndarray | None = None) -> np.ndarray:
        return bp_pid_population(z, targets, plant=plant, sample_time_s=sample_time_s,
                                 horizon_s=horizon_s, settings=bp_settings,
                                 thresholds=thresholds)

    rng = np.random.default_rng(seed)
    z = rng.uniform(-bound, bound, size=(n_bats, N_WEIGHTS))
    vel = np.zeros_like(z)
    fit = fitness(z)
    loud = np.full(n_bats, s.loudness)
    pulse = np.full(n_bats, s.pulse_rate)
    i_best = int(np.argmin(fit))
    best, best_fit = z[i_best].copy(), float(fit[i_best])
    curve = np.empty(n_iter + 1)
    curve[0] = best_fit
    accepted = 0
    vmax = 2.0 * bound
    for t in range(1, n_iter + 1):
        freq = s.f_min + (s.f_max - s.f_min) * rng.random(n_bats)
        local = rng.random(n_bats) > pulse
        eps = rng.uniform(-1.0, 1.0, size=(n_bats, N_WEIGHTS))
        u_accept = rng.random(n_bats)
        vel = np.clip(vel + (z - best) * freq[:, None], -vmax, vmax)
        cand = z + vel
        cand[local] = best + eps[local] * loud.mean()
        np.clip(cand, -bound, bound, out=cand)
        can_accept = u_accept < loud
        thresholds = np.where(can_accept, np.maximum(fit, best_fit), best_fit)
        f_new = fitness(cand, thresholds)
        for i in range(n_bats):
            if can_accept[i] and f_new[i] <= fit[i]:
                z[i] = cand[i]
                fit[i] = f_new[i]
                loud[i] *= s.alpha
                pulse[i] = s.pulse_rate * (1.0 - math.exp(-s.gamma * t))
                accepted += 1
            if f_new[i] <= best_fit:
                best, best_fit = cand[i].copy(), float(f_new[i])
        curve[t] = best_fit
    return BatResult(best, best_fit, curve, seed, n_bats, n_iter, targets, float(horizon_s),
                     float(sample_time_s), accepted)
