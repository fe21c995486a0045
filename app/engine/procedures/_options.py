"""Option checks shared by the procedures' options dataclasses.

Every check raises ``ValueError`` whose message starts with the option's name, then the
allowed range and the bad value, e.g. ``catch_s must be within [5, 600] s, got 2``.
:meth:`ProcedureOptions.from_dict` reads options from JSON/TOML-like dicts strictly (an
unknown key or a wrong type is an error naming ``options.<key>``), reusing the config
reader so the messages look the same as for the bench configuration.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any, TypeVar

from app.bounds import bound_of, bounds
from app.config import build
from control.text import Msg

__all__ = ["ProcedureOptions", "bounded_numbers", "check_bounded", "number", "numbers",
           "one_of", "set_field", "typed_number", "whole_number"]

T = TypeVar("T", bound="ProcedureOptions")


def _unit(unit: str) -> str:
    """The unit symbol as the messages append it to a range (`` kg/h``; none: empty)."""
    return f" {unit}" if unit else ""


def number(name: str, value: Any, lo: float, hi: float, unit: str = "") -> float:
    """A finite number (not a bool) within the closed interval [lo, hi]."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(Msg("{name} must be a number within [{lo:g}, {hi:g}]{unit}, got "
                             "{value!r}",
                             name=name, lo=lo, hi=hi, unit=_unit(unit), value=value))
    x = float(value)
    if not math.isfinite(x):  # NaN/inf are no JSON: the message carries their text
        raise ValueError(Msg("{name} must be within [{lo:g}, {hi:g}]{unit}, got {value}",
                             name=name, lo=lo, hi=hi, unit=_unit(unit), value=repr(value)))
    if not lo <= x <= hi:
        raise ValueError(Msg("{name} must be within [{lo:g}, {hi:g}]{unit}, got {value!r}",
                             name=name, lo=lo, hi=hi, unit=_unit(unit), value=value))
    return x


def whole_number(name: str, value: Any, lo: int, hi: int) -> int:
    """An ``int`` (not a bool) within [lo, hi]."""
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(Msg("{name} must be a whole number within [{lo}, {hi}], got {value!r}",
                             name=name, lo=lo, hi=hi, value=value))
    return value


def numbers(name: str, values: Any, lo: float, hi: float, unit: str = "", *,
            min_len: int = 1, max_len: int = 100, distinct: bool = True) -> tuple[float, ...]:
    """A list of numbers each within [lo, hi], ``min_len``..``max_len`` long."""
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
        raise ValueError(Msg("{name} must be a list of numbers, got {values!r}",
                             name=name, values=values))
    if not min_len <= len(values) <= max_len:
        raise ValueError(Msg("{name} must list {min_len} to {max_len} values, got {values_len}",
                             name=name, min_len=min_len, max_len=max_len, values_len=len(values)))
    out = []
    for i, x in enumerate(values):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) \
                or not lo <= x <= hi:
            if isinstance(x, float) and not math.isfinite(x):
                raise ValueError(Msg("{name} values must be within [{lo:g}, {hi:g}]{unit}, got "
                                     "{value} at index {index}", name=name, lo=lo, hi=hi,
                                     unit=_unit(unit), value=repr(x), index=i))
            raise ValueError(Msg("{name} values must be within [{lo:g}, {hi:g}]{unit}, got "
                                 "{value!r} at index {index}",
                                 name=name, lo=lo, hi=hi, unit=_unit(unit), value=x, index=i))
        out.append(float(x))
    if distinct and len(set(out)) != len(out):
        dup = next(x for x in out if out.count(x) > 1)
        raise ValueError(Msg("{name} must not repeat a value, got {value:g}{unit} twice",
                             name=name, value=dup, unit=_unit(unit)))
    return tuple(out)


def check_bounded(options: Any) -> None:
    """Check every scalar option whose range is its field's bound (app.bounds): numbers
    with :func:`number`, whole numbers with :func:`whole_number` (their messages). List
    options are checked by :func:`bounded_numbers`."""
    for name, b in bounds(options).items():
        value = getattr(options, name)
        if isinstance(value, list | tuple):
            continue
        if b.integer:
            whole_number(name, value, int(b.lo), int(b.hi))
        else:
            number(name, value, b.lo, b.hi, b.unit)


def bounded_numbers(options: Any, name: str, **kwargs: Any) -> tuple[float, ...]:
    """:func:`numbers` for list option ``name`` with its field's bound (``kwargs``:
    ``min_len``, ``max_len``, ``distinct``)."""
    b = bound_of(options, name)
    if b is None:
        raise TypeError(Msg("option {name} has no bound (app.bounds.bounded)", name=name))
    return numbers(name, getattr(options, name), b.lo, b.hi, b.unit, **kwargs)


def one_of(name: str, value: Any, allowed: Sequence[str]) -> str:
    """One of the ``allowed`` strings."""
    if value not in allowed:
        raise ValueError(Msg("{name} must be one of {choices}, got {value!r}",
                             name=name, choices=', '.join(map(repr, allowed)), value=value))
    return value


def set_field(obj: Any, name: str, value: Any) -> None:
    """Normalise a field of a frozen dataclass in ``__post_init__`` (lists -> tuples)."""
    object.__setattr__(obj, name, value)


@dataclasses.dataclass(frozen=True)
class ProcedureOptions:
    """Base of the procedures' options: strict dict round trip for the run's meta."""

    def to_dict(self) -> dict[str, Any]:
        """The options as a JSON-ready dict (tuples become lists)."""
        return {k: (list(v) if isinstance(v, tuple) else v)
                for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls: type[T], data: Mapping[str, Any] | None) -> T:
        """Options from a dict, strictly; missing keys take their defaults.

        Raises ``ValueError`` naming ``options.<key>`` for an unknown key, a wrong type
        or a value out of range.
        """
        if data is None:
            return cls()
        if not isinstance(data, Mapping):
            raise ValueError(Msg("options must be a dict, got {data!r}", data=data))
        return build(cls, data, "options")


def typed_number(name: str, value: Any, lo: float, hi: float, unit: str = "") -> float:
    """A number typed by the operator (a number or its text, decimal point) in [lo, hi]."""
    if isinstance(value, str):
        try:
            value = float(value.strip())
        except ValueError:
            raise ValueError(Msg("{name} must be a number within [{lo:g}, {hi:g}]{unit}, got "
                                 "{value!r}",
                                 name=name, lo=lo, hi=hi, unit=_unit(unit), value=value)) from None
    return number(name, value, lo, hi, unit)
