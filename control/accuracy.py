"""Bench-test accuracy figures: precision theta (G17), error %, repetition statistics.

* (G17) ``theta = (1 - |G1 - G2| / G2) * 100`` [%], ``G1`` the actual (weighed) mass,
  ``G2`` the theoretical mass [g].  theta <= 100, equal only when G1 == G2; it goes
  negative when G1 > 2 * G2.
* Flowmeter test (G Table 3): ``error = |measured - weighed| / weighed * 100`` [%],
  "measured" being the mass derived from the Hall speed through G5 and G4.

Pass/fail limits (:class:`AccuracyLimits`): theta >= 95 % for every run, and a
coefficient of variation <= 7.8 % -- the default taken from NY/T 1003 (stability of the
total discharge of a fertilizer applicator); both are editable.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from control import _validate as v
from control.text import Msg

__all__ = [
    "precision_theta_pct",
    "error_pct",
    "RepetitionStats",
    "repetition_stats",
    "AccuracyLimits",
    "DEFAULT_LIMITS",
    "evaluate",
    "G_TABLE3_SPEED_RPM",
    "G_TABLE3_MEASURED_G",
    "G_TABLE3_WEIGHED_G",
    "G_TABLE3_GATE_MM",
]

ArrayLike = float | Sequence[float] | np.ndarray


def _frozen(values: Sequence[float]) -> np.ndarray:
    a = np.array(values, dtype=float)
    a.flags.writeable = False
    return a


#: G Table 3 (flowmeter accuracy test, gate 10 mm, 1-min runs): shaft speed [r/min],
#: Hall-derived ("measured") mass [g] and weighed mass [g].  The paper's printed error
#: column disagrees with these data in some rows (e.g. 3, 35, 58 r/min); use error_pct.
G_TABLE3_GATE_MM = 10.0
G_TABLE3_SPEED_RPM = _frozen([3, 11, 19, 27, 35, 43, 50, 58])
G_TABLE3_MEASURED_G = _frozen([60.56, 251.34, 475.23, 699.88, 884.24, 1088.65, 1293.05, 1476.02])
G_TABLE3_WEIGHED_G = _frozen([59.67, 249.50, 480.01, 705.42, 885.08, 1081.45, 1276.50, 1451.90])


def _masses(name: str, value: ArrayLike, *, strictly_positive: bool) -> np.ndarray:
    a = v.array(name, value, ndim=None)
    if a.size == 0:
        raise ValueError(Msg("{name} needs at least 1 value(s), got 0", name=name))
    if strictly_positive and np.any(a <= 0.0):
        raise ValueError(Msg("{name} must be > 0 g", name=name))
    if not strictly_positive and np.any(a < 0.0):
        raise ValueError(Msg("{name} must be >= 0 g", name=name))
    return a


def _out(result: np.ndarray) -> float | np.ndarray:
    return float(result) if result.ndim == 0 else result


def precision_theta_pct(actual_g: ArrayLike, theoretical_g: ArrayLike) -> float | np.ndarray:
    """Precision theta [%] of G17 from actual (weighed) and theoretical masses [g].

    Accepts scalars (returns float) or arrays (broadcast, returns ndarray).
    """
    g1 = _masses("actual_g", actual_g, strictly_positive=False)
    g2 = _masses("theoretical_g", theoretical_g, strictly_positive=True)
    try:
        diff = np.abs(g1 - g2)
    except ValueError:
        raise ValueError(
            Msg("actual_g shape {actual} and theoretical_g shape {theoretical} do not match",
                actual=g1.shape, theoretical=g2.shape)
        ) from None
    return _out((1.0 - diff / g2) * 100.0)


def error_pct(measured_g: ArrayLike, weighed_g: ArrayLike) -> float | np.ndarray:
    """Relative error [%] ``|measured - weighed| / weighed * 100`` (G Table 3).

    Accepts scalars (returns float) or arrays (broadcast, returns ndarray).
    """
    m = _masses("measured_g", measured_g, strictly_positive=False)
    w = _masses("weighed_g", weighed_g, strictly_positive=True)
    try:
        diff = np.abs(m - w)
    except ValueError:
        raise ValueError(
            Msg("measured_g shape {measured} and weighed_g shape {weighed} do not match",
                measured=m.shape, weighed=w.shape)
        ) from None
    return _out(diff / w * 100.0)


@dataclass(frozen=True)
class RepetitionStats:
    """Statistics of repeated runs, in the unit of the values (cv_pct in %).

    ``sd`` is the sample standard deviation (ddof = 1).  With one value it is not
    estimable and is reported as 0.0 (so is ``cv_pct``); :func:`evaluate` refuses to
    judge the CV on fewer than ``AccuracyLimits.min_repetitions`` values.
    """

    mean: float
    sd: float
    cv_pct: float
    min: float
    max: float
    n: int


def repetition_stats(values: Sequence[float] | np.ndarray) -> RepetitionStats:
    """Mean, sample SD (ddof=1), CV [%] = sd / |mean| * 100, min, max and n of ``values``.

    The CV needs a non-zero mean (``ValueError`` otherwise, unless all values are 0).
    """
    a = v.array("values", values)
    n = int(a.size)
    mean = float(a.mean())
    sd = float(a.std(ddof=1)) if n > 1 else 0.0
    if sd == 0.0:
        cv = 0.0
    elif mean == 0.0:
        raise ValueError(Msg("values have a zero mean: coefficient of variation undefined"))
    else:
        cv = sd / abs(mean) * 100.0
    return RepetitionStats(mean=mean, sd=sd, cv_pct=cv, min=float(a.min()), max=float(a.max()), n=n)


@dataclass(frozen=True)
class AccuracyLimits:
    """Pass limits: every theta >= ``theta_min_pct`` [%]; CV <= ``cv_max_pct`` [%].

    ``cv_max_pct`` = 7.8 % is the default from NY/T 1003 (editable).  The CV is judged
    only with at least ``min_repetitions`` values.
    """

    theta_min_pct: float = 95.0
    cv_max_pct: float = 7.8
    min_repetitions: int = 2

    def __post_init__(self) -> None:
        v.in_range("theta_min_pct", self.theta_min_pct, 0.0, 100.0, "%")
        v.non_negative("cv_max_pct", self.cv_max_pct)
        v.count("min_repetitions", self.min_repetitions, minimum=1)


DEFAULT_LIMITS = AccuracyLimits()


def evaluate(
    thetas_pct: Sequence[float] | np.ndarray,
    limits: AccuracyLimits = DEFAULT_LIMITS,
    *,
    masses_g: Sequence[float] | np.ndarray | None = None,
) -> tuple[bool, list[str]]:
    """Judge a test: ``(passed, reasons)``; ``reasons`` lists every failed criterion.

    ``thetas_pct`` are the runs' precisions [%].  Each must reach
    ``limits.theta_min_pct`` (the worst run decides, not the mean).  The CV criterion
    uses ``masses_g`` (the repeated catches [g] of one setting) when given, otherwise
    the thetas themselves; with fewer than ``limits.min_repetitions`` values it fails.
    """
    if not isinstance(limits, AccuracyLimits):
        raise ValueError(Msg("limits must be an AccuracyLimits, got {type}",
                             type=type(limits).__name__))
    th = v.array("thetas_pct", thetas_pct)
    reasons: list[str] = []  # Msg: the client renders them in its language
    low = np.flatnonzero(th < limits.theta_min_pct)
    if low.size:
        worst = int(np.argmin(th))
        reasons.append(Msg(
            "theta below {theta_min_pct:g} % in {low} of {runs} run(s) (worst "
            "{worst_pct:.2f} % at run {worst})", theta_min_pct=limits.theta_min_pct,
            low=int(low.size), runs=int(th.size), worst_pct=float(th[worst]), worst=worst))
    if masses_g is not None:
        cv_values = v.array("masses_g", masses_g)
        if np.any(cv_values < 0.0):
            raise ValueError(Msg("masses_g must be >= 0 g"))
    else:
        cv_values = th
    stats = repetition_stats(cv_values)
    if stats.n < limits.min_repetitions:
        reasons.append(
            Msg("CV of masses needs at least {minimum} repetitions, got {n}",
                minimum=limits.min_repetitions, n=stats.n) if masses_g is not None else
            Msg("CV of thetas needs at least {minimum} repetitions, got {n}",
                minimum=limits.min_repetitions, n=stats.n))
    elif stats.cv_pct > limits.cv_max_pct:
        reasons.append(
            Msg("CV of masses {cv_pct:.2f} % > {cv_max_pct:g} % allowed",
                cv_pct=stats.cv_pct, cv_max_pct=limits.cv_max_pct) if masses_g is not None else
            Msg("CV of thetas {cv_pct:.2f} % > {cv_max_pct:g} % allowed",
                cv_pct=stats.cv_pct, cv_max_pct=limits.cv_max_pct))
    return (not reasons, reasons)
