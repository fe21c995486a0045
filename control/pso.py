"""Particle swarm optimisation (G13-15) and the paper's PSO-GA hybrid, over any
vectorised objective ``f(X[N, D]) -> values[N]`` to minimise (see :mod:`control.ga`).

PSO, per iteration ``k = 0..K-1`` (G14, with the inertia of G15)::

    v <- w_k v + c1 r1 (p_i - x) + c2 r2 (g - x),   x <- x + v
    w_k = w_max - (w_max - w_min) k / (K - 1)        (0.9 -> 0.6, first and last exact)

``r1, r2`` uniform in [0, 1) per particle and dimension, ``p_i`` the particle's best
position, ``g`` the swarm's best. Defaults are the paper's: c1 = c2 = 0.5, inertia
0.9 -> 0.6, initial velocity 0. Bounds: a coordinate leaving the box is **clipped** to
the bound and that velocity component set to 0 (the particle does not keep pushing
into the wall). No separate velocity limit: with w <= 0.9 and c1 + c2 = 1 the swarm is
inside the convergent region of the (w, c) plane. Personal and global bests are
updated only on strict improvement, so the best value never gets worse.

Plain PSO starts from positions uniform in the bounds (same zero velocity). The PSO-GA
hybrid (:func:`pso_ga`) runs :func:`control.ga.ga`, then seeds one particle on each of
the GA's 10 best distinct individuals (G13, "the best 10 GA parameter sets") at zero
velocity, and refines them for 50 iterations; their values are known, so the seeds are
not re-evaluated.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Unpack

import numpy as np

from control import _validate as v
from control.ga import (
    Archive,
    Bounds,
    GaOptions,
    Objective,
    SearchResult,
    check_bounds,
    evaluate,
    ga,
)
from control.text import Msg


def pso(objective: Objective, bounds: Bounds, rng: np.random.Generator, *, particles: int = 10,
        iterations: int = 50, c1: float = 0.5, c2: float = 0.5, w_max: float = 0.9,
        w_min: float = 0.6, init_x: np.ndarray | None = None,
        init_values: np.ndarray | None = None, keep: int = 10,
        progress: Callable[[int, int], None] | None = None) -> SearchResult:
    """Minimise ``objective`` over ``bounds`` with PSO (module docstring).

    ``init_x`` [P, D] seeds the positions (``particles`` is then P); ``init_values``
    their known objective values. ``progress(done, total)`` is called per iteration.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(Msg("rng must be a numpy.random.Generator (np.random.default_rng(seed))"))
    lo, hi = check_bounds(bounds)
    d = lo.size
    k_max = v.count("iterations", iterations, 0)
    c1 = v.non_negative("c1", c1)
    c2 = v.non_negative("c2", c2)
    w_hi, w_lo = v.finite("w_max", w_max), v.finite("w_min", w_min)
    n_keep = v.count("keep", keep, 1)
    if init_x is None:
        n = v.count("particles", particles, 1)
        x = lo + (hi - lo) * rng.random((n, d))
    else:
        x = v.array("init_x", init_x, ndim=2).copy()
        if x.shape[1] != d:
            raise ValueError(Msg("init_x must have {d} columns (one per bound), got {count}",
                                 d=d, count=x.shape[1]))
        if np.any(x < lo) or np.any(x > hi):
            raise ValueError(Msg("init_x must lie inside the bounds"))
        n = x.shape[0]
    if init_values is None:
        f = evaluate(objective, x)
        evaluations = n
    else:
        f = v.array("init_values", init_values).copy()
        if f.shape != (n,):
            raise ValueError(Msg("init_values must have shape ({n},), got {shape}",
                                 n=n, shape=f.shape))
        evaluations = 0
    vel = np.zeros((n, d))
    p_x, p_f = x.copy(), f.copy()
    g = int(np.argmin(p_f))
    history = np.empty(k_max + 1)
    history[0] = p_f[g]
    archive = Archive(n * (k_max + 1), d)
    archive.add(x, f)
    for k in range(k_max):
        w = w_hi - (w_hi - w_lo) * k / max(k_max - 1, 1)
        r = rng.random((2, n, d))
        vel = w * vel + c1 * r[0] * (p_x - x) + c2 * r[1] * (p_x[g] - x)
        x = x + vel
        out = (x < lo) | (x > hi)
        np.clip(x, lo, hi, out=x)
        vel[out] = 0.0
        f = evaluate(objective, x)
        evaluations += n
        better = f < p_f
        p_x[better], p_f[better] = x[better], f[better]
        g = int(np.argmin(p_f))
        history[k + 1] = p_f[g]
        archive.add(x, f)
        if progress is not None:
            progress(k + 1, k_max)
    top_x, top_f = archive.top(n_keep)
    return SearchResult(p_x[g].copy(), float(p_f[g]), history, top_x, top_f, evaluations)


@dataclass(frozen=True)
class HybridResult:
    """PSO-GA outcome: the GA stage, the PSO stage seeded from it, and the overall best
    (the PSO stage's, which is never worse than the GA's)."""

    ga: SearchResult
    pso: SearchResult

    @property
    def best_x(self) -> np.ndarray:
        return self.pso.best_x

    @property
    def best_value(self) -> float:
        return self.pso.best_value

    @property
    def evaluations(self) -> int:
        return self.ga.evaluations + self.pso.evaluations


def pso_ga(objective: Objective, bounds: Bounds, rng: np.random.Generator, *,
           population: int = 50,
           generations: int = 200, seeds: int = 10, iterations: int = 50,
           c1: float = 0.5, c2: float = 0.5, w_max: float = 0.9, w_min: float = 0.6,
           progress: Callable[[int, int], None] | None = None,
           **ga_options: Unpack[GaOptions]) -> HybridResult:
    """GA (paper settings) then PSO seeded by its ``seeds`` best distinct individuals."""
    n_seeds = v.count("seeds", seeds, 1)
    total = generations + iterations

    def ga_progress(done: int, _total: int) -> None:
        if progress is not None:
            progress(done, total)

    def pso_progress(done: int, _total: int) -> None:
        if progress is not None:
            progress(generations + done, total)

    stage1 = ga(objective, bounds, rng, population=population, generations=generations,
                keep=n_seeds, progress=ga_progress, **ga_options)
    stage2 = pso(objective, bounds, rng, iterations=iterations, c1=c1, c2=c2, w_max=w_max,
                 w_min=w_min, init_x=stage1.top_x, init_values=stage1.top_values,
                 keep=n_seeds, progress=pso_progress)
    return HybridResult(stage1, stage2)
