"""Argument checks shared by the whole ``control`` package.

Every public function of ``control`` validates its inputs with these helpers so that a
bad value fails with a ``ValueError`` whose message names the argument, the value and
the allowed range, instead of a NaN propagating or a numpy traceback.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from control.text import Msg


def finite(name: str, value: Any) -> float:
    """Return ``value`` as a float; reject NaN, infinities, booleans, strings, non-numbers."""
    if isinstance(value, bool | str | bytes):
        raise ValueError(Msg("{name} must be a number, got {value!r}", name=name, value=value))
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(Msg("{name} must be a number, got {value!r}", name=name, value=value)) from None
    if not math.isfinite(x):
        raise ValueError(Msg("{name} must be finite, got {value!r}", name=name, value=value))
    return x


def positive(name: str, value: Any) -> float:
    """A finite number > 0 (durations, periods, diameters)."""
    x = finite(name, value)
    if x <= 0.0:
        raise ValueError(Msg("{name} must be > 0, got {x:g}", name=name, x=x))
    return x


def non_negative(name: str, value: Any) -> float:
    """A finite number >= 0."""
    x = finite(name, value)
    if x < 0.0:
        raise ValueError(Msg("{name} must be >= 0, got {x:g}", name=name, x=x))
    return x


def in_range(name: str, value: Any, lo: float, hi: float, unit: str = "") -> float:
    """A finite number inside the closed interval [lo, hi]."""
    x = finite(name, value)
    if not lo <= x <= hi:
        if unit:
            raise ValueError(Msg("{name} must be within [{lo:g}, {hi:g}] {unit}, got {x:g} {unit}",
                                 name=name, lo=lo, hi=hi, unit=unit, x=x))
        raise ValueError(Msg("{name} must be within [{lo:g}, {hi:g}], got {x:g}",
                             name=name, lo=lo, hi=hi, x=x))
    return x


def count(name: str, value: Any, minimum: int = 0) -> int:
    """An integer count >= ``minimum`` (pulse counts, population sizes)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, (float, np.floating)) and float(value).is_integer():
            value = int(value)
        else:
            raise ValueError(Msg("{name} must be a whole number, got {value!r}",
                                 name=name, value=value))
    v = int(value)
    if v < minimum:
        raise ValueError(Msg("{name} must be >= {minimum}, got {v}",
                             name=name, minimum=minimum, v=v))
    return v


def array(name: str, value: Any, *, ndim: int | None = 1, min_len: int = 1) -> np.ndarray:
    """A finite float array with at least ``min_len`` elements (along axis 0)."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(Msg("{name} must be an array of numbers", name=name)) from None
    if ndim is not None and a.ndim != ndim:
        raise ValueError(Msg("{name} must be {ndim}-dimensional, got shape {shape}",
                             name=name, ndim=ndim, shape=a.shape))
    n = a.shape[0] if a.ndim else 1
    if n < min_len:
        raise ValueError(Msg("{name} needs at least {min_len} value(s), got {n}",
                             name=name, min_len=min_len, n=n))
    if not np.all(np.isfinite(a)):
        raise ValueError(Msg("{name} contains NaN or infinite values", name=name))
    return a
