"""Real-coded genetic algorithm of the granular paper (G §2.3), over any vectorised objective.

The objective is ``f(X[N, D]) -> values[N]`` to **minimise**, values finite and >= 0 (the
PID tuners pass :class:`control.popsim.PopulationObjective`; the Rastrigin check passes
:func:`control.tuning.rastrigin`). One generation, in this order:

1. **Selection** -- roulette wheel (G9) on the transform ``F = 1/(1 + f)``: the paper
   minimises J but G9 picks in proportion to a fitness to *maximise*; ``1/(1+f)`` is
   positive, bounded by 1 and keeps the order. N parents are drawn with replacement.
2. **Crossover** -- gene swap (G10-11): parents are paired in draw order (0-1, 2-3, ...);
   with probability ``crossover`` a pair swaps all genes after a cut point drawn
   uniformly in 1..D-1 (for D = 3 either (Ki, Kd) or Kd alone, G11's pattern).
3. **Mutation** -- additive (G12): each gene independently with probability ``mutation``
   gets ``x += delta``, ``delta ~ Normal(0, mutation_scale * (high - low))`` (10 % of the
   gene's range by default), then the gene is **clipped** to its bounds. Clipping, not
   reflection: the bounds of the PID gains are meaningful values (``kd = 0`` is a PI
   controller), and clipping lets the search land on them exactly.
4. **Elitism** -- the best individual of the generation (1 by default, ``elite``)
   replaces the first offspring unchanged, so the best value never gets worse.

The initial population is uniform in the bounds. ``generations`` counts offspring
generations, so the objective is evaluated on ``population * (generations + 1)`` points
minus the ``elite`` carried (not re-evaluated) each generation. The result also keeps the
``keep`` best *distinct* individuals seen in the whole run (a hall of fame): they seed
the PSO of the PSO-GA hybrid (G13), which would be inert if seeded with the final
population's copies of one individual. Every random draw comes from the
``numpy.random.Generator`` passed in, so a seed reproduces the run exactly.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeAlias, TypedDict

import numpy as np

from control import _validate as v
from control._types import FloatArray
from control.text import Msg

Objective = Callable[[np.ndarray], np.ndarray]
#: The search box: (low, high) per dimension, as pairs or a [D, 2] array.
Bounds: TypeAlias = Sequence[tuple[float, float]] | FloatArray


class GaOptions(TypedDict, total=False):
    """The GA's operator settings a caller may pass on (:func:`control.pso.pso_ga`)."""

    crossover: float
    mutation: float
    mutation_scale: float
    elite: int


@dataclass(frozen=True)
class SearchResult:
    """Outcome of a GA or PSO run.

    ``best_x`` [D] and ``best_value``: the best point found; ``history`` [iterations + 1]:
    best value so far after the initial population and after each generation/iteration;
    ``top_x`` [k, D] / ``top_values`` [k]: the best distinct points seen, best first;
    ``evaluations``: objective evaluations (points) used.
    """

    best_x: np.ndarray
    best_value: float
    history: np.ndarray
    top_x: np.ndarray
    top_values: np.ndarray
    evaluations: int


def check_bounds(bounds: Bounds) -> tuple[np.ndarray, np.ndarray]:
    """``bounds`` as (low[D], high[D]) from a [D, 2] array-like of (low, high) rows."""
    b = np.asarray(bounds, dtype=float)
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] < 1:
        raise ValueError(Msg("bounds must be a sequence of (low, high) pairs, got shape {shape}",
                             shape=b.shape))
    if not np.all(np.isfinite(b)) or np.any(b[:, 0] >= b[:, 1]):
        raise ValueError(Msg("bounds must be finite with low < high in every dimension"))
    return b[:, 0].copy(), b[:, 1].copy()


def evaluate(objective: Objective, x: np.ndarray) -> np.ndarray:
    """Call ``objective`` and check it returned one finite value >= 0 per row."""
    f = np.asarray(objective(x), dtype=float)
    if f.shape != (x.shape[0],):
        raise ValueError(Msg("objective must return shape ({rows},), got {shape}",
                             rows=x.shape[0], shape=f.shape))
    if not (f.min() >= 0.0 and f.max() < np.inf):  # NaN fails both comparisons
        raise ValueError(Msg("objective must return finite values >= 0"))
    return f


class Archive:
    """Every evaluated point, kept in preallocated arrays, for the best distinct ones.

    Ranking once at the end is cheaper than maintaining a hall of fame per generation.
    """

    def __init__(self, capacity: int, dims: int) -> None:
        self.x = np.empty((capacity, dims))
        self.f = np.empty(capacity)
        self.size = 0

    def add(self, x: np.ndarray, f: np.ndarray) -> None:
        n = f.size
        self.x[self.size:self.size + n] = x
        self.f[self.size:self.size + n] = f
        self.size += n

    def top(self, keep: int) -> tuple[np.ndarray, np.ndarray]:
        return best_distinct(self.x[:self.size], self.f[:self.size], keep)


def best_distinct(x: np.ndarray, f: np.ndarray, keep: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``keep`` best distinct rows of ``x`` by value ``f`` (ties: smaller coordinates)."""
    # Sort by value, then by the coordinates, so that identical rows are adjacent.
    order = np.lexsort((*x.T[::-1], f))
    sx, sf = x[order], f[order]
    distinct = np.ones(sx.shape[0], dtype=bool)
    distinct[1:] = np.any(sx[1:] != sx[:-1], axis=1) | (sf[1:] != sf[:-1])
    return sx[distinct][:keep], sf[distinct][:keep]


def ga(objective: Objective, bounds: Bounds, rng: np.random.Generator, *, population: int = 50,
       generations: int = 200, crossover: float = 0.7, mutation: float = 0.1,
       mutation_scale: float = 0.1, elite: int = 1, keep: int = 10,
       progress: Callable[[int, int], None] | None = None) -> SearchResult:
    """Minimise ``objective`` over the box ``bounds`` with the paper's GA (module docstring).

    Defaults are the paper's settings: population 50, 200 generations, crossover 0.7,
    mutation 0.1. ``progress(done, total)`` is called after each generation.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(Msg("rng must be a numpy.random.Generator (np.random.default_rng(seed))"))
    lo, hi = check_bounds(bounds)
    n = v.count("population", population, 2)
    gens = v.count("generations", generations, 0)
    pc = v.in_range("crossover", crossover, 0.0, 1.0)
    pm = v.in_range("mutation", mutation, 0.0, 1.0)
    scale = (hi - lo) * v.non_negative("mutation_scale", mutation_scale)
    n_elite = v.count("elite", elite, 0)
    if n_elite >= n:
        raise ValueError(Msg("elite must be < population ({n}), got {n_elite}",
                             n=n, n_elite=n_elite))
    n_keep = v.count("keep", keep, 1)
    d = lo.size

    x = lo + (hi - lo) * rng.random((n, d))
    f = evaluate(objective, x)
    evaluations = n
    history = np.empty(gens + 1)
    history[0] = f.min()
    archive = Archive(n * (gens + 1), d)
    archive.add(x, f)
    half = n // 2
    for g in range(gens):
        elite_idx = np.argsort(f, kind="stable")[:n_elite]
        elite_x, elite_f = x[elite_idx], f[elite_idx]
        # 1. roulette wheel on 1/(1+f)
        weights = 1.0 / (1.0 + f)
        cdf = np.cumsum(weights)
        picks = np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right")
        children = x[np.minimum(picks, n - 1)]  # min(): guards the r*cdf[-1] == cdf[-1] edge
        # 2. gene-swap crossover of pairs (0,1), (2,3), ...
        if d > 1:
            mate = rng.random(half) < pc
            cut = rng.integers(1, d, size=half)
            swap = mate[:, None] & (np.arange(d)[None, :] >= cut[:, None])
            a, b = children[0:2 * half:2], children[1:2 * half:2]
            a_new, b_new = np.where(swap, b, a), np.where(swap, a, b)
            children[0:2 * half:2], children[1:2 * half:2] = a_new, b_new
        # 3. additive mutation, clipped to the bounds
        hit = rng.random((n, d)) < pm
        children = children + hit * rng.normal(0.0, 1.0, (n, d)) * scale
        np.clip(children, lo, hi, out=children)
        # 4. elitism: the best carry over unchanged (and are not re-evaluated)
        children[:n_elite] = elite_x
        f_new = np.empty(n)
        f_new[:n_elite] = elite_f
        f_new[n_elite:] = evaluate(objective, children[n_elite:])
        evaluations += n - n_elite
        x, f = children, f_new
        history[g + 1] = min(history[g], f.min())
        archive.add(x[n_elite:], f[n_elite:])
        if progress is not None:
            progress(g + 1, gens)
    top_x, top_f = archive.top(n_keep)
    return SearchResult(top_x[0].copy(), float(top_f[0]), history, top_x, top_f, evaluations)
