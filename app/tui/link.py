"""The TUI's link to the engine: an ``IpcClient`` in a thread worker, as app messages.

The app never touches the socket itself. ``EngineLink`` (injected into
``FertibenchApp``) runs one background thread that connects, subscribes and polls; it
posts past-tense messages to the app (``post_message`` is thread-safe and never blocks):

* ``TelemetryUpdated(data, seq)`` at most every ``min_interval_s`` (0.1 s = 10 Hz),
  latest wins: snapshots arriving faster are coalesced, and a handler that sees
  ``seq < link.latest_seq`` may skip the message because a newer one is queued;
* ``EngineEvent(name, data)`` for every engine event, never coalesced;
* ``EngineConnectionLost(reason, attempt, retry_in_s)`` when the connection drops and
  after each failed reconnect attempt (backoff 0.25 s doubling to 5 s);
* ``EngineConnectionRestored(socket_path, first)`` on every successful (re)connect.

Commands go through ``await link.call(cmd, **args)``, which runs the blocking
``IpcClient.call`` in a thread so the event loop never waits on the socket. It raises
``EngineError`` (the engine refused: one line), ``EngineTimeout`` or
``EngineUnavailable`` (not connected) from ``app.engine.ipc``.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from pathlib import Path
from typing import Any, Protocol

from textual.app import App
from textual.message import Message

from app.engine.ipc import EngineUnavailable, IpcClient
from control.text import Msg, text_of

__all__ = [
    "EngineConnectionLost",
    "EngineConnectionRestored",
    "EngineEvent",
    "EngineLink",
    "Link",
    "TelemetryUpdated",
]

log = logging.getLogger(__name__)

BACKOFF_START_S = 0.25
BACKOFF_MAX_S = 5.0


class TelemetryUpdated(Message):
    """A new telemetry snapshot (the protocol's ``data`` dict); ``seq`` counts up."""

    def __init__(self, data: dict[str, Any], seq: int) -> None:
        super().__init__()
        self.data = data
        self.seq = seq


class EngineEvent(Message):
    """An engine event: ``name`` (``alarm``, ``mode_changed`` ...) and its ``data``."""

    def __init__(self, name: str, data: dict[str, Any]) -> None:
        super().__init__()
        self.name = name
        self.data = data


class EngineConnectionLost(Message):
    """No connection: ``reason`` (one line), failed ``attempt`` number (0 = just
    dropped) and the seconds until the next try (``retry_in_s``)."""

    def __init__(self, reason: str, attempt: int, retry_in_s: float) -> None:
        super().__init__()
        self.reason = reason
        self.attempt = attempt
        self.retry_in_s = retry_in_s


class EngineConnectionRestored(Message):
    """Connected (``first``: the first connection of this link) to ``socket_path``."""

    def __init__(self, socket_path: str, first: bool) -> None:
        super().__init__()
        self.socket_path = socket_path
        self.first = first


class Link(Protocol):
    """What ``FertibenchApp`` needs from a link (``EngineLink`` or a test fake)."""

    socket_path: str
    latest_seq: int

    def start(self, app: App[Any]) -> None: ...

    def stop(self) -> None: ...

    @property
    def connected(self) -> bool: ...

    async def call(self, cmd: str, /, **args: Any) -> dict[str, Any]: ...


class EngineLink:
    """Live link to the engine at ``socket_path``.

    ``timeout_s``: seconds per connection attempt and per command reply;
    ``min_interval_s``: shortest gap between two ``TelemetryUpdated`` posts [s].
    """

    def __init__(self, socket_path: str | Path, *, timeout_s: float = 5.0,
                 min_interval_s: float = 0.1) -> None:
        self.socket_path = str(socket_path)
        self.timeout_s = timeout_s
        self.min_interval_s = min_interval_s
        self.latest_seq = 0
        self._client: IpcClient | None = None
        self._app: App[Any] | None = None
        self._stop = threading.Event()
        self._lock = threading.Lock()

    # -- lifecycle -----------------------------------------------------------------------

    def start(self, app: App[Any]) -> None:
        """Start the polling thread (a Textual thread worker of ``app``)."""
        self._app = app
        app.run_worker(self._run, thread=True, name="engine-link", group="engine-link",
                       exit_on_error=False)

    def stop(self) -> None:
        """Stop the thread and close the connection (idempotent)."""
        self._stop.set()
        with self._lock:
            client, self._client = self._client, None
        if client is not None:
            client.close()

    @property
    def connected(self) -> bool:
        """True while a connection to the engine is open."""
        client = self._client
        return client is not None and client.connected

    # -- commands ------------------------------------------------------------------------

    async def call(self, cmd: str, /, **args: Any) -> dict[str, Any]:
        """Send ``cmd`` with ``args`` and return the engine's result (see module doc)."""
        client = self._client
        if client is None or not client.connected:
            raise EngineUnavailable(Msg("not connected to the engine (reconnecting)"))
        return await asyncio.to_thread(client.call, cmd, **args)

    # -- thread --------------------------------------------------------------------------

    def _post(self, message: Message) -> None:
        if self._app is not None and not self._stop.is_set():
            self._app.post_message(message)

    def _run(self) -> None:
        attempt = 0
        first = True
        while not self._stop.is_set():
            try:
                client = IpcClient(self.socket_path, timeout_s=self.timeout_s)
            except EngineUnavailable as exc:
                attempt += 1
                delay = min(BACKOFF_MAX_S, BACKOFF_START_S * 2 ** (attempt - 1))
                self._post(EngineConnectionLost(text_of(exc), attempt, delay))
                self._stop.wait(delay)
                continue
            with self._lock:
                if self._stop.is_set():
                    client.close()
                    return
                self._client = client
            try:
                client.subscribe()
            except Exception as exc:  # the engine went away between connect and subscribe
                log.warning("subscribing to the engine failed: %s", exc)
                self._drop(client)
                continue
            attempt = 0
            log.info("connected to the engine at %s", self.socket_path)
            self._post(EngineConnectionRestored(self.socket_path, first))
            first = False
            reason = self._pump(client)
            self._drop(client)
            if self._stop.is_set():
                return
            log.warning("engine connection lost: %s", reason)
            self._post(EngineConnectionLost(reason, 0, BACKOFF_START_S))
            self._stop.wait(BACKOFF_START_S)

    def _drop(self, client: IpcClient) -> None:
        with self._lock:
            if self._client is client:
                self._client = None
        client.close()

    def _pump(self, client: IpcClient) -> str:
        """Forward messages until the connection ends; returns the reason."""
        pending: dict[str, Any] | None = None
        last_post = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            wait_s = 0.25 if pending is None else max(0.0, last_post + self.min_interval_s - now)
            try:
                msg = client.poll(wait_s)
            except EngineUnavailable as exc:
                return text_of(exc)
            if msg is not None:
                if msg.type == "event":
                    self._post(EngineEvent(msg.event or "", dict(msg.data)))
                elif msg.type == "telemetry":
                    pending = msg.data
            now = time.monotonic()
            if pending is not None and now - last_post >= self.min_interval_s:
                self.latest_seq += 1
                self._post(TelemetryUpdated(pending, self.latest_seq))
                pending, last_post = None, now
        return Msg("link stopped")
