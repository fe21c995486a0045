"""Virtual null-modem cable: two pseudo-terminals joined back to back, no root or socat.

Two ``os.openpty()`` pairs; a relay thread copies bytes master A → master B and back, so
whatever is written on slave path :attr:`NullModem.port_a` is read on :attr:`port_b` and
vice versa — the two ends of an RS-485 line for pyserial and pymodbus (sync and async).

Limits (why tests that need line timing cannot rely on it): a pty has no baud rate, no
parity and no modem lines, so bytes arrive as fast as the relay copies them. Like a real
line without flow control, bytes are dropped (and counted) when the receiving side's
buffer is full. The slave ends are held open here and set raw, so a reader that closes
and reopens a port does not break the pair and sees no echo or line editing.
"""

from __future__ import annotations

import errno
import os
import select
import threading
import tty

from control.text import Msg


class NullModem:
    """A pair of connected serial-port paths; use as a context manager or start()/stop()."""

    def __init__(self, name: str = "nullmodem") -> None:
        self.name = name
        self._fds: list[int] = []
        self._masters: tuple[int, int] | None = None
        self._wake: tuple[int, int] | None = None
        self._thread: threading.Thread | None = None
        self._paths: tuple[str, str] | None = None
        self._lock = threading.Lock()
        self.bytes_a_to_b = 0
        self.bytes_b_to_a = 0
        self.bytes_dropped = 0

    @property
    def port_a(self) -> str:
        """Path of end A (e.g. /dev/pts/5); only valid while started."""
        return self._require_paths()[0]

    @property
    def port_b(self) -> str:
        """Path of end B."""
        return self._require_paths()[1]

    def _require_paths(self) -> tuple[str, str]:
        if self._paths is None:
            raise RuntimeError(Msg("{name}: not started", name=self.name))
        return self._paths

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        """Create both pty pairs and start the relay thread."""
        if self._thread is not None:
            return
        try:
            master_a, slave_a = os.openpty()
            self._fds += [master_a, slave_a]
            master_b, slave_b = os.openpty()
            self._fds += [master_b, slave_b]
            wake_r, wake_w = os.pipe()
            self._fds += [wake_r, wake_w]
            for fd in (slave_a, slave_b):
                tty.setraw(fd)  # no echo or line editing before a port opener configures it
            for fd in (master_a, master_b, wake_r):
                os.set_blocking(fd, False)
            self._paths = (os.ttyname(slave_a), os.ttyname(slave_b))
        except OSError:
            self._close_fds()
            raise
        self._masters = (master_a, master_b)
        self._wake = (wake_r, wake_w)
        self._thread = threading.Thread(target=self._relay, name=f"{self.name}-relay",
                                        daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the relay, join it and close every descriptor (idempotent)."""
        if self._thread is not None and self._wake is not None:
            os.write(self._wake[1], b"x")
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                raise RuntimeError(Msg("{name}: relay thread did not stop", name=self.name))
        self._thread = None
        self._close_fds()

    def _close_fds(self) -> None:
        for fd in self._fds:
            try:
                os.close(fd)
            except OSError:
                pass
        self._fds = []
        self._masters = self._wake = self._paths = None

    def __enter__(self) -> NullModem:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def _relay(self) -> None:
        assert self._masters is not None and self._wake is not None
        master_a, master_b = self._masters
        wake_r = self._wake[0]
        peer = {master_a: master_b, master_b: master_a}
        while True:
            readable, _, _ = select.select([master_a, master_b, wake_r], [], [])
            if wake_r in readable:
                return
            for src in readable:
                try:
                    data = os.read(src, 4096)
                except OSError as exc:
                    # EIO: no slave side open (cannot happen while we hold them); EAGAIN:
                    # select raced with another reader. Neither is fatal for the relay.
                    if exc.errno not in (errno.EIO, errno.EAGAIN):
                        raise
                    continue
                self._forward(peer[src], data, src == master_a)

    def _forward(self, dst: int, data: bytes, a_to_b: bool) -> None:
        sent = 0
        try:
            while sent < len(data):
                sent += os.write(dst, data[sent:])
        except BlockingIOError:
            pass  # receiver's buffer is full: drop the rest as a real line would
        with self._lock:
            if a_to_b:
                self.bytes_a_to_b += sent
            else:
                self.bytes_b_to_a += sent
            self.bytes_dropped += len(data) - sent
