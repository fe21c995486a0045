"""Modbus for the bench: the client side of pymodbus (the simulated server's side is
:mod:`devices.sim.modbus_server` and :mod:`devices.sim.modbus_handler`; no other module
imports pymodbus).

* :class:`ModbusLink` — synchronous client (Modbus TCP or RTU on a pyserial URL) for the
  engine's plain 100 ms loop. Every pymodbus/pyserial failure becomes a
  :mod:`devices.errors` type: no (valid) reply in ``timeout_s * (1 + retries)`` →
  :class:`DeviceTimeout` (a bad-CRC frame is dropped by pymodbus and ends here too); a
  Modbus exception reply → :class:`DeviceProtocolError` (``code`` = exception code, the
  register and device in the message); link down / refused / closed by the peer →
  :class:`DeviceDisconnected`. The next request after a disconnect reconnects.
* Register codecs (:func:`decode_float32`, :func:`encode_uint32` …) on top of pymodbus'
  ``convert_from_registers`` / ``convert_to_registers`` so drivers decode a block read
  without touching pymodbus. Byte order inside a register is big-endian (Modbus).
* The simulated server is not here: :mod:`devices.sim.modbus_server` (a test keeps the
  real devices free of the simulator).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal, Protocol, TypeVar, cast

from pymodbus import ModbusException
from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.exceptions import ConnectionException, ModbusIOException
from pymodbus.framer import FramerType

from control.text import Msg, text_of
from devices.errors import DeviceConfigError, DeviceDisconnected, DeviceProtocolError, DeviceTimeout

WordOrder = Literal["big", "little"]
_DT = ModbusTcpClient.DATATYPE


class _Reply(Protocol):
    """What :meth:`ModbusLink._request` needs of a reply (pymodbus' ModbusPDU)."""

    def isError(self) -> bool: ...


class _Closable(Protocol):
    """A typed view of the clients' ``close()`` (pymodbus leaves it unannotated)."""

    def close(self) -> None: ...


_T = TypeVar("_T", bound=_Reply)
_BAUDRATES = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200)
_EXCEPTION_NAMES = {1: "illegal function", 2: "illegal data address", 3: "illegal data value",
                    4: "device failure", 5: "acknowledge", 6: "device busy",
                    10: "gateway path unavailable", 11: "gateway target failed to respond"}


def _int_in(name: str, value: object, lo: int, hi: int) -> int:
    """``value`` if it is an int in [lo, hi], else ValueError naming field and range."""
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(Msg("{name} must be an integer in [{lo}, {hi}], got {value!r}",
                             name=name, lo=lo, hi=hi, value=value))
    return value


def _word_order(name: str, value: str) -> WordOrder:
    if value not in ("big", "little"):
        raise ValueError(Msg("{name} must be 'big' or 'little', got {value!r}",
                             name=name, value=value))
    return value  # type: ignore[return-value]


def decode_float32(registers: Sequence[int], word_order: WordOrder = "big") -> float:
    """FLOAT32 from two registers; ``word_order='little'`` for word-swapped (CDAB) devices."""
    _int_in("len(registers)", len(registers), 2, 2)
    # Two registers of FLOAT32 decode to one float (the union covers the other types).
    return float(cast(float, ModbusTcpClient.convert_from_registers(
        list(registers), _DT.FLOAT32, word_order=_word_order("word_order", word_order))))


def encode_float32(value: float, word_order: WordOrder = "big") -> list[int]:
    """Two registers holding FLOAT32 ``value`` (must be finite)."""
    if not math.isfinite(value):
        raise ValueError(Msg("{field} must be a finite float, got {value!r}", field="value",
                             value=value))
    return ModbusTcpClient.convert_to_registers(
        float(value), _DT.FLOAT32, word_order=_word_order("word_order", word_order))


def decode_uint32(registers: Sequence[int], word_order: WordOrder = "little") -> int:
    """Unsigned 32-bit from two registers; 'little' = low word first (FX3U 32-bit D)."""
    _int_in("len(registers)", len(registers), 2, 2)
    # Two registers of UINT32 decode to one int (the union covers the other types).
    return int(cast(int, ModbusTcpClient.convert_from_registers(
        list(registers), _DT.UINT32, word_order=_word_order("word_order", word_order))))


def encode_uint32(value: int, word_order: WordOrder = "little") -> list[int]:
    """Two registers holding ``value`` in [0, 2**32 - 1]."""
    return ModbusTcpClient.convert_to_registers(
        _int_in("value", value, 0, 0xFFFFFFFF), _DT.UINT32,
        word_order=_word_order("word_order", word_order))


@dataclass(frozen=True)
class ModbusSettings:
    """Where and how to talk Modbus. ``port`` is the TCP port; ``serial_port`` the RTU
    pyserial URL (``/dev/ttyUSB0``, a pty path, ``socket://host:port``). ``timeout_s``
    is per try and a request is tried ``1 + retries`` times, so keep both small: the
    control loop runs at 100 ms."""

    transport: Literal["tcp", "rtu"] = "tcp"
    host: str = "127.0.0.1"
    port: int = 502
    serial_port: str = ""
    baudrate: int = 9600
    parity: Literal["N", "E", "O"] = "N"
    bytesize: int = 8
    stopbits: int = 1
    timeout_s: float = 0.2
    retries: int = 1
    name: str = "modbus"

    def __post_init__(self) -> None:
        name = self.name or "modbus"
        try:
            if not isinstance(self.name, str) or not self.name:
                raise ValueError(Msg("{field} must be a non-empty string, got {value!r}",
                                     field="name", value=self.name))
            if self.transport not in ("tcp", "rtu"):
                raise ValueError(Msg("{field} must be 'tcp' or 'rtu', got {value!r}",
                                     field="transport", value=self.transport))
            if self.transport == "tcp":
                if not self.host:
                    raise ValueError(Msg("{field} must be a non-empty host name or address",
                                         field="host"))
                _int_in("port", self.port, 1, 65535)
            elif not isinstance(self.serial_port, str) or not self.serial_port:
                raise ValueError(Msg("{field} must name the serial port (pyserial URL)",
                                     field="serial_port"))
            if self.baudrate not in _BAUDRATES:
                raise ValueError(Msg("{field} must be one of {choices}, got {value!r}",
                                     field="baudrate", choices=list(_BAUDRATES),
                                     value=self.baudrate))
            if self.parity not in ("N", "E", "O"):
                raise ValueError(Msg("{field} must be 'N', 'E' or 'O', got {value!r}",
                                     field="parity", value=self.parity))
            _int_in("bytesize", self.bytesize, 7, 8)
            _int_in("stopbits", self.stopbits, 1, 2)
            if not isinstance(self.timeout_s, int | float) or not 0.01 <= self.timeout_s <= 10:
                raise ValueError(Msg("{field} must be in [0.01, 10] s, got {value!r}",
                                     field="timeout_s", value=self.timeout_s))
            _int_in("retries", self.retries, 0, 5)
        except ValueError as exc:
            raise DeviceConfigError(name, text_of(exc)) from None

    @property
    def endpoint(self) -> str:
        """Human-readable address of the other end."""
        if self.transport == "tcp":
            return f"tcp://{self.host}:{self.port}"
        return f"{self.serial_port} ({self.baudrate} {self.bytesize}{self.parity}{self.stopbits})"


class ModbusLink:
    """Synchronous Modbus client; one request at a time (a lock serialises callers).

    Addresses are 0-based protocol addresses (holding register n = FX3U D n). A device
    that goes away shows as :class:`DeviceDisconnected` on TCP (peer closed, then
    connection refused) but as :class:`DeviceTimeout` on RTU (the port stays open and
    nobody answers). After either, the next request reconnects by itself.
    """

    def __init__(self, settings: ModbusSettings) -> None:
        self.settings = settings
        self.name = settings.name
        self._lock = threading.RLock()
        s = settings
        self._client: ModbusTcpClient | ModbusSerialClient
        if s.transport == "tcp":
            self._client = ModbusTcpClient(s.host, port=s.port, name=s.name,
                                           timeout=s.timeout_s, retries=s.retries)
        else:
            self._client = ModbusSerialClient(
                s.serial_port, framer=FramerType.RTU, baudrate=s.baudrate,
                bytesize=s.bytesize, parity=s.parity, stopbits=s.stopbits, name=s.name,
                timeout=s.timeout_s, retries=s.retries)

    @property
    def connected(self) -> bool:
        """True while the socket / serial port is open (not proof the device answers)."""
        return bool(self._client.connected)

    def connect(self) -> None:
        """Open the link; :class:`DeviceDisconnected` if the port or host is unreachable."""
        with self._lock:
            try:
                ok = self._client.connect()
            except (ModbusException, OSError):
                ok = False
            if not ok:
                raise DeviceDisconnected(self.name, Msg("cannot connect to {endpoint}",
                                                         endpoint=self.settings.endpoint))

    def close(self) -> None:
        """Close the link (idempotent); the next request reconnects."""
        with self._lock:
            self._close_client()

    def _close_client(self) -> None:
        client: _Closable = self._client
        client.close()

    def __enter__(self) -> ModbusLink:
        self.connect()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _request(self, what: str, address: int, device_id: int,
                 call: Callable[[], _T]) -> _T:
        where = Msg("{request} at register {address} (0x{address:04X}), device id {device_id}",
                    request=what, address=address, device_id=device_id)
        with self._lock:
            if not self._client.connected:
                self.connect()
            try:
                reply = call()
            except ConnectionException as exc:
                self._close_client()
                raise DeviceDisconnected(self.name, Msg("{where}: link lost ({error})",
                                                         where=where, error=str(exc))) from exc
            except ModbusIOException as exc:
                s = self.settings
                raise DeviceTimeout(self.name, Msg("{where}: no valid reply within {timeout_s} s "
                                                   "({attempts} attempt(s))", where=where,
                                                   timeout_s=s.timeout_s,
                                                   attempts=1 + s.retries)) from exc
            except ModbusException as exc:
                raise DeviceProtocolError(self.name, Msg("{where}: {error}", where=where,
                                                         error=str(exc))) from exc
            except OSError as exc:
                self._close_client()
                raise DeviceDisconnected(self.name, Msg("{where}: {error}", where=where,
                                                        error=str(exc))) from exc
        if reply.isError():
            code = getattr(reply, "exception_code", None)
            text = _EXCEPTION_NAMES.get(code, "unknown") if code is not None else "error reply"
            raise DeviceProtocolError(self.name, Msg("{where}: exception reply {code} ({name})",
                                                     where=where, code=code, name=text),
                                      code=code)
        return reply

    def _check_id(self, device_id: int) -> int:
        if self.settings.transport == "rtu":
            return _int_in("device_id", device_id, 1, 247)
        return _int_in("device_id", device_id, 0, 255)

    def _read(self, fc: int, address: int, count: int, device_id: int) -> list[int]:
        _int_in("address", address, 0, 65535)
        _int_in("count", count, 1, min(125, 65536 - address))
        self._check_id(device_id)
        c = self._client
        fn = c.read_holding_registers if fc == 3 else c.read_input_registers
        what = "read holding" if fc == 3 else "read input"
        reply = self._request(f"{what} x{count}", address, device_id,
                              lambda: fn(address, count=count, device_id=device_id))
        regs = list(reply.registers)
        if len(regs) != count:  # a garbled TCP reply can carry another length
            raise DeviceProtocolError(self.name, Msg(
                "{request} at register {address}: asked for {count} registers, got {got}",
                request=what, address=address, count=count, got=len(regs)))
        return regs

    def read_holding(self, address: int, count: int = 1, device_id: int = 1) -> list[int]:
        """Read ``count`` (1–125) holding registers (FC 03) as unsigned 16-bit ints."""
        return self._read(3, address, count, device_id)

    def read_input(self, address: int, count: int = 1, device_id: int = 1) -> list[int]:
        """Read ``count`` (1–125) input registers (FC 04) as unsigned 16-bit ints."""
        return self._read(4, address, count, device_id)

    def write_register(self, address: int, value: int, device_id: int = 1) -> None:
        """Write one holding register (FC 06), ``value`` in [0, 65535]."""
        _int_in("address", address, 0, 65535)
        _int_in("value", value, 0, 0xFFFF)
        self._check_id(device_id)
        self._request("write register", address, device_id, lambda: self._client.write_register(
            address, value, device_id=device_id))

    def write_registers(self, address: int, values: Sequence[int], device_id: int = 1) -> None:
        """Write 1–123 consecutive holding registers (FC 16), each in [0, 65535]."""
        _int_in("address", address, 0, 65535)
        vals = list(values)
        _int_in("len(values)", len(vals), 1, min(123, 65536 - address))
        for i, v in enumerate(vals):
            _int_in(f"values[{i}]", v, 0, 0xFFFF)
        self._check_id(device_id)
        self._request(f"write registers x{len(vals)}", address, device_id,
                      lambda: self._client.write_registers(address, vals, device_id=device_id))

    def read_float32(self, address: int, device_id: int = 1, word_order: WordOrder = "big",
                     input_registers: bool = False) -> float:
        """FLOAT32 at ``address``/``address+1``; input registers (FC 04) if asked."""
        read = self.read_input if input_registers else self.read_holding
        return decode_float32(read(address, 2, device_id), word_order)

    def write_float32(self, address: int, value: float, device_id: int = 1,
                      word_order: WordOrder = "big") -> None:
        """Write FLOAT32 ``value`` into two holding registers in one FC 16."""
        self.write_registers(address, encode_float32(value, word_order), device_id)

    def read_uint32(self, address: int, device_id: int = 1, word_order: WordOrder = "little",
                    input_registers: bool = False) -> int:
        """Unsigned 32-bit at ``address``/``address+1`` (default low word first)."""
        read = self.read_input if input_registers else self.read_holding
        return decode_uint32(read(address, 2, device_id), word_order)

    def write_uint32(self, address: int, value: int, device_id: int = 1,
                     word_order: WordOrder = "little") -> None:
        """Write unsigned 32-bit ``value`` into two holding registers in one FC 16."""
        self.write_registers(address, encode_uint32(value, word_order), device_id)
