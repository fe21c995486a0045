"""A tiny TOML writer (the standard library's ``tomllib`` only reads).

Writes what the app stores: a mapping of scalars (str, bool, int, float), lists of
scalars, nested tables (dict) and arrays of tables (list of dicts), e.g. the gain
schedule layout of :meth:`control.schedule.GainSchedule.to_dict`::

    key = "voltage_v"

    [[segments]]
    low = 4.0
    ...

Floats are written with ``repr`` (shortest round-trip form), so ``tomllib.loads(dumps(d))
== d`` for every supported value; ``inf`` and ``nan`` use TOML's spellings. Anything else
(None, dates, mixed lists of tables and scalars) raises ``ValueError`` naming the key.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n",
            "\f": "\\f", "\r": "\\r"}


def _string(s: str) -> str:
    """A TOML basic string: quote, backslash and control characters (U+0000-U+001F and
    U+007F, which TOML forbids raw) escaped; everything else as is (UTF-8)."""
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _key(k: Any) -> str:
    if not isinstance(k, str):
        raise ValueError(f"TOML keys must be strings, got {k!r}")
    return k if _BARE_KEY.match(k) else _string(k)


def _scalar(value: Any, where: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, list):
        if any(isinstance(x, (list, Mapping)) for x in value):
            raise ValueError(f"{where}: nested lists are not supported")
        return "[" + ", ".join(_scalar(x, where) for x in value) + "]"
    raise ValueError(f"{where}: cannot write {type(value).__name__} value {value!r} as TOML")


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(x, Mapping) for x in value)


def _table(data: Mapping[str, Any], path: list[str], out: list[str]) -> None:
    where = ".".join(path) or "<root>"
    for k, val in data.items():
        if not (isinstance(val, Mapping) or _is_table_array(val)):
            out.append(f"{_key(k)} = {_scalar(val, f'{where}.{k}')}")
    for k, val in data.items():
        sub = [*path, _key(k)]
        if isinstance(val, Mapping):
            out.extend(["", f"[{'.'.join(sub)}]"])
            _table(val, sub, out)
        elif _is_table_array(val):
            for row in val:
                out.extend(["", f"[[{'.'.join(sub)}]]"])
                _table(row, sub, out)


def dumps(data: Mapping[str, Any], *, header: str | None = None) -> str:
    """TOML text for ``data``; ``header`` lines are written first as ``#`` comments."""
    if not isinstance(data, Mapping):
        raise ValueError("TOML document must be a mapping")
    out = [f"# {line}".rstrip() for line in header.splitlines()] if header else []
    _table(data, [], out)
    text = "\n".join(out).lstrip("\n") + "\n"
    return text
