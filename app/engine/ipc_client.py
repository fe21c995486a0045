"""Client side of the engine IPC (used by the TUI and headless CLI commands).

``IpcClient`` connects at construction and starts one background reader thread that
sorts incoming lines: replies go to the waiting ``call``; telemetry goes to a single
latest-wins slot; events to a bounded queue (oldest dropped and counted). ``poll`` hands
out events first (they are discrete and must not be skipped), then the newest telemetry
snapshot. ``call`` is thread-safe; several threads may wait on replies at once.
"""

from __future__ import annotations

import itertools
import json
import logging
import os
import socket
import threading
import time
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from app.engine._checks import positive, whole
from app.engine.ipc_protocol import (
    PROTOCOL_VERSION,
    EngineError,
    EngineTimeout,
    EngineUnavailable,
    Message,
    request_message,
)
from control.text import Msg, from_field, text_of

__all__ = ["IpcClient"]

log = logging.getLogger(__name__)
_MAX_INCOMING_LINE_BYTES = 64 * 1024 * 1024  # sanity bound on one engine message


class IpcClient:
    """Connection to the engine at ``socket_path``.

    ``timeout_s``: seconds to wait for a connection, a send, or a reply (per ``call``).
    Raises ``EngineUnavailable`` if nothing listens. Use as a context manager or ``close``.
    """

    def __init__(self, socket_path: str | os.PathLike[str], timeout_s: float = 5.0, *,
                 event_queue_len: int = 1000) -> None:
        self.socket_path = Path(socket_path)
        self.timeout_s = positive("timeout_s", timeout_s)
        self._events: deque[Message] = deque(maxlen=whole("event_queue_len", event_queue_len,
                                                          minimum=1))
        self.events_dropped = 0
        self._telemetry: dict[str, Any] | None = None
        self._replies: dict[int, dict[str, Any]] = {}
        self._waiting: set[int] = set()
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()
        self._ids = itertools.count(1)
        self._closed_reason: Msg | None = None
        self._closing = False
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.settimeout(self.timeout_s)
        try:
            sock.connect(os.fspath(self.socket_path))
        except (FileNotFoundError, ConnectionRefusedError) as exc:
            sock.close()
            raise EngineUnavailable(Msg("no engine is listening on {socket_path} ({strerror})",
                                        socket_path=self.socket_path, strerror=exc.strerror)) from None
        except OSError as exc:
            sock.close()
            raise EngineUnavailable(Msg("cannot connect to the engine at {socket_path}: {exc}",
                                        socket_path=self.socket_path, exc=exc)) from None
        self._sock = sock
        self._reader = threading.Thread(target=self._read_loop, daemon=True,
                                        name="fertibench-ipc-client")
        self._reader.start()

    # -- requests ------------------------------------------------------------------------

    def call(self, cmd: str, /, **args: Any) -> dict[str, Any]:
        """Send ``cmd`` with keyword ``args``; return the result dict.

        Raises ``EngineError`` (the engine's message) on ``ok: false``, ``EngineTimeout``
        after ``timeout_s`` without a reply, ``EngineUnavailable`` if the connection is gone.
        """
        return self.request(cmd, args)

    def request(self, cmd: str, args: dict[str, Any] | None = None,
                timeout_s: float | None = None) -> dict[str, Any]:
        """Like ``call`` with ``args`` as a dict and an optional per-call ``timeout_s``."""
        if not isinstance(cmd, str) or not cmd.strip():
            raise ValueError(Msg("cmd must be a non-empty string, got {cmd!r}", cmd=cmd))
        args = {} if args is None else args
        if not isinstance(args, dict):
            raise ValueError(Msg("args must be a dict, got {type_name}",
                                 type_name=type(args).__name__))
        wait_s = self.timeout_s if timeout_s is None else positive("timeout_s", timeout_s)
        request_id = next(self._ids)
        line = request_message(request_id, cmd, args)
        with self._cond:
            if self._closed_reason is not None:
                raise EngineUnavailable(self._closed_reason)
            self._waiting.add(request_id)
        try:
            with self._send_lock:
                try:
                    self._sock.sendall(line)
                except OSError as exc:
                    # A partial send would corrupt the stream: the connection is finished.
                    self._mark_closed(Msg("sending {cmd!r} to the engine failed: {exc}",
                                          cmd=cmd, exc=exc))
                    self._shutdown()
                    raise EngineUnavailable(self._closed_reason or text_of(exc)) from None
            deadline = time.monotonic() + wait_s
            with self._cond:
                while request_id not in self._replies:
                    if self._closed_reason is not None:
                        raise EngineUnavailable(self._closed_reason)
                    remaining_s = deadline - time.monotonic()
                    if remaining_s <= 0.0:
                        raise EngineTimeout(Msg("no reply to {cmd!r} within {wait_s:g} s",
                                                cmd=cmd, wait_s=wait_s))
                    self._cond.wait(remaining_s)
                reply = self._replies.pop(request_id)
        finally:
            with self._cond:
                self._waiting.discard(request_id)
                self._replies.pop(request_id, None)
        if reply.get("ok") is True:
            result = reply.get("result", {})
            return result if isinstance(result, dict) else {"value": result}
        raise EngineError(_error_text(reply))

    def subscribe(self, telemetry: bool = True, events: bool = True) -> dict[str, Any]:
        """Opt in to telemetry and/or events (a new connection receives neither)."""
        return self.call("subscribe", telemetry=telemetry, events=events)

    def unsubscribe(self, telemetry: bool = True, events: bool = True) -> dict[str, Any]:
        """Opt out of telemetry and/or events."""
        return self.call("unsubscribe", telemetry=telemetry, events=events)

    # -- streams -------------------------------------------------------------------------

    def poll(self, timeout_s: float | None = None) -> Message | None:
        """The next event, else the newest unseen telemetry snapshot; waits up to
        ``timeout_s`` seconds (``None``: forever) and returns ``None`` on timeout.
        Raises ``EngineUnavailable`` once the connection is gone and nothing is left."""
        deadline = None if timeout_s is None else time.monotonic() + float(timeout_s)
        with self._cond:
            while True:
                if self._events:
                    return self._events.popleft()
                if self._telemetry is not None:
                    data, self._telemetry = self._telemetry, None
                    return Message("telemetry", data)
                if self._closed_reason is not None:
                    raise EngineUnavailable(self._closed_reason)
                if deadline is None:
                    self._cond.wait()
                else:
                    remaining_s = deadline - time.monotonic()
                    if remaining_s <= 0.0:
                        return None
                    self._cond.wait(remaining_s)

    def __iter__(self) -> Iterator[Message]:
        """Messages as they arrive, until the connection closes."""
        while True:
            try:
                msg = self.poll()
            except EngineUnavailable:
                return
            assert msg is not None, "without a timeout, poll waits for a message"
            yield msg

    @property
    def connected(self) -> bool:
        """False once the connection is closed or lost."""
        return self._closed_reason is None

    # -- reader thread -------------------------------------------------------------------

    def _read_loop(self) -> None:
        buf = bytearray()
        reason = Msg("the engine closed the connection")
        try:
            while True:
                try:
                    chunk = self._sock.recv(65536)
                except TimeoutError:
                    if self._closing:
                        reason = Msg("client closed")
                        break
                    continue  # the socket timeout bounds sends; reads just keep waiting
                except OSError as exc:
                    reason = (Msg("client closed") if self._closing
                              else Msg("connection lost: {exc}", exc=exc))
                    break
                if not chunk:
                    if self._closing:
                        reason = Msg("client closed")
                    break
                buf += chunk
                while (nl := buf.find(b"\n")) >= 0:
                    line = bytes(buf[:nl])
                    del buf[: nl + 1]
                    self._dispatch(line)
                if len(buf) > _MAX_INCOMING_LINE_BYTES:
                    reason = Msg("engine sent an oversize message; connection dropped")
                    break
        finally:
            self._mark_closed(reason)

    def _dispatch(self, line: bytes) -> None:
        try:
            msg = json.loads(line)
            if not isinstance(msg, dict) or msg.get("v") != PROTOCOL_VERSION:
                raise ValueError(Msg("not a version-1 object"))
        except ValueError as exc:
            log.warning("ignoring malformed message from the engine: %s", exc)
            return
        with self._cond:
            kind = msg.get("type")
            if kind == "telemetry" and isinstance(msg.get("data"), dict):
                self._telemetry = msg["data"]
            elif kind == "event" and isinstance(msg.get("event"), str):
                if len(self._events) == self._events.maxlen:
                    self.events_dropped += 1
                data = msg.get("data")
                self._events.append(Message("event", data if isinstance(data, dict) else {},
                                            msg["event"]))
            elif "ok" in msg and isinstance(msg.get("id"), int) and msg["id"] in self._waiting:
                self._replies[msg["id"]] = msg
            elif "ok" in msg and msg.get("id") is None and not msg.get("ok"):
                log.warning("engine rejected a request: %s", msg.get("error"))
            else:
                return
            self._cond.notify_all()

    def _mark_closed(self, reason: Msg) -> None:
        with self._cond:
            if self._closed_reason is None:
                self._closed_reason = reason
            self._cond.notify_all()

    def _shutdown(self) -> None:
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass  # already disconnected

    def close(self) -> None:
        """Close the connection and stop the reader thread (idempotent)."""
        if self._closing:
            return
        self._closing = True
        self._shutdown()
        if self._reader is not threading.current_thread():
            self._reader.join()
        self._sock.close()
        self._mark_closed(Msg("client closed"))

    def __enter__(self) -> IpcClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _error_text(reply: dict[str, Any]) -> str:
    """The refusal as the engine sent it: its code and arguments when it has them (a
    :class:`Msg`, rendered in the client's language), else its text."""
    value = from_field(reply, "error")
    return value if isinstance(value, Msg) else str(value or "engine refused the command")
