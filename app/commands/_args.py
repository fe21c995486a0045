"""Argparse types for the subcommands' numeric options: finite and bounded at parse time.

``type=number(lo, hi, unit)`` turns the option's text into a float, refusing NaN,
infinities and anything outside its range before a command does any work (no engine
started, no array allocated). The message names the range and the bad text; the parser
(``app.cli``) puts the option in front, so a bad value reads, on one line::

    fertibench simulate: error: --horizon-s must be within (0, 3600] s, got '1e12' (see
    fertibench simulate --help)

``whole(lo, hi)`` does the same for counts and seeds, ``time_scale`` for
``--time-scale`` (:func:`app.engine.clock.parse_time_scale`).
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable

from app.engine.clock import parse_time_scale
from control.text import Msg

__all__ = ["DURATION_MAX_S", "number", "time_scale", "whole"]

#: Longest ``--duration-s`` of a run [s]: 7 days of bench time.
DURATION_MAX_S = 7 * 24 * 3600.0


def _interval(lo: float, hi: float, lo_open: bool, unit: str) -> str:
    u = f" {unit}" if unit else ""
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}]{u}"


def number(lo: float, hi: float, unit: str = "", *,
           lo_open: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite float within ``[lo, hi]`` (``(lo, hi]`` if ``lo_open``)."""
    allowed = f"must be within {_interval(lo, hi, lo_open, unit)}"

    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(Msg("{allowed}, got {text!r}",
                                                 allowed=allowed, text=text)) from None
        inside = lo < x <= hi if lo_open else lo <= x <= hi
        if not (math.isfinite(x) and inside):
            raise argparse.ArgumentTypeError(Msg("{allowed}, got {text!r}",
                                                 allowed=allowed, text=text))
        return x

    parse.__name__ = "number"  # argparse names the type in some messages
    return parse


def whole(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse type: a whole number within ``[lo, hi]`` (``"1e3"`` is not one)."""
    allowed = f"must be a whole number within [{lo}, {hi}]"

    def parse(text: str) -> int:
        try:
            n = int(text.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(Msg("{allowed}, got {text!r}",
                                                 allowed=allowed, text=text)) from None
        if not lo <= n <= hi:
            raise argparse.ArgumentTypeError(Msg("{allowed}, got {text!r}",
                                                 allowed=allowed, text=text))
        return n

    parse.__name__ = "whole"
    return parse


def time_scale(text: str) -> float | str:
    """An argparse type for ``--time-scale``: ``max`` or a number in TIME_SCALE_RANGE."""
    try:
        return parse_time_scale(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("time_scale ")) from None


_ROLE = re.compile(r":[a-z]+:`~?(?:[\w.]+\.)?([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``")


def plain_help(doc: str) -> str:
    """A module docstring as ``--help`` text: the reStructuredText markup the docstrings
    use for the API docs (``:class:`control.granular.GranularController```, double
    backquotes) read as plain words in a terminal."""
    return _LITERAL.sub(r"\1", _ROLE.sub(r"\1", doc))
