"""Weigh-scale driver for the 1-minute catch: OHAUS and Mettler-Toledo MT-SICS over pyserial.

Line-based ASCII: commands end in CR LF, replies in CR LF (a bare LF is accepted). The pure
parsers :func:`parse_ohaus_line` / :func:`parse_mtsics_line` turn a reply into a
:class:`ScaleReading` (masses in grams, reported unit kept); :class:`Scale` adds the link (any
pyserial URL: device path, ``socket://``, ``rfc2217://``), timeouts, reconnection and the
capacity check. No pyserial exception leaves this module: link failures become
``DeviceDisconnected``, silence ``DeviceTimeout``, bad or refusing replies
``DeviceProtocolError``, motion ``ScaleUnstable``, over/underload ``ScaleOverload``.
"""

from __future__ import annotations

import contextlib
import math
import re
import threading
import time
from dataclasses import dataclass
from types import MappingProxyType

import serial

from control.text import Msg, text_of
from devices.errors import (
    DeviceConfigError,
    DeviceDisconnected,
    DeviceError,
    DeviceProtocolError,
    DeviceTimeout,
    ScaleOverload,
    ScaleUnstable,
)

_TTY_ERROR: type[Exception]
try:  # a pty or tty whose other end vanished fails tcflush() with termios.error, not OSError
    from termios import error as _TTY_ERROR
except ImportError:  # pragma: no cover - non-POSIX
    _TTY_ERROR = OSError
_LINK_ERRORS = (OSError, _TTY_ERROR)  # serial.SerialException is an OSError

#: Grams per reported unit: lb and oz are the exact avoirdupois definitions
#: (1 lb = 453.59237 g, 1 oz = 1/16 lb), ct is the metric carat (0.2 g).
GRAMS_PER_UNIT = MappingProxyType({"g": 1.0, "kg": 1000.0, "mg": 0.001, "lb": 453.59237,
                                   "oz": 28.349523125, "ct": 0.2})
PROTOCOLS = ("ohaus", "mt-sics")
_LINE_OPTIONS = {"baudrate": (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200),
                 "bytesize": (7, 8), "parity": ("N", "E", "O"), "stopbits": (1, 2)}
_MAX_LINE = 128  # the longest documented reply is ~40 bytes: more without LF is a runaway
_READ_SLICE_S = 0.02  # serial read granularity: bounds how late a deadline is noticed
_POLL_INTERVAL_S = 0.1  # pause between stability polls; a reply takes ~25 ms at 9600 baud
_NUMBER = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)\Z")
# OHAUS print: weight right-justified (sign may be apart from the digits), unit, then
# optionally '?' (unstable) and legends (NET, G, TOTAL, hh:mm:ss of interval printing).
_OHAUS_LINE = re.compile(r" *(?P<sign>-?) *(?P<num>\d+(?:\.\d*)?|\.\d+) +(?P<unit>[A-Za-z]+)"
                         r"(?P<rest>(?: .*)?)\Z")
_OHAUS_LEGENDS = frozenset({"NET", "N", "G", "B/G", "GROSS", "T", "TARE", "TOTAL"})
_CLOCK_TIME = re.compile(r"\d{2}:\d{2}:\d{2}\Z")
_MTSICS_ERRORS = {"ES": "syntax error: command not recognised",
                  "ET": "transmission error: parity or buffer overflow",
                  "EL": "logical error: command cannot be executed"}
_MTSICS_REPLY_ID = {"S": "S", "SI": "S", "T": "T", "Z": "Z"}  # SI is answered as "S ..."


def _positive(name: str, value: object, hi: float = math.inf) -> float:
    """``value`` as a float in (0, ``hi``], else ``ValueError`` naming the argument."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(Msg("{name} must be a number, got {value!r}", name=name, value=value))
    if not (math.isfinite(value) and 0.0 < value <= hi):
        if math.isfinite(hi):
            raise ValueError(Msg("{name} must be within (0, {hi:g}], got {value!r}",
                                 name=name, hi=hi, value=value))
        raise ValueError(Msg("{name} must be finite and > 0, got {value!r}",
                             name=name, value=value))
    return float(value)


#: The device name of a scale whose own name is unusable.
_DEFAULT_NAME = "scale"


@dataclass(frozen=True)
class ScaleSettings:
    """How to reach one scale. ``port`` is a pyserial URL or device path.

    ``timeout_s``: seconds one command waits for its reply. ``capacity_g``: maximum load in
    grams; a reading above it is an overload. Invalid values raise ``DeviceConfigError``.
    """

    port: str
    protocol: str
    capacity_g: float
    baudrate: int = 9600
    bytesize: int = 8
    parity: str = "N"
    stopbits: int = 1
    timeout_s: float = 0.5
    name: str = "scale"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise DeviceConfigError(_DEFAULT_NAME, Msg("{field} must be a non-empty string, got {value!r}",
                                                 field="name", value=self.name))

        def bad(message: str) -> DeviceConfigError:
            return DeviceConfigError(self.name, message)

        if not isinstance(self.port, str) or not self.port.strip():
            raise bad(Msg("{field} must be a non-empty string, got {value!r}", field="port",
                          value=self.port))
        if self.protocol not in PROTOCOLS:
            raise bad(Msg("{field} must be one of {choices}, got {value!r}", field="protocol",
                          choices=PROTOCOLS, value=self.protocol))
        for field, allowed in _LINE_OPTIONS.items():
            value = getattr(self, field)
            # exact type: True == 1 and 1.0 == 1 must not pass as a stop bit count
            if type(value) is not type(allowed[0]) or value not in allowed:
                raise bad(Msg("{field} must be one of {choices}, got {value!r}",
                              field=field, choices=allowed, value=value))
        try:
            object.__setattr__(self, "capacity_g", _positive("capacity_g", self.capacity_g))
            object.__setattr__(self, "timeout_s", _positive("timeout_s", self.timeout_s, 60.0))
        except ValueError as exc:
            raise bad(text_of(exc)) from None


@dataclass(frozen=True)
class ScaleReading:
    """One weight reply: ``mass_g`` in grams, ``raw_value`` in the reported ``unit``.

    ``stable`` is False while the scale reports motion; such a reading is never a final
    catch mass. ``raw_line`` is the reply exactly as received, terminator included.
    """

    mass_g: float
    unit: str
    raw_value: float
    stable: bool
    raw_line: bytes


def _decode(line: bytes, command: str, device: str) -> str:
    """The reply text without its CR LF / LF; control or non-ASCII bytes are malformed."""
    if not isinstance(line, (bytes, bytearray)):
        raise TypeError(Msg("line must be bytes, got {type}", type=type(line).__name__))
    body = bytes(line)
    body = body[:-2] if body.endswith(b"\r\n") else body[:-1] if body.endswith(b"\n") else body
    try:
        text = body.decode("ascii")
    except UnicodeDecodeError:
        text = None
    if text is None or not text.isprintable():
        raise DeviceProtocolError(device, Msg("{command}: malformed reply {line!r}",
                                              command=command, line=bytes(line)))
    return text


def _reading(value_text: str, unit: str, stable: bool, line: bytes, command: str,
             device: str) -> ScaleReading:
    """Build a :class:`ScaleReading`, converting ``value_text`` ``unit`` to grams."""
    if not _NUMBER.match(value_text):
        raise DeviceProtocolError(device, Msg("{command}: bad weight {value!r} in {line!r}",
                                              command=command, value=value_text,
                                              line=bytes(line)))
    factor = GRAMS_PER_UNIT.get(unit)
    if factor is None:
        # a counting/percent mode or an exotic unit: refusing beats guessing grams
        raise DeviceProtocolError(device, Msg("{command}: unit {unit!r} is not a known mass "
                                              "unit", command=command, unit=unit))
    value = float(value_text)
    return ScaleReading(value * factor, unit, value, stable, bytes(line))


def parse_ohaus_line(line: bytes, *, command: str = "IP", device: str = "scale") -> ScaleReading:
    """Parse an OHAUS print line such as ``b"    123.45 g  ?\\r\\n"`` (``?`` = unstable).

    ``ES`` (command refused) and malformed lines raise
    :class:`~devices.errors.DeviceProtocolError` naming ``command``.
    """
    text = _decode(line, command, device)
    if text.strip() == "ES":
        raise DeviceProtocolError(device, Msg("{command}: scale answered ES (command refused)",
                                              command=command))
    match = _OHAUS_LINE.match(text)
    if match is None:
        raise DeviceProtocolError(device, Msg("{command}: malformed reply {line!r}",
                                              command=command, line=bytes(line)))
    rest = match["rest"].split()
    stable = not (rest and rest[0] == "?")
    for token in rest[0 if stable else 1 :]:
        if token.upper() not in _OHAUS_LEGENDS and not _CLOCK_TIME.match(token):
            raise DeviceProtocolError(device, Msg("{command}: unexpected {token!r} in {line!r}",
                                                  command=command, token=token,
                                                  line=bytes(line)))
    value_text = match["sign"] + match["num"]
    return _reading(value_text, match["unit"], stable, line, command, device)


def parse_mtsics_line(line: bytes, *, command: str = "SI",
                      device: str = "scale") -> ScaleReading | None:
    """Parse the MT-SICS reply to ``command`` (``S``, ``SI``, ``T`` or ``Z``).

    ``S S     100.00 g`` → stable reading, ``S D ...`` → unstable reading, ``T S ...`` →
    the stored tare as a reading, ``Z A`` → None. ``S I``/``T I``/``Z I`` (busy, no
    stability) raise :class:`~devices.errors.ScaleUnstable`; ``S +``/``S -`` raise
    :class:`~devices.errors.ScaleOverload`; ``ES``/``ET``/``EL``, ``T +``/``Z +`` (range
    exceeded), ``L`` and malformed lines raise :class:`~devices.errors.DeviceProtocolError`.
    """
    reply_id = _MTSICS_REPLY_ID.get(command)
    if reply_id is None:
        raise ValueError(Msg("{field} must be one of {choices}, got {value!r}", field="command",
                             choices=tuple(_MTSICS_REPLY_ID), value=command))
    text = _decode(line, command, device)
    tokens = text.split()
    if len(tokens) == 1 and tokens[0] in _MTSICS_ERRORS:
        code = tokens[0]
        raise DeviceProtocolError(device, Msg("{command}: {code} ({meaning})", command=command,
                                              code=code, meaning=_MTSICS_ERRORS[code]))
    if len(tokens) < 2 or tokens[0] != reply_id:
        raise DeviceProtocolError(device, Msg("{command}: unexpected reply {line!r}",
                                              command=command, line=bytes(line)))
    status = tokens[1]
    if len(tokens) == 2 and status in ("I", "L", "+", "-"):
        error: type[DeviceError] = DeviceProtocolError
        reply = " ".join(tokens)
        if status == "I":
            error, what = ScaleUnstable, Msg(
                "{command}: not executable: busy or no stability reached ({reply})",
                command=command, reply=reply)
        elif status == "L":
            what = Msg("{command}: logical error: parameter not allowed ({reply})",
                       command=command, reply=reply)
        elif reply_id == "S":
            error = ScaleOverload
            what = (Msg("{command}: overload ({reply})", command=command, reply=reply)
                    if status == "+" else
                    Msg("{command}: underload ({reply})", command=command, reply=reply))
        elif status == "+":  # T/Z: the tare or zero-setting range, not the weighing range
            what = Msg("{command}: upper limit of range exceeded ({reply})",
                       command=command, reply=reply)
        else:
            what = Msg("{command}: lower limit of range exceeded ({reply})",
                       command=command, reply=reply)
        raise error(device, what)
    if len(tokens) == 2 and reply_id == "Z" and status == "A":
        return None
    if len(tokens) == 4 and status in ("S", "D" if reply_id == "S" else "S") and reply_id != "Z":
        return _reading(tokens[2], tokens[3], status == "S", line, command, device)
    raise DeviceProtocolError(device, Msg("{command}: unexpected reply {line!r}",
                                          command=command, line=bytes(line)))


class Scale:
    """One weigh scale on a serial link; thread-safe (one command at a time).

    After :meth:`connect`, a link failure closes the port and the next call reopens it, so a
    replugged adapter or restarted simulator is picked up without intervention.
    """

    def __init__(self, settings: ScaleSettings) -> None:
        if not isinstance(settings, ScaleSettings):
            raise TypeError(Msg("settings must be ScaleSettings, got {type}",
                                type=type(settings).__name__))
        self._settings = settings
        self._ser: serial.SerialBase | None = None
        self._wanted = False  # connect() called and close() not: reopen on demand
        self._rx = bytearray()
        self._lock = threading.Lock()

    @property
    def name(self) -> str:
        return self._settings.name

    @property
    def settings(self) -> ScaleSettings:
        return self._settings

    @property
    def is_connected(self) -> bool:
        """True while the port is open (it may still turn out dead on the next command)."""
        return self._ser is not None

    def connect(self) -> None:
        """Open the port; :class:`~devices.errors.DeviceDisconnected` if it cannot be."""
        with self._lock:
            self._wanted = True
            if self._ser is None:
                self._open()

    def close(self) -> None:
        """Close the port; later commands fail until :meth:`connect` is called again."""
        with self._lock:
            self._wanted = False
            self._drop()

    def __enter__(self) -> Scale:
        self.connect()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def read(self) -> ScaleReading:
        """The current weight immediately (OHAUS ``IP``, MT-SICS ``SI``), stable or not."""
        with self._lock:
            return self._read_now()

    def read_stable(self, timeout_s: float = 5.0) -> ScaleReading:
        """A stable weight, waiting up to ``timeout_s`` seconds for the scale to settle.

        OHAUS polls ``IP`` until the ``?`` disappears (``SP`` has no bounded wait: some
        models answer ``ES`` only after 40 s). MT-SICS sends ``S``, which the balance answers
        once stable or with ``S I`` after its own stability timeout; ``S`` is repeated while
        time is left. Raises :class:`~devices.errors.ScaleUnstable` when time runs out.
        """
        timeout_s = _positive("timeout_s", timeout_s)
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while True:
                if self._settings.protocol == "ohaus":
                    reading: ScaleReading | None = self._read_now()
                else:
                    # the balance may hold its reply until stable: allow the whole budget
                    wait_s = max(deadline - time.monotonic(), 0.0) + self._settings.timeout_s
                    try:
                        reading = self._parse(self._query(("S",), wait_s), "S")
                    except ScaleUnstable:  # "S I": the balance gave up waiting; ask again
                        reading = None
                if reading is not None and reading.stable:
                    return reading
                left_s = deadline - time.monotonic()
                if left_s <= 0.0:
                    command = "IP" if self._settings.protocol == "ohaus" else "S"
                    if reading is not None:
                        raise ScaleUnstable(self.name, Msg(
                            "{command}: no stable reading within {timeout_s:g} s (last "
                            "{mass_g:.6g} g)", command=command, timeout_s=timeout_s,
                            mass_g=reading.mass_g))
                    raise ScaleUnstable(self.name, Msg(
                        "{command}: no stable reading within {timeout_s:g} s",
                        command=command, timeout_s=timeout_s))
                time.sleep(min(_POLL_INTERVAL_S, left_s))

    def zero(self, timeout_s: float = 5.0) -> None:
        """Zero the scale (``Z``), waiting up to ``timeout_s`` seconds for it to be taken."""
        self._action("Z", timeout_s)

    def tare(self, timeout_s: float = 5.0) -> float | None:
        """Tare the scale (``T``); return the stored tare in grams when the protocol reports
        it (MT-SICS ``T S``), else None (OHAUS). Waits up to ``timeout_s`` seconds."""
        reading = self._action("T", timeout_s)
        return None if reading is None else reading.mass_g

    # -- internals (called with the lock held) ------------------------------------------

    def _read_now(self) -> ScaleReading:
        command = "IP" if self._settings.protocol == "ohaus" else "SI"
        reading = self._parse(self._query((command,), self._settings.timeout_s), command)
        assert reading is not None  # only a Z reply parses to None
        return reading

    def _action(self, command: str, timeout_s: float) -> ScaleReading | None:
        timeout_s = _positive("timeout_s", timeout_s)
        with self._lock:
            if self._settings.protocol == "mt-sics":
                return self._parse(self._query((command,), timeout_s), command)
            # OHAUS documents no reply to Z/T, only ES when refused. A trailing IP proves
            # the scale is alive and took the command (it answers in order), and bounds the
            # wait for a possible ES.
            line = self._query((command, "IP"), timeout_s, label=command)
            if line.strip() == b"ES":
                # drain the IP answer, else it would answer the next command
                with contextlib.suppress(DeviceTimeout, DeviceProtocolError):
                    self._read_line("IP", self._settings.timeout_s)
                raise DeviceProtocolError(self.name, Msg("{command}: scale answered ES (refused)",
                                                         command=command))
            parse_ohaus_line(line, command=f"{command}+IP", device=self.name)
            return None

    def _parse(self, line: bytes, command: str) -> ScaleReading | None:
        """Parse a reply; a weight above ``capacity_g`` is an overload whatever the scale
        says (OHAUS documents no overload print)."""
        reading: ScaleReading | None
        if self._settings.protocol == "ohaus":
            reading = parse_ohaus_line(line, command=command, device=self.name)
        else:
            reading = parse_mtsics_line(line, command=command, device=self.name)
        capacity_g = self._settings.capacity_g
        if reading is not None and reading.mass_g > capacity_g:
            raise ScaleOverload(self.name, Msg("{command}: {mass_g:.6g} g exceeds capacity "
                                               "{capacity_g:g} g", command=command,
                                               mass_g=reading.mass_g, capacity_g=capacity_g))
        return reading

    def _open(self) -> None:
        s = self._settings
        line = {field: getattr(s, field) for field in _LINE_OPTIONS}
        try:
            # exclusive: one process owns the scale; a second opener fails loudly
            self._ser = serial.serial_for_url(s.port, timeout=_READ_SLICE_S,
                                              write_timeout=s.timeout_s, exclusive=True, **line)
        except ValueError as exc:  # unknown URL scheme or option pyserial refuses
            raise DeviceConfigError(self.name, Msg("cannot use port {port!r}: {error}",
                                                   port=s.port, error=str(exc))) from exc
        except _LINK_ERRORS as exc:
            raise DeviceDisconnected(self.name, Msg("cannot open {port!r}: {error}",
                                                    port=s.port, error=str(exc))) from exc
        self._rx.clear()

    def _drop(self) -> None:
        ser, self._ser = self._ser, None
        self._rx.clear()
        if ser is not None:
            with contextlib.suppress(*_LINK_ERRORS):  # the link is gone: best effort
                ser.close()

    def _link_lost(self, command: str, exc: BaseException) -> DeviceDisconnected:
        self._drop()
        return DeviceDisconnected(self.name, Msg("{command}: link to {port!r} lost: {error}",
                                                command=command, port=self._settings.port,
                                                error=str(exc)))

    def _query(self, commands: tuple[str, ...], timeout_s: float, label: str = "") -> bytes:
        """Send ``commands`` in one write and return the first reply line."""
        label = label or commands[0]
        if not self._wanted:
            raise DeviceDisconnected(self.name, Msg("{command}: not connected (call connect())",
                                                    command=label))
        payload = b"".join(c.encode("ascii") + b"\r\n" for c in commands)
        for attempt in (1, 2):
            if self._ser is None:
                self._open()
            ser = self._ser
            assert ser is not None
            try:
                # a late reply to an earlier, timed-out command must not answer this one
                ser.reset_input_buffer()
                if ser.in_waiting:  # a socket at EOF reads as ready: this read raises
                    ser.read(ser.in_waiting)
                self._rx.clear()
                ser.write(payload)
                break
            except serial.SerialTimeoutException as exc:
                raise DeviceTimeout(self.name, Msg("{command}: write blocked > {timeout_s:g} s",
                                                   command=label,
                                                   timeout_s=self._settings.timeout_s)) from exc
            except _LINK_ERRORS as exc:
                lost = self._link_lost(label, exc)
                if attempt == 2:
                    raise lost from exc
                # the port went stale (adapter replugged, simulator restarted) before the
                # command left: reopening and resending once cannot execute it twice
        return self._read_line(label, timeout_s)

    def _read_line(self, command: str, timeout_s: float) -> bytes:
        """One LF-terminated reply line, waiting at most ``timeout_s`` seconds."""
        deadline = time.monotonic() + timeout_s
        while True:
            end = self._rx.find(b"\n")
            if end >= 0:
                line = bytes(self._rx[: end + 1])
                del self._rx[: end + 1]
                return line
            if len(self._rx) > _MAX_LINE:
                junk = bytes(self._rx[:32])
                self._rx.clear()
                raise DeviceProtocolError(self.name, Msg(
                    "{command}: no line end in {max_bytes} bytes ({junk!r}...)",
                    command=command, max_bytes=_MAX_LINE, junk=junk))
            if time.monotonic() >= deadline:
                if self._rx:
                    raise DeviceTimeout(self.name, Msg(
                        "{command}: no reply within {timeout_s:.3g} s (partial {partial!r})",
                        command=command, timeout_s=timeout_s, partial=bytes(self._rx)))
                raise DeviceTimeout(self.name, Msg("{command}: no reply within {timeout_s:.3g} s",
                                                   command=command, timeout_s=timeout_s))
            ser = self._ser
            assert ser is not None  # only _drop() clears it, always followed by a raise
            try:
                self._rx += ser.read(max(1, ser.in_waiting))
            except _LINK_ERRORS as exc:
                raise self._link_lost(command, exc) from exc
