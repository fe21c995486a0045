"""Argparse types for the subcommands' numeric options: finite and bounded at parse time.

``type=number(lo, hi, unit)`` turns the option's text into a float, refusing NaN,
infinities and anything outside its range before a command does any work (no engine
started, no array allocated). The message names the range and the bad text; the parser
(``app.cli``) puts the option in front, so a bad value reads, on one line::

    fertibench simulate: error: --horizon-s must be within (0, 3600] s, got '1e12' (see
    fertibench simulate --help)

``whole(lo, hi)`` does the same for counts and seeds, ``time_scale`` for
``--time-scale`` (:func:`app.engine.clock.parse_time_scale`).

argparse keeps only the text of an ``ArgumentTypeError``, so these messages are rendered
when raised, in the process's language (``app.cli`` sets it before parsing). They are the
fields' own sentences (``{name} must be within {range}, got {value!r}``, the same as
:meth:`app.bounds.Bound.check`) with the name left empty; the parser puts the option in
front of a text in :data:`FIELD_LESS` (:func:`field_less`).
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable

from app.engine.clock import TIME_SCALE_RANGE, parse_time_scale
from app.i18n import render
from control.text import Msg, message_of

__all__ = ["DURATION_MAX_S", "FIELD_LESS", "field_less", "number", "time_scale", "whole"]

#: The type errors raised, as rendered without the field's name: ``app.cli`` puts the
#: option's name in front of these (``--x must be ...``, ``--x 必须 ...``).
FIELD_LESS: set[str] = set()


def _without_name(msg: Msg, arg: str) -> str:
    """``msg`` rendered now with its name argument ``arg`` empty (remembered)."""
    text = render(Msg(msg.template, **{**msg.args, arg: ""})).strip()
    FIELD_LESS.add(text)
    return text

#: Longest ``--duration-s`` of a run [s]: 7 days of bench time.
DURATION_MAX_S = 7 * 24 * 3600.0


def _interval(lo: float, hi: float, lo_open: bool, unit: str) -> str:
    u = f" {unit}" if unit else ""
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}]{u}"


def number(lo: float, hi: float, unit: str = "", *,
           lo_open: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite float within ``[lo, hi]`` (``(lo, hi]`` if ``lo_open``)."""
    allowed = _interval(lo, hi, lo_open, unit)

    def refused(text: str) -> argparse.ArgumentTypeError:
        return argparse.ArgumentTypeError(_without_name(Msg(
            "{name} must be within {range}, got {value!r}", name="", range=allowed,
            value=text), "name"))

    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise refused(text) from None
        inside = lo < x <= hi if lo_open else lo <= x <= hi
        if not (math.isfinite(x) and inside):
            raise refused(text)
        return x

    parse.__name__ = "number"  # argparse names the type in some messages
    return parse


def whole(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse type: a whole number within ``[lo, hi]`` (``"1e3"`` is not one)."""
    allowed = f"[{lo}, {hi}]"

    def refused(text: str) -> argparse.ArgumentTypeError:
        return argparse.ArgumentTypeError(_without_name(Msg(
            "{name} must be a whole number within {range}, got {value!r}", name="",
            range=allowed, value=text), "name"))

    def parse(text: str) -> int:
        try:
            n = int(text.strip())
        except ValueError:
            raise refused(text) from None
        if not lo <= n <= hi:
            raise refused(text)
        return n

    parse.__name__ = "whole"
    return parse


def time_scale(text: str) -> float | str:
    """An argparse type for ``--time-scale``: ``max`` or a number in TIME_SCALE_RANGE."""
    try:
        return parse_time_scale(text)
    except ValueError:
        lo, hi = TIME_SCALE_RANGE
        raise argparse.ArgumentTypeError(_without_name(Msg(
            "{name} must be 'max' or a number within [{lo:g}, {hi:g}] (times real time), "
            "got {value!r}", name="", lo=lo, hi=hi, value=text), "name")) from None


def field_less(exc: BaseException, name: str) -> str:
    """An argparse type's message from a field check's ``exc`` (``{name} must be ...``):
    rendered now with the field's name left empty (the parser names the option), or,
    for a message of another shape, its text without ``name`` in front."""
    msg = message_of(exc)
    if msg is not None:
        for arg, value in msg.args.items():
            if value == name and msg.template.startswith(f"{{{arg}}} "):
                return _without_name(msg, arg)
    return render(exc).removeprefix(f"{name} ")


_ROLE = re.compile(r":[a-z]+:`~?(?:[\w.]+\.)?([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")


def plain_help(doc: str) -> str:
    """A module docstring as ``--help`` text: the reStructuredText markup the docstrings
    use for the API docs (``:class:`control.granular.GranularController```, double
    backquotes) read as plain words in a terminal."""
    return _LITERAL.sub(r"\1", _ROLE.sub(r"\1", doc))
