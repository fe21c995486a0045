"""Simulated weigh scale that speaks the OHAUS or MT-SICS text protocol on a pty or TCP.

The simulator owns the pty master (``os.openpty``) in one thread; the driver opens
:attr:`ScaleSim.port` with pyserial exactly as it would a USB adapter, so the whole serial
path is exercised. With ``transport="tcp"`` the same protocol is served on 127.0.0.1 and
:attr:`ScaleSim.port` is a ``socket://`` URL.

Physics: the gross mass in grams comes from ``mass_source()`` (the simulated bench feeds
the accumulated catch); zero and tare offsets give the displayed net. A change of more
than half a display step makes the reading unstable for ``settle_s`` seconds of ``clock()``
time, during which Gaussian noise of ``noise_g`` grams (from the seeded ``rng``) is added;
a stable reading still flickers by ``stable_noise_g`` (standard deviation, grams: a real
0.01 g balance's repeatability is about one digit). The display is rounded to
``resolution_g``. Gross above ``capacity_g`` is overload, more than 20 display steps
below the empty pan is underload (pan lifted).

Commands. MT-SICS: ``S`` ``SI`` ``Z`` ``T`` ``TAC``; OHAUS: ``IP`` ``P`` ``SP`` ``Z`` ``T``
(OHAUS answers nothing to ``Z``/``T``, as documented). ``S``, ``SP``, ``Z`` and ``T`` wait
up to ``stable_wait_s`` for stability like a real balance, then give up (``S I``,
``Z I``, ``T I``; OHAUS ``SP`` → ``ES``, ``Z``/``T`` ignored). Unknown commands → ``ES``.
Faults (:meth:`ScaleSim.set_faults`): ``unstable``, ``no_reply``, ``error_reply`` and
``garbage`` (random non-ASCII bytes + CR LF).
"""

from __future__ import annotations

import math
import os
import re
import select
import socket
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from control.text import Msg
from devices.scale import GRAMS_PER_UNIT, PROTOCOLS

_TICK_S = 0.02  # select timeout: how often the mass is sampled and stop() is noticed
_UNDERLOAD_STEPS = 20
_MAX_COMMAND = 256  # a longer unterminated command is dropped, like an overflowing UART
_CRLF = b"\r\n"
_ERROR_CODES = {"mt-sics": ("ES", "ET", "EL"), "ohaus": ("ES",)}  # OHAUS documents only ES


@dataclass(frozen=True)
class _Faults:
    unstable: bool = False
    no_reply: bool = False
    error_reply: str | None = None
    garbage: bool = False


def _number(name: str, value: object, *, positive: bool = False) -> float:
    """A finite float >= 0 (> 0 when ``positive``), else ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(Msg("{name} must be a number, got {value!r}", name=name, value=value))
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        if positive:
            raise ValueError(Msg("{name} must be finite and > 0, got {value!r}",
                                 name=name, value=value))
        raise ValueError(Msg("{name} must be finite and >= 0, got {value!r}",
                             name=name, value=value))
    return float(value)


class ScaleSim:
    """A weigh scale on a pty (default) or on a 127.0.0.1 TCP port. See the module doc."""

    def __init__(self, protocol: str = "mt-sics", *,
                 mass_source: Callable[[], float] = lambda: 0.0,
                 rng: np.random.Generator | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 settle_s: float = 1.0, noise_g: float = 0.05, stable_noise_g: float = 0.0,
                 resolution_g: float = 0.01,
                 capacity_g: float = 6200.0, unit: str = "g", stable_wait_s: float = 1.0,
                 transport: str = "pty", link_path: str | os.PathLike[str] | None = None,
                 tcp_port: int = 0) -> None:
        if protocol not in PROTOCOLS:
            raise ValueError(Msg("{field} must be one of {choices}, got {value!r}", field="protocol",
                                 choices=PROTOCOLS, value=protocol))
        if not callable(mass_source) or not callable(clock):
            raise TypeError(Msg("mass_source and clock must be callables"))
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise TypeError(Msg("rng must be a numpy Generator, got {type}",
                                type=type(rng).__name__))
        if unit not in GRAMS_PER_UNIT:
            raise ValueError(Msg("{field} must be one of {choices}, got {value!r}", field="unit",
                                 choices=tuple(GRAMS_PER_UNIT), value=unit))
        if transport not in ("pty", "tcp"):
            raise ValueError(Msg("transport must be 'pty' or 'tcp', got {transport!r}",
                                 transport=transport))
        if link_path is not None and transport != "pty":
            raise ValueError(Msg("link_path is only meaningful with transport='pty'"))
        if type(tcp_port) is not int or not 0 <= tcp_port <= 65535:
            raise ValueError(Msg("tcp_port must be an integer in [0, 65535], got {tcp_port!r}",
                                 tcp_port=tcp_port))
        self.protocol = protocol
        self._mass_source = mass_source
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._clock = clock
        # validated once here: read-only afterwards (public for inspection only)
        self.settle_s = _number("settle_s", settle_s)
        self.noise_g = _number("noise_g", noise_g)
        self.stable_noise_g = _number("stable_noise_g", stable_noise_g)
        self.resolution_g = _number("resolution_g", resolution_g, positive=True)
        self.capacity_g = _number("capacity_g", capacity_g, positive=True)
        self.stable_wait_s = _number("stable_wait_s", stable_wait_s)
        self.unit = unit
        step = self.resolution_g / GRAMS_PER_UNIT[unit]  # display step in the reported unit
        self._decimals = max(0, math.ceil(-math.log10(step) - 1e-9))
        self._transport = transport
        self._link_path = os.fspath(link_path) if link_path is not None else None
        self._tcp_port = tcp_port  # 0 until the first start binds; reused on restart
        self._faults = _Faults()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._failure: BaseException | None = None
        self._master: int | None = None
        self._slave: int | None = None
        self._slave_path = ""
        self._listener: socket.socket | None = None
        self._client: socket.socket | None = None
        self._inbuf = bytearray()
        self._reset_physics()

    # -- public ------------------------------------------------------------------------

    @property
    def port(self) -> str:
        """What to give pyserial: the pty slave (or its stable ``link_path``), or
        ``socket://127.0.0.1:<port>`` for TCP."""
        if self._thread is None:
            raise RuntimeError(Msg("simulator not started"))
        if self._transport == "tcp":
            return f"socket://127.0.0.1:{self._tcp_port}"
        return self._link_path or self._slave_path

    @property
    def zero_offset_g(self) -> float:
        """Gross mass in grams captured by the last zero."""
        return self._zero_g

    @property
    def tare_g(self) -> float:
        """Tare in grams stored by the last tare (0 after zero or ``TAC``)."""
        return self._tare_g

    def set_faults(self, *, unstable: bool = False, no_reply: bool = False,
                   error_reply: str | None = None, garbage: bool = False) -> None:
        """Replace the injected faults (all off by default). ``error_reply`` is the code
        answered to every command: ``ES``/``ET``/``EL`` (MT-SICS) or ``ES`` (OHAUS)."""
        for name, flag in (("unstable", unstable), ("no_reply", no_reply), ("garbage", garbage)):
            if not isinstance(flag, bool):
                raise TypeError(Msg("{name} must be a bool, got {flag!r}", name=name, flag=flag))
        if error_reply is not None and error_reply not in _ERROR_CODES[self.protocol]:
            raise ValueError(
                Msg("{field} must be one of {choices}, got {value!r}", field="error_reply",
                    choices=_ERROR_CODES[self.protocol], value=error_reply)
            )
        # one immutable object swapped in: the protocol thread never sees a half-update
        self._faults = _Faults(unstable, no_reply, error_reply, garbage)

    def start(self) -> ScaleSim:
        """Open a fresh pty (or bind the TCP port) and serve it; tare and zero start at 0
        like a scale switched on with an empty zero memory."""
        if self._thread is not None:
            raise RuntimeError(Msg("simulator already started"))
        self._reset_physics()
        self._stop = threading.Event()
        self._failure = None
        try:
            if self._transport == "pty":
                self._open_pty()
            else:
                self._open_listener()
            self._sample()  # the load on the pan at switch-on is the settled reference
        except BaseException:
            self._close_all()
            raise
        self._thread = threading.Thread(target=self._run, name="scale-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving, join the thread and close every fd; idempotent. Re-raises (as
        RuntimeError) an exception the protocol thread died of, e.g. from ``mass_source``."""
        thread, self._thread = self._thread, None
        if thread is None:
            return
        self._stop.set()
        thread.join()
        self._close_all()
        failure, self._failure = self._failure, None
        if failure is not None:
            raise RuntimeError(Msg("scale simulator thread failed: {failure!r}", failure=failure)) from failure

    def __enter__(self) -> ScaleSim:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # -- transport ---------------------------------------------------------------------

    def _open_pty(self) -> None:
        self._master, self._slave = os.openpty()
        # raw before any client opens it: no echo, no CR/LF translation in either direction
        tty.setraw(self._slave)
        # our slave fd stays open so the master never sees EIO between client sessions;
        # a non-blocking master drops replies nobody reads instead of blocking the thread
        os.set_blocking(self._master, False)
        self._slave_path = os.ttyname(self._slave)
        if self._link_path:
            tmp = f"{self._link_path}.{os.getpid()}.tmp"
            os.symlink(self._slave_path, tmp)
            os.replace(tmp, self._link_path)  # atomic: a reconnecting driver never sees a gap

    def _open_listener(self) -> None:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener = listener
        # a restart rebinds the same port while the old connection sits in TIME_WAIT
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", self._tcp_port))  # loopback only, never all interfaces
        listener.listen(1)
        self._tcp_port = listener.getsockname()[1]

    def _close_all(self) -> None:
        for sock in (self._client, self._listener):
            if sock is not None:
                sock.close()
        self._client = self._listener = None
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None
        link = self._link_path
        if link and os.path.islink(link) and os.readlink(link) == self._slave_path:
            os.unlink(link)

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                if self._master is not None:
                    watched: list[int | socket.socket] = [self._master]
                else:
                    watched = [s for s in (self._listener, self._client) if s is not None]
                ready = select.select(watched, [], [], _TICK_S)[0]
                self._sample()  # sampled every tick so a mass change is timed when it happens
                for source in ready:
                    if source is self._listener:
                        self._accept()
                    else:
                        self._receive()
        except BaseException as exc:  # surfaced by stop(); a silent dead sim hides bugs
            self._failure = exc

    def _accept(self) -> None:
        assert self._listener is not None
        client, _ = self._listener.accept()
        if self._client is not None:  # a new connection replaces the old, like a replug
            self._client.close()
        client.settimeout(0.5)  # a client that stops reading must not block the thread
        self._client = client
        self._inbuf.clear()

    def _receive(self) -> None:
        if self._master is not None:
            try:
                data = os.read(self._master, 4096)
            except BlockingIOError:
                return
        else:
            assert self._client is not None
            try:
                data = self._client.recv(4096)
            except OSError:
                data = b""
            if not data:
                self._client.close()
                self._client = None
                return
        self._inbuf += data
        *commands, rest = re.split(rb"[\r\n]", bytes(self._inbuf))
        self._inbuf = bytearray(rest if len(rest) <= _MAX_COMMAND else b"")
        for command in commands:
            if command and not self._stop.is_set():
                reply = self._handle(command.decode("ascii", errors="replace"))
                if reply is not None:
                    self._send(reply)

    def _send(self, reply: bytes) -> None:
        if self._master is not None:
            try:
                os.write(self._master, reply)
            except BlockingIOError:
                pass  # nobody reads the line: the bytes are lost, as on a real wire
        elif self._client is not None:
            try:
                self._client.sendall(reply)
            except OSError:
                self._client.close()
                self._client = None

    # -- protocol ----------------------------------------------------------------------

    def _handle(self, command: str) -> bytes | None:
        faults = self._faults
        if faults.no_reply:
            return None
        if faults.garbage:
            data = self._rng.integers(0, 256, int(self._rng.integers(4, 24)), dtype=np.uint8)
            data[(data == 10) | (data == 13)] = 0xFF
            data[0] |= 0x80  # never valid ASCII, so it can never pass for a reply
            return data.tobytes() + _CRLF
        if faults.error_reply is not None:
            return faults.error_reply.encode("ascii") + _CRLF
        reply = self._mtsics(command) if self.protocol == "mt-sics" else self._ohaus(command)
        return None if reply is None else reply.encode("ascii") + _CRLF

    def _mtsics(self, command: str) -> str | None:
        if command in ("S", "SI"):
            gross, stable = self._settle(wait=command == "S")
            load = self._load_state("S", gross)
            if load:
                return load
            if command == "S" and not stable:
                return "S I"
            return f"S {'S' if stable else 'D'} {self._display(gross, stable):>10} {self.unit}"
        if command in ("Z", "T"):
            gross, stable = self._settle(wait=True)
            load = self._load_state(command, gross)
            if load or not stable:
                return load or f"{command} I"
            if command == "Z":
                self._zero_g, self._tare_g = gross, 0.0
                return "Z A"
            self._tare_g = gross - self._zero_g
            return f"T S {self._format(self._tare_g):>10} {self.unit}"
        if command == "TAC":
            self._tare_g = 0.0
            return "TAC A"
        return "ES"

    def _ohaus(self, command: str) -> str | None:
        if command in ("IP", "P", "SP"):
            gross, stable = self._settle(wait=command == "SP")
            if command == "SP" and not stable:
                return "ES"  # what OHAUS Explorer sends when SP times out
            # no overload print is documented: the number goes out, the driver checks it
            mark = " " if stable else "?"
            return f"{self._display(gross, stable):>10} {self.unit:<5} {mark}"
        if command in ("Z", "T"):
            gross, stable = self._settle(wait=True)
            if stable and not self._load_state(command, gross):
                if command == "Z":
                    self._zero_g, self._tare_g = gross, 0.0
                else:
                    self._tare_g = gross - self._zero_g
            return None
        return "ES"

    # -- physics -----------------------------------------------------------------------

    def _reset_physics(self) -> None:
        self._zero_g = 0.0
        self._tare_g = 0.0
        self._last_gross: float | None = None
        self._changed_at = -math.inf  # the load present at switch-on counts as settled

    def _sample(self) -> tuple[float, bool]:
        """Current gross mass (grams) and whether the scale considers it stable."""
        now = float(self._clock())
        gross = float(self._mass_source())
        if not math.isfinite(gross):
            raise ValueError(Msg("mass_source returned {gross!r}", gross=gross))
        if self._last_gross is None or abs(gross - self._last_gross) > self.resolution_g / 2:
            if self._last_gross is not None:
                self._changed_at = now
            self._last_gross = gross
        stable = not self._faults.unstable and now - self._changed_at >= self.settle_s
        return gross, stable

    def _settle(self, wait: bool) -> tuple[float, bool]:
        """Sample, and when ``wait`` keep sampling until stable or ``stable_wait_s`` passed
        on ``clock()`` or in real time, whichever first (a frozen clock cannot hang us)."""
        gross, stable = self._sample()
        t0_sim, t0_real = self._clock(), time.monotonic()
        while wait and not stable and not self._stop.is_set():
            if min(self._clock() - t0_sim, time.monotonic() - t0_real) >= self.stable_wait_s:
                break
            time.sleep(_TICK_S)
            gross, stable = self._sample()
        return gross, stable

    def _load_state(self, reply_id: str, gross: float) -> str | None:
        if gross > self.capacity_g:
            return f"{reply_id} +"
        if gross < -_UNDERLOAD_STEPS * self.resolution_g:
            return f"{reply_id} -"
        return None

    def _display(self, gross: float, stable: bool) -> str:
        net = gross - self._zero_g - self._tare_g
        sigma = self.stable_noise_g if stable else self.noise_g
        if sigma > 0.0:
            net += float(self._rng.normal(0.0, sigma))
        return self._format(net)

    def _format(self, mass_g: float) -> str:
        shown_g = round(mass_g / self.resolution_g) * self.resolution_g
        # + 0.0 turns -0.0 into 0.0 so an empty pan never prints "-0.00"
        return f"{shown_g / GRAMS_PER_UNIT[self.unit] + 0.0:.{self._decimals}f}"
