"""Step-response metrics and the two papers' fitness functions.

Conventions shared by every function here (each metric is also defined in its own
docstring, python-control style):

* ``t_s`` is a 1-D array of sample times in seconds, strictly increasing, non-negative,
  with ``t_s[0]`` the step instant (it may be 0). Every reported *time* (peak time,
  settling time, the ``t`` weighting of ITAE/ITSE) is measured from ``t_s[0]``; the rise
  time is a duration. At least two samples are required (a horizon of length > 0).
* ``y`` is the response sampled at ``t_s`` (same length), ``target`` the setpoint and
  ``initial`` the value the step starts from (``None`` -> ``y[0]``). The step change
  ``target - initial`` must be nonzero; its sign gives the step direction, so downward
  steps are handled like upward ones.
* The error is ``e = target - y``.
* Scaling: rise, peak and settling times and the overshoot % depend only on the
  normalised response ``(y - initial) / (target - initial)``, so they do not change when
  ``y``, ``target`` and ``initial`` are all multiplied by the same positive constant
  (exactly so for powers of two). The error, the steady-state error and the integrals
  scale with the constant (IAE, ITAE linearly; ISE, ITSE quadratically).

Pure numpy; no I/O, clocks or randomness.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from control import _validate as v
from control.text import Msg

__all__ = [
    "PAPER_J_WEIGHTS",
    "StepMetrics",
    "granular_fitness_j",
    "iae",
    "ise",
    "itae",
    "itse",
    "liquid_itae",
    "settling_time_s",
    "step_metrics",
]

#: Weights (w1, w2, w3) of the granular paper's fitness J (G8).
PAPER_J_WEIGHTS: tuple[float, float, float] = (0.001, 0.999, 2.0)

#: Fraction of the horizon averaged for the steady-state error.
_STEADY_STATE_FRACTION = 0.1
#: Rise-time levels as fractions of the step change.
_RISE_LO, _RISE_HI = 0.1, 0.9


# --------------------------------------------------------------------------- validation
def _times(t_s: Any) -> np.ndarray:
    t = v.array("t_s", t_s, min_len=2)
    if t[0] < 0.0:
        raise ValueError(Msg("t_s must be non-negative (elapsed seconds), got t_s[0] = {t0:g}",
                             t0=t[0]))
    dt = np.diff(t)
    if not np.all(dt > 0.0):
        k = int(np.argmax(dt <= 0.0))
        raise ValueError(
            Msg("t_s must be strictly increasing, got t_s[{k}] = {t_k:g} and t_s[{k_next}] = "
                "{t_next:g}",
                k=k, t_k=t[k], k_next=k + 1, t_next=t[k + 1])
        )
    return t


def _series(t_s: Any, name: str, values: Any) -> tuple[np.ndarray, np.ndarray]:
    t = _times(t_s)
    x = v.array(name, values, min_len=2)
    if x.shape != t.shape:
        raise ValueError(Msg("{name} must have the same length as t_s ({expected}), got {count}",
                             name=name, expected=t.size, count=x.size))
    return t, x


def _step(
    t_s: Any, y: Any, target: Any, initial: Any
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Validated (t, y, target, initial) with a nonzero step change."""
    t, yy = _series(t_s, "y", y)
    r = v.finite("target", target)
    y0 = float(yy[0]) if initial is None else v.finite("initial", initial)
    if r == y0:
        raise ValueError(
            Msg("target must differ from the initial value (zero step change): target = {r:g}, "
                "initial = {y0:g}",
                r=r, y0=y0)
        )
    return t, yy, r, y0


def _band(band: Any) -> float:
    b = v.positive("band", band)
    if b >= 1.0:
        raise ValueError(Msg("band must be a fraction in (0, 1), got {b:g}", b=b))
    return b


# --------------------------------------------------------------------------- pieces
def _crossing_time(t: np.ndarray, z: np.ndarray, level: float) -> float | None:
    """First time the normalised response ``z`` reaches ``level`` (linear interpolation).

    Returns ``t[0]`` if ``z[0]`` is already at or past the level, ``None`` if never.
    """
    above = z >= level
    if not above.any():
        return None
    i = int(np.argmax(above))
    if i == 0:
        return float(t[0])
    frac = (level - z[i - 1]) / (z[i] - z[i - 1])  # z[i-1] < level <= z[i]
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def _settling(t: np.ndarray, y: np.ndarray, r: float, y0: float, band: float) -> float | None:
    outside = np.abs(y - r) > band * abs(r - y0)
    if outside[-1]:
        return None
    if not outside.any():
        return 0.0
    last_out = int(np.flatnonzero(outside)[-1])
    return float(t[last_out + 1] - t[0])


def _trapz(t: np.ndarray, f: np.ndarray) -> float:
    return float(np.trapezoid(f, t))


# --------------------------------------------------------------------------- integrals
def iae(t_s: Any, e: Any) -> float:
    """Integral of absolute error, ``IAE = ∫ |e(t)| dt`` over ``[t_s[0], t_s[-1]]``.

    Trapezoid rule on the given samples (no resampling); ``e`` is the error sampled at
    ``t_s`` (same length), usually ``target - y``.
    """
    t, err = _series(t_s, "e", e)
    return _trapz(t, np.abs(err))


def ise(t_s: Any, e: Any) -> float:
    """Integral of squared error, ``ISE = ∫ e(t)² dt``, trapezoid rule on the samples."""
    t, err = _series(t_s, "e", e)
    return _trapz(t, err * err)


def itae(t_s: Any, e: Any) -> float:
    """Integral of time-weighted absolute error, ``ITAE = ∫ t·|e(t)| dt``.

    ``t`` is measured from ``t_s[0]`` (the step instant), so shifting the clock does not
    change the value. Trapezoid rule on the samples; compare :func:`liquid_itae`.
    """
    t, err = _series(t_s, "e", e)
    return _trapz(t, (t - t[0]) * np.abs(err))


def itse(t_s: Any, e: Any) -> float:
    """Integral of time-weighted squared error, ``ITSE = ∫ t·e(t)² dt``.

    ``t`` measured from ``t_s[0]``; trapezoid rule on the samples.
    """
    t, err = _series(t_s, "e", e)
    return _trapz(t, (t - t[0]) * err * err)


def liquid_itae(e: Any, period_s: Any) -> float:
    """The liquid paper's ITAE fitness (L31): ``E = Σ_k |e(kT)|·kT·T``, ``k = 0..N``.

    ``e[k]`` is the error at the k-th sample of a uniformly sampled run with period
    ``T = period_s`` (``k`` starts at 0 at the step instant). This is a rectangle sum,
    not the trapezoid :func:`itae`: on the same uniform grid ``t = kT`` the two differ
    only by the last sample's half weight, ``liquid_itae = itae + ½·|e_N|·N·T²`` (the
    ``k = 0`` term is zero in both). A single sample gives 0.
    """
    err = v.array("e", e, min_len=1)
    period = v.positive("period_s", period_s)
    k = np.arange(err.size, dtype=float)
    return float(np.sum(np.abs(err) * k) * period * period)


# --------------------------------------------------------------------------- settling
def settling_time_s(
    t_s: Any, y: Any, target: Any, band: float = 0.02, initial: Any = None
) -> float | None:
    """Settling time: when the response enters, for good, the band around the target.

    The band is ``|y - target| <= band·|target - initial|`` (``band`` a fraction of the
    step change, default 2 %). The settling time is the time, measured from ``t_s[0]``,
    of the first sample of the final run of in-band samples, i.e. the earliest sample
    instant after which every remaining sample is inside the band. It is a sample-instant
    definition: no interpolation between samples, so it is resolved to one sample period.
    Returns ``0.0`` if every sample is in the band and ``None`` when the last sample is
    outside ("never settles inside the horizon") -- never a made-up number.
    """
    t, yy, r, y0 = _step(t_s, y, target, initial)
    return _settling(t, yy, r, y0, _band(band))


# --------------------------------------------------------------------------- step metrics
@dataclass(frozen=True)
class StepMetrics:
    """Step-response metrics returned by :func:`step_metrics` (definitions there).

    Times in seconds from the step instant ``t_s[0]`` (the rise time is a duration);
    ``band`` is the settling band used, as a fraction of the step change.
    """

    rise_time_s: float | None
    peak_time_s: float
    overshoot_pct: float
    settling_time_s: float | None
    steady_state_error: float
    iae: float
    ise: float
    itae: float
    itse: float
    band: float

    def to_dict(self) -> dict[str, float | None]:
        """Plain dict of the metrics (``band`` left out; ``None`` kept as ``None``)."""
        return {
            "rise_time_s": self.rise_time_s,
            "peak_time_s": self.peak_time_s,
            "settling_time_s": self.settling_time_s,
            "overshoot_pct": self.overshoot_pct,
            "steady_state_error": self.steady_state_error,
            "iae": self.iae,
            "ise": self.ise,
            "itae": self.itae,
            "itse": self.itse,
        }


def step_metrics(
    t_s: Any, y: Any, target: Any, *, band: float = 0.02, initial: Any = None
) -> StepMetrics:
    """Step-response metrics of ``y`` sampled at ``t_s`` for a step ``initial -> target``.

    With ``Δ = target - initial`` (nonzero; ``initial = None`` means ``y[0]``), the
    normalised response ``z = (y - initial) / Δ`` and ``e = target - y``:

    rise_time_s
        10–90 % rise time: ``t90 - t10``, where ``tX`` is the first time ``z`` reaches
        ``X`` (linear interpolation between the two samples around the crossing; ``t_s[0]``
        if ``z[0]`` is already there). ``None`` if ``z`` never reaches 0.9.
    peak_time_s
        Time from ``t_s[0]`` of the largest excursion in the step direction, i.e. of the
        first sample where ``z`` is maximal (the last sample for a monotone rise).
    overshoot_pct
        ``max(0, (peak - target) / Δ) × 100`` with ``peak`` the value at the peak time,
        i.e. ``max(0, max z - 1) × 100``; sampled, not interpolated.
    settling_time_s
        As :func:`settling_time_s` with ``band``: time of the first sample of the final
        in-band run, ``None`` if the last sample is outside the band.
    steady_state_error
        ``target - mean(y)`` over the last 10 % of the horizon, i.e. the samples with
        ``t >= t_s[-1] - 0.1·(t_s[-1] - t_s[0])`` (always at least the last sample).
        Positive when the response ends short of an upward target.
    iae, ise, itae, itse
        :func:`iae`, :func:`ise`, :func:`itae`, :func:`itse` of ``e`` (trapezoid rule,
        ``t`` from ``t_s[0]``).
    """
    t, yy, r, y0 = _step(t_s, y, target, initial)
    b = _band(band)
    z = (yy - y0) / (r - y0)

    t10 = _crossing_time(t, z, _RISE_LO)
    t90 = _crossing_time(t, z, _RISE_HI)
    rise = None if t90 is None or t10 is None else t90 - t10

    i_peak = int(np.argmax(z))
    overshoot = max(0.0, float(z[i_peak] - 1.0) * 100.0)

    horizon = t[-1] - t[0]
    tail = t >= t[-1] - _STEADY_STATE_FRACTION * horizon
    tail[-1] = True
    e = r - yy
    return StepMetrics(
        rise_time_s=rise,
        peak_time_s=float(t[i_peak] - t[0]),
        overshoot_pct=overshoot,
        settling_time_s=_settling(t, yy, r, y0, b),
        steady_state_error=float(r - np.mean(yy[tail])),
        iae=_trapz(t, np.abs(e)),
        ise=_trapz(t, e * e),
        itae=_trapz(t, (t - t[0]) * np.abs(e)),
        itse=_trapz(t, (t - t[0]) * e * e),
        band=b,
    )


# --------------------------------------------------------------------------- fitness J
def granular_fitness_j(
    t_s: Any,
    y: Any,
    target: Any,
    *,
    w1: float = PAPER_J_WEIGHTS[0],
    w2: float = PAPER_J_WEIGHTS[1],
    w3: float = PAPER_J_WEIGHTS[2],
    band: float = 0.02,
    unsettled_penalty_s: float | None = None,
    initial: Any = None,
) -> float:
    """The granular paper's GA fitness (G8), to minimise.

    ``J = w1·∫ t e² dt + w2·∫ t |e| dt + w3·t_set`` with ``e = target - y`` in the
    response's units, the integrals as :func:`itse` and :func:`itae` (true integrals,
    trapezoid rule, ``t`` from ``t_s[0]``) and ``t_set`` the settling time of
    :func:`settling_time_s` with ``band``. Defaults are the paper's weights
    :data:`PAPER_J_WEIGHTS` = (0.001, 0.999, 2.0).

    When the response never settles inside the horizon, ``t_set`` is replaced by the
    finite penalty ``unsettled_penalty_s``; its default (``None``) is **twice the horizon
    length**, ``2·(t_s[-1] - t_s[0])``, so an unsettled run always scores worse on this
    term than any run that settles within the same horizon. A zero weight drops its term
    entirely (``0·x = 0``). Returns a finite float for finite inputs, never NaN.

    Note (DOMAIN §4): with true integrals the ``w3·t_set`` term dominates J and moves in
    sample steps, so J is flat over wide regions of gain space.
    """
    t, yy, r, y0 = _step(t_s, y, target, initial)
    b = _band(band)
    weights = (v.non_negative("w1", w1), v.non_negative("w2", w2), v.non_negative("w3", w3))
    if unsettled_penalty_s is None:
        penalty = 2.0 * float(t[-1] - t[0])
    else:
        penalty = v.non_negative("unsettled_penalty_s", unsettled_penalty_s)

    settle = _settling(t, yy, r, y0, b)
    e = r - yy
    tau = t - t[0]
    terms = (
        _trapz(t, tau * e * e),
        _trapz(t, tau * np.abs(e)),
        penalty if settle is None else settle,
    )
    return float(sum(w * x for w, x in zip(weights, terms, strict=True) if w > 0.0))
