"""Command execution for ``IpcServer``: control ownership and the server's own commands.

Runs on the server's command thread only, one request at a time, so the controller and
the subscriptions change in exactly the order the requests arrived. ``ClientState`` is
the per-client record shared with the I/O thread (fields after ``out`` under the lock).
"""

from __future__ import annotations

import logging
import socket
import threading
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from app.engine.ipc_protocol import (
    SERVER_COMMANDS,
    CommandError,
    error_reply,
    ok_reply,
)
from app.engine.ipc_schema import COMMANDS
from control.text import Msg

__all__ = ["ClientState", "CommandDispatcher", "Handler"]

log = logging.getLogger("app.engine.ipc_server")
Handler = Callable[[int, str, dict[str, Any]], dict[str, Any] | None]
"""``handler(client_id, cmd, args) -> result dict`` (``None`` counts as ``{}``)."""


class ClientState:
    """Server-side state of one client (fields after ``out`` are guarded by the lock)."""

    def __init__(self, client_id: int, sock: socket.socket) -> None:
        self.id = client_id
        self.sock = sock
        self.inbuf = bytearray()
        self.skipping = False  # discarding the rest of an oversize line
        self.mask = 0  # events registered with the selector (0 = unregistered)
        self.out = bytearray()  # bytes not yet accepted by the kernel (I/O thread only)
        self.replies: deque[bytes] = deque()
        self.events: deque[bytes] = deque()
        self.events_dropped = 0
        self.dropped_unreported = 0
        self.telemetry: bytes | None = None
        self.sub_telemetry = False
        self.sub_events = False
        self.backlog = 0  # requests in flight + replies not yet moved to ``out``
        self.closed = False


class CommandDispatcher:
    """Executes requests: server commands itself, the rest through ``handler``."""

    def __init__(self, handler: Handler, control_commands: Iterable[str] | None,
                 lock: threading.Lock,
                 publish_event: Callable[[str, dict[str, Any]], None]) -> None:
        if not callable(handler):
            raise ValueError(Msg("handler must be callable, got {handler!r}", handler=handler))
        self.handler = handler
        if control_commands is None:
            control_commands = getattr(handler, "CONTROL_COMMANDS", ())
        if isinstance(control_commands, str):
            raise ValueError(Msg("control_commands must be a set of command names, not a string"))
        self.control_commands = frozenset(control_commands)
        for name in self.control_commands:
            if not isinstance(name, str):
                raise ValueError(Msg("control_commands entries must be strings, got {name!r}",
                                     name=name))
        reserved = self.control_commands & SERVER_COMMANDS
        if reserved:
            raise ValueError(Msg("control_commands must not contain server commands: {commands}",
                                 commands=', '.join(sorted(reserved))))
        self._lock = lock
        self._publish_event = publish_event
        self._controller: int | None = None

    @property
    def controller(self) -> int | None:
        """Client id holding control, or ``None``."""
        return self._controller

    def execute(self, conn: ClientState, req_id: int, cmd: str,
                args: dict[str, Any]) -> bytes:
        """Run one request and return the encoded reply (never raises)."""
        try:
            if cmd in SERVER_COMMANDS:
                result = self._server_command(conn, cmd, args)
            else:
                if cmd in self.control_commands and self._controller != conn.id:
                    if self._controller is None:
                        raise CommandError(Msg("{cmd} needs control: send take_control first",
                                               cmd=cmd))
                    raise CommandError(Msg("control is held by client {client_id}",
                                           client_id=self._controller))
                handled = self.handler(conn.id, cmd, args)
                result = {} if handled is None else handled
                if not isinstance(result, dict):
                    raise TypeError(Msg("handler returned {type_name} for {cmd!r}, expected a "
                                        "dict", type_name=type(result).__name__, cmd=cmd))
            return ok_reply(req_id, result)
        except CommandError as exc:
            return error_reply(req_id, exc)
        except Exception as exc:
            log.exception("IPC handler failed on %r from client %d", cmd, conn.id)
            return error_reply(req_id, Msg("internal error: {exc_type}: {exc}",
                                           exc_type=type(exc).__name__, exc=exc))

    def _server_command(self, conn: ClientState, cmd: str,
                        args: dict[str, Any]) -> dict[str, Any]:
        allowed = COMMANDS[cmd].allowed(args)  # app.engine.ipc_schema declares them
        unknown = sorted(set(args) - allowed)
        if unknown:
            raise CommandError(Msg("unknown argument(s) for {cmd}: {arguments}",
                                   cmd=cmd, arguments=', '.join(unknown)))
        for name, value in args.items():
            if not isinstance(value, bool):
                raise CommandError(Msg("{cmd} argument {name!r} must be true or false, got "
                                       "{value!r}",
                                       cmd=cmd, name=name, value=value))
        if cmd == "take_control":
            previous = self._controller
            if previous not in (None, conn.id) and not args.get("force", False):
                raise CommandError(Msg("control is held by client {previous}", previous=previous))
            if previous != conn.id:
                self._set_controller(conn.id, previous, "take_control",
                                     forced=previous is not None)
            return {"control": True, "client_id": conn.id, "previous": previous}
        if cmd == "release_control":
            released = self._controller == conn.id
            if released:
                self._set_controller(None, conn.id, "release_control")
            return {"released": released}
        if cmd in ("subscribe", "unsubscribe"):
            on = cmd == "subscribe"
            with self._lock:
                if args.get("telemetry", True):
                    conn.sub_telemetry = on
                    if not on:
                        conn.telemetry = None
                if args.get("events", True):
                    conn.sub_events = on
                    if not on:
                        conn.events.clear()
                return {"telemetry": conn.sub_telemetry, "events": conn.sub_events}
        with self._lock:  # session
            return {"client_id": conn.id, "control": self._controller == conn.id,
                    "controller": self._controller, "telemetry": conn.sub_telemetry,
                    "events": conn.sub_events, "events_dropped": conn.events_dropped}

    def _set_controller(self, new: int | None, previous: int | None, reason: str,
                        forced: bool = False) -> None:
        self._controller = new
        log.info("IPC control: client %s -> %s (%s%s)", previous, new, reason,
                 ", forced" if forced else "")
        self._publish_event("control_changed", {"controller": new, "previous": previous,
                                               "forced": forced, "reason": reason})

    def client_gone(self, conn: ClientState) -> None:
        """A client disconnected: release its control, tell ``handler.on_client_closed``."""
        if self._controller == conn.id:
            self._set_controller(None, conn.id, "disconnect")
        hook = getattr(self.handler, "on_client_closed", None)
        if callable(hook):
            try:
                hook(conn.id)
            except Exception:
                log.exception("handler.on_client_closed(%d) failed", conn.id)
