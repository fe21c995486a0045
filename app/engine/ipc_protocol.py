"""Wire protocol between the engine and its clients: newline-delimited JSON, version 1.

One JSON object per line (UTF-8, terminated by ``\\n``), every message carries ``"v": 1``::

    client -> engine   {"v": 1, "id": 7, "cmd": "start_run", "args": {"rate_kg_ha": 150}}
    engine -> client   {"v": 1, "id": 7, "ok": true, "result": {...}}
                       {"v": 1, "id": 7, "ok": false, "error": "one line of text"}
                       {"v": 1, "type": "telemetry", "data": {...}}
                       {"v": 1, "type": "event", "event": "alarm", "data": {...}}

``id`` is a client-chosen integer echoed in the reply (``null`` in the reply to a request
whose id could not be read); ``args`` may be omitted (``{}``). Numbers in ``args`` must be
finite: NaN and infinities are not JSON, so a client refuses to send them (a
``ValueError`` naming the argument) and the server refuses ``NaN``/``Infinity`` literals or
an overflowing ``1e999`` the same way, before any handler sees them. Any other top-level field is
an error, so a client written against a newer protocol fails loudly, not silently.
Requests longer than ``MAX_LINE_BYTES`` are answered with an error and discarded up to the
next line end; the connection stays open.

Texts for people (alarm messages, refusals, reasons, device states) are sent with their
code (issue 16): a text field ``k`` that is a :class:`control.text.Msg` also goes as
``k_msg`` = ``{"t": template, "a": {name: value}}`` and an error reply has ``error_msg``;
the client renders them in its own language (``app.i18n.field`` / ``render``), so two
clients in two languages each read theirs. A message that JSON cannot carry (a NaN
argument) goes as its English text only.

Commands handled by the server itself (``SERVER_COMMANDS``):
``take_control {"force": bool}``, ``release_control``, ``subscribe`` /
``unsubscribe {"telemetry": bool, "events": bool}`` (both default true; clients start
unsubscribed) and ``session`` (who am I, who holds control). Server-generated events:
``control_changed {"controller", "previous", "forced", "reason"}`` and
``events_dropped {"count", "total"}`` (sent before the next events after a stall).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Literal

from app.engine import _json
from control.text import Msg, message_of

__all__ = [
    "MAX_LINE_BYTES",
    "MAX_SOCKET_PATH_BYTES",
    "PROTOCOL_VERSION",
    "SERVER_COMMANDS",
    "CommandError",
    "EngineError",
    "EngineTimeout",
    "EngineUnavailable",
    "IpcError",
    "Message",
    "ProtocolError",
    "Request",
    "encode",
    "error_reply",
    "event_message",
    "ok_reply",
    "one_line",
    "parse_request",
    "request_message",
    "telemetry_message",
]

PROTOCOL_VERSION = 1
MAX_LINE_BYTES = 64 * 1024
"""Longest request line the server accepts, in bytes (without the line end)."""
MAX_SOCKET_PATH_BYTES = 107
"""Longest Unix socket path ``bind`` accepts (Linux ``sun_path`` is 108 bytes with NUL)."""
SERVER_COMMANDS = frozenset({"take_control", "release_control", "subscribe", "unsubscribe",
                             "session"})
_REQUEST_FIELDS = frozenset({"v", "id", "cmd", "args"})
_MAX_ERROR_CHARS = 500


class IpcError(Exception):
    """Base of the client-side IPC errors."""


class EngineError(IpcError):
    """The engine answered ``ok: false``; the message is its error text."""


class EngineUnavailable(IpcError):
    """No engine listens on the socket, or the connection to it was lost."""


class EngineTimeout(IpcError, TimeoutError):
    """The engine did not reply within the timeout."""


class CommandError(Exception):
    """Raised by a command handler to refuse a command; its message goes to the client."""


class ProtocolError(Exception):
    """A request line that is not a valid version-1 request (``request_id`` if known)."""

    def __init__(self, message: str, request_id: int | None = None) -> None:
        super().__init__(message)
        self.request_id = request_id


@dataclass(frozen=True, slots=True)
class Request:
    """A validated client request."""

    id: int
    cmd: str
    args: dict[str, Any]


@dataclass(frozen=True, slots=True)
class Message:
    """A stream message received by a client: telemetry snapshot or named event."""

    type: Literal["telemetry", "event"]
    data: dict[str, Any]
    event: str | None = None


def one_line(text: Any) -> str:
    """``text`` collapsed to one line of at most 500 characters (error replies)."""
    flat = " ".join(str(text).split())
    return flat if len(flat) <= _MAX_ERROR_CHARS else flat[: _MAX_ERROR_CHARS - 3] + "..."


def encode(message: dict[str, Any], *, lenient: bool = False) -> bytes:
    """One protocol line (UTF-8 JSON + ``\\n``). ``lenient`` turns NaN/inf into null."""
    dump = _json.dumps_lenient if lenient else _json.dumps
    return (dump(message, "message") + "\n").encode("utf-8")


def non_finite_arg(value: Any, path: str = "") -> tuple[str, float] | None:
    """(dotted path such as ``options.catch_s`` or ``speeds[2]``, value) of the first NaN
    or infinite float in ``value``, or ``None`` if every number is finite."""
    if isinstance(value, float):
        return None if math.isfinite(value) else (path, value)
    if isinstance(value, dict):
        items = ((f"{path}.{k}" if path else str(k), v) for k, v in value.items())
    elif isinstance(value, list | tuple):
        items = ((f"{path}[{i}]", v) for i, v in enumerate(value))
    else:
        return None
    for where, item in items:
        found = non_finite_arg(item, where)
        if found is not None:
            return found
    return None


def _finite_args_message(cmd: str, args: dict[str, Any]) -> Msg | None:
    found = non_finite_arg(args)
    if found is None:
        return None
    return Msg("{cmd}: argument {argument} must be a finite number, got {value!r} (NaN and "
               "infinities are not JSON)", cmd=cmd, argument=found[0], value=found[1])


def request_message(request_id: int, cmd: str, args: dict[str, Any]) -> bytes:
    """Encoded client request; ``ValueError`` naming the argument if a number in ``args``
    is not finite."""
    problem = _finite_args_message(cmd, args) if isinstance(args, dict) else None
    if problem is not None:
        raise ValueError(problem)
    return encode({"v": PROTOCOL_VERSION, "id": request_id, "cmd": cmd, "args": args})


def ok_reply(request_id: int, result: dict[str, Any]) -> bytes:
    """Encoded success reply (raises ``ValueError`` if ``result`` is not JSON)."""
    return encode({"v": PROTOCOL_VERSION, "id": request_id, "ok": True, "result": result})


def error_reply(request_id: int | None, error: Any) -> bytes:
    """Encoded failure reply with a one-line error text and, when the error carries a
    code (:class:`control.text.Msg`), ``error_msg``: its code and arguments (text
    arguments on one line, as the text; none when it would render longer than the
    text, or with a NaN argument: then the text alone, see ``_json.payload``)."""
    reply: dict[str, Any] = {"v": PROTOCOL_VERSION, "id": request_id, "ok": False,
                             "error": one_line(error)}
    code = message_of(error)
    if code is not None:
        flat = Msg(code.template, **{k: " ".join(v.split()) if type(v) is str else v
                                     for k, v in code.args.items()})
        found = _json.payload(flat) if str(flat) == reply["error"] else None
        if found is not None:
            reply["error_msg"] = found
    return encode(reply)


def telemetry_message(data: dict[str, Any]) -> bytes:
    """Encoded telemetry snapshot (NaN/inf readings become null rather than failing)."""
    return encode({"v": PROTOCOL_VERSION, "type": "telemetry", "data": data}, lenient=True)


def event_message(name: str, data: dict[str, Any]) -> bytes:
    """Encoded named event (NaN/inf become null)."""
    return encode({"v": PROTOCOL_VERSION, "type": "event", "event": name, "data": data},
                  lenient=True)


def parse_request(line: bytes) -> Request:
    """Validate one request line (without its ``\\n``); ``ProtocolError`` says what is wrong."""
    if len(line) > MAX_LINE_BYTES:
        raise ProtocolError(Msg("request line is longer than {MAX_LINE_BYTES} bytes",
                                MAX_LINE_BYTES=MAX_LINE_BYTES))
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError:
        raise ProtocolError(Msg("request is not valid UTF-8")) from None
    try:
        msg = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ProtocolError(Msg("malformed JSON: {msg} at column {colno}",
                                msg=exc.msg, colno=exc.colno)) from None
    except RecursionError:
        raise ProtocolError(Msg("malformed JSON: nested too deeply")) from None
    if not isinstance(msg, dict):
        raise ProtocolError(Msg("request must be a JSON object, got {type_name}",
                                type_name=type(msg).__name__))
    raw_id = msg.get("id")
    request_id = raw_id if isinstance(raw_id, int) and not isinstance(raw_id, bool) else None
    if "v" not in msg:
        raise ProtocolError(Msg("missing field 'v' (protocol version)"), request_id)
    if type(msg["v"]) is not int or msg["v"] != PROTOCOL_VERSION:
        raise ProtocolError(Msg("unsupported protocol version {version!r} (this engine speaks "
                                "v{PROTOCOL_VERSION})",
                                version=msg['v'], PROTOCOL_VERSION=PROTOCOL_VERSION), request_id)
    unknown = sorted(set(msg) - _REQUEST_FIELDS)
    if unknown:
        raise ProtocolError(Msg("unknown field(s) {fields}",
                                fields=', '.join(map(repr, unknown))), request_id)
    if "id" not in msg:
        raise ProtocolError(Msg("missing field 'id'"))
    if request_id is None:
        raise ProtocolError(Msg("field 'id' must be an integer, got {raw_id!r}", raw_id=raw_id))
    cmd = msg.get("cmd")
    if "cmd" not in msg:
        raise ProtocolError(Msg("missing field 'cmd'"), request_id)
    if not isinstance(cmd, str) or not cmd.strip():
        raise ProtocolError(Msg("field 'cmd' must be a non-empty string, got {cmd!r}", cmd=cmd), request_id)
    args = msg.get("args", {})
    if not isinstance(args, dict):
        raise ProtocolError(Msg("field 'args' must be an object, got {type_name}",
                                type_name=type(args).__name__),
                            request_id)
    problem = _finite_args_message(cmd, args)
    if problem is not None:
        raise ProtocolError(problem, request_id)
    return Request(request_id, cmd, args)
