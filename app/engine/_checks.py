"""Argument checks shared by the engine infrastructure modules.

Each helper returns the cleaned value or raises ``ValueError``/``TypeError`` whose message
names the field, the value and what was expected, so a bad configuration value fails at
construction time with a message the operator can act on.
"""

from __future__ import annotations

import re
from typing import Any

# finite/positive have one definition, in control: re-exported for the engine modules.
from control._validate import finite, positive  # noqa: F401
from control.text import Msg

_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")


def whole(name: str, value: Any, minimum: int = 0) -> int:
    """An ``int`` (not a bool) >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(Msg("{name} must be a whole number, got {value!r}",
                             name=name, value=value))
    if value < minimum:
        raise ValueError(Msg("{name} must be >= {minimum}, got {value}",
                             name=name, minimum=minimum, value=value))
    return value


def text(name: str, value: Any, *, allow_empty: bool = False) -> str:
    """A ``str`` without line breaks (it ends up in one-line headers and messages)."""
    if not isinstance(value, str):
        raise ValueError(Msg("{name} must be a string, got {value!r}", name=name, value=value))
    if not allow_empty and not value.strip():
        raise ValueError(Msg("{name} must not be empty", name=name))
    if "\n" in value or "\r" in value:
        raise ValueError(Msg("{name} must be a single line, got {value!r}",
                             name=name, value=value))
    return value


def identifier(name: str, value: Any, max_len: int = 64) -> str:
    """A short name made of letters, digits, '_', '.', '-' (file names, keys, kinds)."""
    if not isinstance(value, str) or not _NAME_RE.match(value) or len(value) > max_len:
        raise ValueError(
            Msg("{name} must be 1-{max_len} characters of letters, digits, '_', '.', '-' (not "
                "starting with '.' or '-'), got {value!r}",
                name=name, max_len=max_len, value=value)
        )
    return value


#: Longest operator name or material description [characters].
PERSON_TEXT_MAX = 80


def person_text(name: str, value: Any, max_len: int = PERSON_TEXT_MAX) -> str:
    """An operator name or a material (or a reason): text of at most ``max_len``
    characters without control characters (it goes into log headers, the store and the
    reports); surrounding blanks are dropped, ``""`` means not recorded."""
    if not isinstance(value, str):
        raise ValueError(Msg("{name} must be text of at most {max_len} characters, got "
                             "{value!r}",
                             name=name, max_len=max_len, value=value))
    value = value.strip()
    if len(value) > max_len or any(not c.isprintable() for c in value):
        raise ValueError(Msg("{name} must be text of at most {max_len} printable characters "
                             "(no line breaks or control characters), got {value!r}",
                             name=name, max_len=max_len, value=value))
    return value
