"""Texts of the procedures built from several messages, keeping every code.

A list of problems or notes is shown joined (``"a; b"``); joining their ``str`` would drop
the codes, so :func:`joined` nests them in ``"{first}; {rest}"`` messages, which each
client renders in its language (the separator is translated too).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from control.text import Msg, from_field, message_of

__all__ = ["joined", "stored"]


def joined(items: Sequence[str]) -> str:
    """``items`` joined by ``"; "`` as one message (its English text is exactly
    ``"; ".join(items)``); plain strings are kept as they are. ``""`` when empty."""
    parts = [message_of(i) or i for i in items]
    if not parts:
        return ""
    out = parts[-1]
    for part in reversed(parts[:-1]):
        out = Msg("{first}; {rest}", first=part, rest=out)
    return out


def stored(data: Mapping[str, Any], key: str) -> Any:
    """Text field ``key`` of a stored point as a message again (its code under
    ``key + "_msg"``); a summary built from points passes it on with this."""
    return from_field(data, key)
