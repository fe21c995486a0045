"""Ranges kept next to the fields they bound: ``gate_mm: float = bounded(10.0, 1, 100, "mm")``.

A :class:`Bound` (closed interval, unit, whole number or not) is the dataclass field's
metadata; the class's ``__post_init__`` checks its bounded fields with
:func:`check_fields`, and every reader of the range -- the TUI's forms and their
"allowed" hints, the procedure options' fields, the command line -- takes it from there
(:func:`bound_of`) instead of writing it again or probing the checker with a bad value.
Messages name the field, the range with its unit and the value:
``gate_mm must be within [1, 100] mm, got 200``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from control.text import Msg

T = TypeVar("T")

_KEY = "bound"


@dataclass(frozen=True)
class Bound:
    """The closed interval ``[lo, hi]`` in ``unit`` ('' for ratios); ``integer``: the
    field holds whole numbers."""

    lo: float
    hi: float
    unit: str = ""
    integer: bool = False

    @property
    def text(self) -> str:
        """``[1, 100] mm`` -- the range as messages and hints write it."""
        return f"[{self.lo:g}, {self.hi:g}]{' ' + self.unit if self.unit else ''}"

    def contains(self, value: Any) -> bool:
        """A number (not a bool), finite, within the interval (whole if ``integer``)."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        if not math.isfinite(value) or not self.lo <= value <= self.hi:
            return False
        return not self.integer or float(value).is_integer()

    def check(self, name: str, value: Any) -> None:
        """``ValueError`` ``<name> must be within <range>, got <value>`` (whole numbers:
        ``must be a whole number within``) unless :meth:`contains`."""
        if not self.contains(value):
            raise ValueError(self.refusal(name, value))

    def refusal(self, name: str, value: Any) -> Msg:
        """The message of :meth:`check` for ``value`` (a whole sentence per variant)."""
        if self.integer:
            return Msg("{name} must be a whole number within {range}, got {value!r}",
                       name=name, range=self.text, value=value)
        return Msg("{name} must be within {range}, got {value!r}",
                   name=name, range=self.text, value=value)


def bounded(default: T, lo: float, hi: float, unit: str = "", *, integer: bool = False) -> T:
    """A dataclass field with ``default`` and its :class:`Bound` as metadata."""
    return dataclasses.field(default=default, metadata={
        _KEY: Bound(float(lo), float(hi), unit, integer)})


def bound_of(cls: Any, name: str) -> Bound | None:
    """The :class:`Bound` of field ``name`` of dataclass ``cls`` (an instance or a class),
    or None when the field has none."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            found = f.metadata.get(_KEY)
            return found if isinstance(found, Bound) else None
    return None


def bounds(cls: Any) -> dict[str, Bound]:
    """Every bounded field of ``cls`` and its :class:`Bound`, in declaration order."""
    return {f.name: f.metadata[_KEY] for f in dataclasses.fields(cls)
            if isinstance(f.metadata.get(_KEY), Bound)}


def check_fields(obj: Any, check: Callable[[str, Any, Bound], None] | None = None) -> None:
    """Check every bounded field of the dataclass instance ``obj`` (in declaration order)
    with ``check(name, value, bound)`` (default :meth:`Bound.check`)."""
    for name, b in bounds(obj).items():
        value = getattr(obj, name)
        if check is None:
            b.check(name, value)
        else:
            check(name, value, b)
