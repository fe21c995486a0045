"""Engine side of the IPC: a Unix-domain socket server in two threads of its own.

* The I/O thread (``selectors``) accepts clients, reads and validates request lines and
  writes replies and streams. It never runs engine code, so telemetry keeps flowing
  while a command executes.
* The command thread executes requests one at a time, in arrival order across all
  clients: the server's own commands (control, subscriptions, session) and everything
  else through ``handler(client_id, cmd, args) -> dict``. A client's disconnect is queued
  behind its requests, so ``take_control`` + ``stop`` + close still stops, and control is
  released only after its last command ran.

Output per client, in priority order: replies, events, telemetry. Telemetry is
LATEST-WINS: one slot per client overwritten by each ``publish_telemetry``, taken only when
everything before it has been handed to the kernel, so a slow client gets the newest
snapshot and never a backlog (the kernel send buffer is also capped at
``send_buffer_bytes``). Events are queued per client up to ``event_queue_len``; on overflow
the oldest is dropped and counted, and the client gets an ``events_dropped`` event. A
client with ``max_pending`` requests unanswered or unsent is not read until it catches up.

Control ownership: commands in the handler's ``CONTROL_COMMANDS`` (or ``control_commands``)
need control, taken with ``take_control`` (``{"force": true}`` takes it from another
client) and released by ``release_control`` or disconnect. Handler exceptions become error
replies: ``CommandError`` with its message, anything else as "internal error: ..." (logged).

Files: the socket's directory is created 0700 if missing (an existing one is left as it
is), the socket is bound under umask 0177 and chmod 0600. A leftover socket file is
removed only after a connection attempt is refused (nothing listens).
"""

from __future__ import annotations

import itertools
import logging
import os
import queue
import selectors
import socket
import stat
import threading
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from app.engine._checks import identifier, whole
from app.engine.ipc_dispatch import ClientState, CommandDispatcher, Handler
from app.engine.ipc_protocol import (
    MAX_LINE_BYTES,
    MAX_SOCKET_PATH_BYTES,
    IpcError,
    ProtocolError,
    error_reply,
    event_message,
    parse_request,
    telemetry_message,
)
from control.text import Msg

__all__ = ["Handler", "IpcServer", "SocketInUse"]

log = logging.getLogger(__name__)


class SocketInUse(IpcError):
    """Something already listens on the socket path."""


class IpcServer:
    """Serves ``handler`` on ``socket_path``; ``start()``/``close()`` or ``with``."""

    def __init__(self, socket_path: str | os.PathLike[str], handler: Handler, *,
                 control_commands: Iterable[str] | None = None, event_queue_len: int = 1000,
                 max_pending: int = 32, send_buffer_bytes: int = 64 * 1024) -> None:
        self.socket_path = Path(socket_path)
        if len(os.fsencode(self.socket_path)) > MAX_SOCKET_PATH_BYTES:
            raise ValueError(Msg("socket_path is {path_bytes} bytes, longer than the "
                                 "{MAX_SOCKET_PATH_BYTES} a Unix socket allows: {socket_path}",
                                 path_bytes=len(os.fsencode(self.socket_path)),
                                 MAX_SOCKET_PATH_BYTES=MAX_SOCKET_PATH_BYTES,
                                 socket_path=self.socket_path))
        self.event_queue_len = whole("event_queue_len", event_queue_len, minimum=1)
        self.max_pending = whole("max_pending", max_pending, minimum=1)
        self.send_buffer_bytes = whole("send_buffer_bytes", send_buffer_bytes, minimum=4096)
        self._lock = threading.Lock()
        self._dispatcher = CommandDispatcher(handler, control_commands, self._lock,
                                             self.publish_event)
        self.handler = handler
        self.control_commands = self._dispatcher.control_commands
        self._conns: dict[int, ClientState] = {}
        self._ids = itertools.count(1)
        self._jobs: queue.SimpleQueue[tuple[Any, ...] | None] = queue.SimpleQueue()
        self._stopping = False
        self._threads: list[threading.Thread] = []
        self._listener: socket.socket | None = None
        self._socket_ino: int | None = None
        self._wake_w: socket.socket | None = None

    # -- lifecycle -----------------------------------------------------------------------

    def start(self) -> IpcServer:
        """Bind the socket and start the I/O and command threads."""
        if self._threads:
            raise RuntimeError(Msg("IpcServer already started"))
        self._bind()
        self._sel = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        assert self._listener is not None
        self._sel.register(self._listener, selectors.EVENT_READ, "listen")
        self._sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        self._threads = [
            threading.Thread(target=self._io_loop, name="fertibench-ipc-io", daemon=True),
            threading.Thread(target=self._command_loop, name="fertibench-ipc-cmd",
                             daemon=True),
        ]
        for t in self._threads:
            t.start()
        return self

    def _bind(self) -> None:
        path = self.socket_path
        if not path.parent.exists():
            path.parent.mkdir(parents=True, mode=0o700)
            os.chmod(path.parent, 0o700)  # mkdir's mode is filtered by the umask
        if os.path.lexists(path):
            if not stat.S_ISSOCK(os.lstat(path).st_mode):
                raise SocketInUse(Msg("{path} exists and is not a socket; refusing to replace "
                                      "it",
                                      path=path))
            probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            probe.settimeout(1.0)
            try:
                probe.connect(os.fspath(path))
            except (ConnectionRefusedError, FileNotFoundError):
                log.info("removing stale engine socket %s", path)
                path.unlink(missing_ok=True)
            except OSError as exc:
                raise SocketInUse(Msg("cannot tell whether {path} is in use: {exc}",
                                      path=path, exc=exc)) from None
            else:
                raise SocketInUse(Msg("another engine is already listening on {path}", path=path))
            finally:
                probe.close()
        listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            # The umask is process-wide; it is narrowed only around bind() so the socket
            # is never reachable by others, then the mode is made explicit anyway.
            old_umask = os.umask(0o177)
            try:
                listener.bind(os.fspath(path))
            finally:
                os.umask(old_umask)
            os.chmod(path, 0o600)
            listener.listen(16)
            listener.setblocking(False)
        except BaseException:
            listener.close()
            raise
        self._socket_ino = os.stat(path).st_ino
        self._listener = listener

    def close(self) -> None:
        """Stop both threads, close every connection, remove the socket (idempotent)."""
        if not self._threads or self._stopping:
            return
        self._stopping = True
        self._wake()
        io_thread, cmd_thread = self._threads
        io_thread.join()
        self._jobs.put(None)
        if threading.current_thread() is not cmd_thread:  # a handler may close the server
            cmd_thread.join(timeout=5.0)
            if cmd_thread.is_alive():
                log.warning("IPC command thread still busy in the handler after 5 s; "
                            "abandoned")
        if self._wake_w is not None:  # set by start(), which close() follows
            self._wake_w.close()
        self._wake_r.close()

    def __enter__(self) -> IpcServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- publishing (any thread) ---------------------------------------------------------

    def publish_telemetry(self, data: dict[str, Any]) -> None:
        """Offer a snapshot to every telemetry subscriber (replacing any unsent one)."""
        if not isinstance(data, dict):
            raise ValueError(Msg("telemetry data must be a dict, got {type_name}",
                                 type_name=type(data).__name__))
        with self._lock:
            targets = [c for c in self._conns.values() if c.sub_telemetry]
        if not targets:
            return  # nobody watches: skip the encoding cost in the engine loop
        payload = telemetry_message(data)
        with self._lock:
            for c in targets:
                if c.sub_telemetry and not c.closed:
                    c.telemetry = payload
        self._wake()

    def publish_event(self, name: str, data: dict[str, Any] | None = None) -> None:
        """Queue event ``name`` for every event subscriber (oldest dropped on overflow)."""
        identifier("event name", name)
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ValueError(Msg("event {name!r} data must be a dict, got {type_name}",
                                 name=name, type_name=type(data).__name__))
        payload = event_message(name, data)
        with self._lock:
            for c in self._conns.values():
                if c.sub_events:
                    if len(c.events) >= self.event_queue_len:
                        c.events.popleft()
                        c.events_dropped += 1
                        c.dropped_unreported += 1
                    c.events.append(payload)
        self._wake()

    @property
    def controller(self) -> int | None:
        """Client id holding control, or ``None``."""
        return self._dispatcher.controller

    def client_stats(self) -> dict[int, dict[str, int | bool]]:
        """Per client id: buffered output bytes, queued events, dropped events, flags."""
        with self._lock:
            return {c.id: {"out_bytes": len(c.out) + sum(map(len, c.replies))
                           + len(c.telemetry or b""), "events_queued": len(c.events),
                           "events_dropped": c.events_dropped,
                           "telemetry": c.sub_telemetry, "events": c.sub_events}
                    for c in self._conns.values()}

    def _wake(self) -> None:
        if self._wake_w is None:
            return  # not started: nothing to wake
        try:
            self._wake_w.send(b"\0")
        except (BlockingIOError, OSError):
            pass  # a wake-up is already pending, or the server is shut down

    # -- I/O thread ----------------------------------------------------------------------

    def _io_loop(self) -> None:
        try:
            while not self._stopping:
                for key, mask in self._sel.select(timeout=1.0):
                    if key.data == "listen":
                        self._accept()
                    elif key.data == "wake":
                        try:
                            while self._wake_r.recv(4096):
                                pass
                        except BlockingIOError:
                            pass
                    elif mask & selectors.EVENT_READ:
                        self._guarded(self._read, key.data)
                for conn in list(self._conns.values()):
                    self._guarded(self._service, conn)
        except Exception:
            log.exception("IPC I/O thread crashed; closing the server socket")
        finally:
            for conn in list(self._conns.values()):
                self._drop(conn, notify=False)
            assert self._listener is not None
            self._sel.close()
            self._listener.close()
            try:
                if os.stat(self.socket_path).st_ino == self._socket_ino:
                    self.socket_path.unlink()
            except FileNotFoundError:
                pass

    def _guarded(self, step: Callable[[ClientState], None], conn: ClientState) -> None:
        # A fault while serving one client costs that client its connection, not the
        # whole server.
        try:
            step(conn)
        except Exception:
            log.exception("IPC client %d: unexpected error; disconnecting it", conn.id)
            self._drop(conn)

    def _accept(self) -> None:
        assert self._listener is not None
        try:
            sock, _ = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        sock.setblocking(False)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.send_buffer_bytes)
        conn = ClientState(next(self._ids), sock)
        with self._lock:
            self._conns[conn.id] = conn
        log.debug("IPC client %d connected", conn.id)

    def _read(self, conn: ClientState) -> None:
        try:
            data = conn.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop(conn)
            return
        conn.inbuf += data

    def _split_lines(self, conn: ClientState) -> None:
        buf = conn.inbuf
        while buf and conn.backlog < self.max_pending:
            nl = buf.find(b"\n")
            if conn.skipping:
                del buf[: len(buf) if nl < 0 else nl + 1]
                conn.skipping = nl < 0
                continue
            if nl < 0:
                if len(buf) > MAX_LINE_BYTES:
                    self._reply(conn, error_reply(None, Msg(
                        "request line is longer than {max_bytes} bytes; discarded",
                        max_bytes=MAX_LINE_BYTES)))
                    buf.clear()
                    conn.skipping = True
                return
            line = bytes(buf[:nl])
            del buf[: nl + 1]
            if line.strip():
                self._dispatch(conn, line)

    def _dispatch(self, conn: ClientState, line: bytes) -> None:
        try:
            req = parse_request(line)
        except ProtocolError as exc:
            self._reply(conn, error_reply(exc.request_id, exc))
            return
        with self._lock:
            conn.backlog += 1
        self._jobs.put(("request", conn, req.id, req.cmd, req.args))

    def _reply(self, conn: ClientState, payload: bytes) -> None:
        with self._lock:
            conn.replies.append(payload)
            conn.backlog += 1
        self._wake()  # a reply queued after this loop pass's write must not wait for select

    def _service(self, conn: ClientState) -> None:
        """Parse buffered lines, write what the kernel accepts, update selector interest."""
        if conn.closed:
            return
        self._split_lines(conn)
        while True:
            if not conn.out:
                self._refill(conn)
                if not conn.out:
                    break
            try:
                sent = conn.sock.send(conn.out)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._drop(conn)
                return
            del conn.out[:sent]
        self._split_lines(conn)  # replies handed to the kernel may have freed backlog
        want = selectors.EVENT_WRITE if conn.out else 0
        if conn.backlog < self.max_pending:
            want |= selectors.EVENT_READ
        if want != conn.mask:
            if conn.mask == 0:
                self._sel.register(conn.sock, want, conn)
            elif want == 0:
                self._sel.unregister(conn.sock)
            else:
                self._sel.modify(conn.sock, want, conn)
            conn.mask = want

    def _refill(self, conn: ClientState) -> None:
        with self._lock:
            parts = list(conn.replies)
            conn.backlog -= len(conn.replies)
            conn.replies.clear()
            if conn.dropped_unreported:
                parts.append(event_message("events_dropped", {
                    "count": conn.dropped_unreported, "total": conn.events_dropped}))
                conn.dropped_unreported = 0
            parts.extend(conn.events)
            conn.events.clear()
            if conn.telemetry is not None:
                parts.append(conn.telemetry)
                conn.telemetry = None
        conn.out += b"".join(parts)

    def _drop(self, conn: ClientState, notify: bool = True) -> None:
        with self._lock:
            if conn.closed:
                return
            conn.closed = True
            self._conns.pop(conn.id, None)
        if conn.mask:
            conn.mask = 0
            try:
                self._sel.unregister(conn.sock)
            except (KeyError, ValueError, OSError):
                pass  # never registered, or the socket is already unusable
        conn.sock.close()
        log.debug("IPC client %d disconnected", conn.id)
        if notify:
            self._jobs.put(("closed", conn))

    # -- command thread ------------------------------------------------------------------

    def _command_loop(self) -> None:
        while (job := self._jobs.get()) is not None:
            try:
                if job[0] == "closed":
                    self._dispatcher.client_gone(job[1])
                    continue
                _, conn, req_id, cmd, args = job
                payload = self._dispatcher.execute(conn, req_id, cmd, args)
                with self._lock:
                    if not conn.closed:
                        conn.replies.append(payload)  # backlog unchanged: in flight -> queued
                self._wake()
            except Exception:
                log.exception("IPC command thread error (job %r)", job[:1])
