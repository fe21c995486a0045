"""JSON encoding shared by the store and the IPC protocol.

Values produced by the control code are often numpy scalars or arrays, which the stdlib
encoder rejects; anything with ``tolist()`` (numpy arrays and scalars) is converted
without importing numpy here. Output is strict JSON: NaN and infinities are not JSON, so
``dumps`` raises on them and ``dumps_lenient`` turns them into ``null``.
"""

from __future__ import annotations

import json
import math
from typing import Any

from control.text import Msg


def _default(obj: Any) -> Any:
    tolist = getattr(obj, "tolist", None)
    if callable(tolist):
        return tolist()
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    raise TypeError(Msg("{type_name} is not JSON serialisable", type_name=type(obj).__name__))


def _all_finite(value: Any) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(_all_finite(v) for v in value.values())
    if isinstance(value, list | tuple):
        return all(_all_finite(v) for v in value)
    return True


def payload(message: Msg) -> dict[str, Any] | None:
    """``message``'s code and arguments, or ``None`` when an argument is NaN or infinite
    (a refused reading of ``nan``): JSON cannot carry it, nor could a client format it
    (``{value:g}`` of ``null``), so such a message goes as its English text only."""
    found = message.payload()
    return found if _all_finite(found) else None


#: Values with no message inside (exact types: a Msg is a str subclass, never one of these).
_SCALARS = frozenset({int, float, bool, type(None)})


def with_codes(value: Any) -> Any:
    """``value`` with each message that has a code (a :class:`Msg` under key ``k`` of a
    dict) sent twice: as its English text under ``k`` (what every reader understands) and
    as its code and arguments under ``k_msg`` (what a client renders in its language; a
    list of messages gets a list, ``None`` where an item has no code). A message with a
    NaN or infinite argument has no ``k_msg`` (:func:`payload`)."""
    if isinstance(value, dict):
        out: dict[Any, Any] = {}
        for k, v in value.items():
            if type(v) in _SCALARS:  # most of a frame: nothing to look into
                out[k] = v
                continue
            out[k] = with_codes(v)
            if isinstance(v, Msg):
                code = payload(v)
                if code is not None:
                    out[f"{k}_msg"] = code
            elif isinstance(v, list | tuple) and any(isinstance(i, Msg) for i in v):
                out[f"{k}_msg"] = [payload(i) if isinstance(i, Msg) else None for i in v]
        return out
    if isinstance(value, list | tuple):
        if all(type(v) in _SCALARS for v in value):  # a series (a speed trace): as it is
            return value
        return [with_codes(v) for v in value]
    if isinstance(value, Msg):
        return str(value)
    return value


def dumps(value: Any, field: str = "value") -> str:
    """Compact strict JSON text of ``value`` (messages with their codes:
    :func:`with_codes`); ``ValueError`` naming ``field`` if impossible."""
    try:
        return json.dumps(with_codes(value), default=_default, allow_nan=False, separators=(",", ":"),
                          ensure_ascii=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(Msg("{field} is not JSON-serialisable: {exc}", field=field, exc=exc)) from None


def _finite_only(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_only(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_only(v) for v in value]
    tolist = getattr(value, "tolist", None)
    if callable(tolist):
        return _finite_only(tolist())
    return value


def dumps_lenient(value: Any, field: str = "value") -> str:
    """Like ``dumps`` but NaN/inf become ``null`` (telemetry with a missing sensor reading)."""
    try:
        return dumps(value, field)
    except ValueError:
        return dumps(_finite_only(value), field)


def loads(text: str | None) -> Any:
    """Parse JSON text; ``None`` (SQL NULL) stays ``None``."""
    return None if text is None else json.loads(text)
