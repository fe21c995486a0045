"""The pymodbus server classes behind :class:`devices.sim.modbus_server.ModbusSimServer`:
a request decoder and a per-connection handler that answer as the Modbus Application
Protocol v1.1b3 says where pymodbus 3.16's server does not. Each work-around is here,
in our subclasses, not in pymodbus:

* Exception replies (§7). pymodbus answers every request it cannot decode with function
  0x80 and exception 01: its decoders turn a failed quantity check into "undecodable"
  and the handler then builds the reply without the function code. :class:`SpecDecoder`
  checks the request first and answers ``FC | 0x80`` with 01 ILLEGAL FUNCTION for a
  function code it does not implement, 03 ILLEGAL DATA VALUE for data outside §6
  (:func:`devices.sim.modbus_checks.request_ok`; pymodbus also executed FC05 with any
  value as ON). An address range outside the map still answers 02 from the datastore.
* Unit ids (our handler). 0 is broadcast: every station executes the request and none
  answers. 255 on TCP means "the server itself" and is served by the first device (the
  reply echoes 255). Any other id that is not served stays silent, as an absent RS-485
  station does (pymodbus would answer 0B).
* Framing. TCP: pymodbus keeps bytes whose MBAP header is invalid and waits for more
  forever, so that connection never answers again; we close a connection on a header
  that cannot be Modbus (protocol id not 0, length outside 2..254) and on a frame left
  incomplete for ``_TCP_PARTIAL_S``; other and new connections are served as before.
  RTU: pymodbus sizes a frame by its function code, so it skips an unknown one as
  noise, and a noise fragment it keeps swallows the next request. We size an unknown
  function's frame by its CRC and drop bytes left incomplete before a silence of
  ``_RTU_SILENCE_S`` (the t3.5 rule, lengthened for ptys and a busy scheduler).
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable
from typing import TypeAlias

from pymodbus.constants import ExcCodes
from pymodbus.framer import FramerRTU
from pymodbus.pdu import DecodePDU, ExceptionResponse, ModbusPDU
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.server.requesthandler import ServerRequestHandler

from devices.sim.faults import ModbusFaults
from devices.sim.modbus_checks import mbap_ok, request_ok

_log = logging.getLogger(__name__)
#: A peer's address as pymodbus passes it (a socket address on TCP; None on a serial line).
_Addr: TypeAlias = tuple[object, ...]

#: A TCP frame still incomplete this long after its last byte ends its connection [s].
_TCP_PARTIAL_S = 0.5
#: RTU bytes still incomplete after this much silence were noise [s] (t3.5 = 4 ms at 9600).
_RTU_SILENCE_S = 0.05


def _crc_frame_size(data: bytes) -> int:
    """Length of the shortest RTU frame (>= 4 bytes) at the start of ``data`` whose CRC
    checks, or 0: how an unknown function's frame is found without a length field."""
    crc = 0xFFFF
    for k in range(min(len(data), 256) - 1):
        if k >= 2 and data[k] == crc & 0xFF and data[k + 1] == crc >> 8:
            return k + 2
        crc = (crc >> 8) ^ FramerRTU.crc16_table[(crc ^ data[k]) & 0xFF]
    return 0


class _Rejected(ModbusPDU):
    """A request refused before the datastore: answered ``FC | 0x80`` + ``exception_code``."""

    def __init__(self, function_code: int, exception_code: int) -> None:
        super().__init__()
        self.function_code = function_code
        self.exception_code = exception_code

    async def datastore_update(self, context: object, device_id: int) -> ModbusPDU:
        return ExceptionResponse(self.function_code, self.exception_code)


class _UnknownRtuFrame(ModbusPDU):
    """Sizes an RTU frame with an unknown function code by its CRC, for the RTU framer."""

    @classmethod
    def calculateRtuFrameSize(cls, data: bytes) -> int:
        return _crc_frame_size(data)


class SpecDecoder(DecodePDU):
    """pymodbus' request decoder, but every request decodes: a refused one as
    :class:`_Rejected` with the exception code §7 gives (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__(True)

    def lookupPduClass(self, data: bytes) -> type[ModbusPDU] | None:
        pdu_class = super().lookupPduClass(data)
        if pdu_class is None and _crc_frame_size(data):
            return _UnknownRtuFrame
        return pdu_class

    def decode(self, frame: bytes) -> ModbusPDU | None:
        fc = frame[0]
        if fc & 0x80 or self.pdu_table.get(fc, (None, None))[0] is None:
            return _Rejected(fc, ExcCodes.ILLEGAL_FUNCTION)
        if not request_ok(fc, frame[1:]):
            return _Rejected(fc, ExcCodes.ILLEGAL_VALUE)
        pdu = super().decode(frame)
        return pdu if pdu is not None else _Rejected(fc, ExcCodes.ILLEGAL_VALUE)


class _SimHandler(ServerRequestHandler):
    """Per-connection handler: unit ids, framing recovery, faults on outgoing bytes.

    Receiving is ours, not pymodbus': every complete frame in the buffer is answered in
    order (pymodbus takes one frame per read into a single "last request" slot, and its
    send empties the receive buffer, so a pipelined request was lost).
    """

    def __init__(self, owner: SimTcpServer | SimSerialServer) -> None:
        super().__init__(  # type: ignore[no-untyped-call]  # pymodbus leaves it unannotated
            owner, owner.trace_packet, owner.trace_pdu, owner.trace_connect)
        self._faults = owner.faults
        self._ids = owner.device_ids
        self._own_id = owner.own_id
        self._rtu = isinstance(self.framer, FramerRTU)
        self._kept = b""  # bytes left in the buffer by the last callback_data
        self._last_rx = 0.0
        self._partial: asyncio.TimerHandle | None = None
        self._tasks: set[asyncio.Task[None]] = set()

    def callback_data(self, data: bytes, addr: _Addr | None = None) -> int:
        if self._faults.request_lost(data):
            return len(data)  # a cut cable: the device never sees these bytes
        self._cancel_partial()
        used = self._noise_before_silence(data) if self._rtu else 0
        while used < len(data):
            if not self._rtu and not mbap_ok(data[used:]):
                # Why: TCP has no frame delimiter; past a header that cannot be Modbus the
                # position in the stream is lost, and pymodbus would wait on it forever.
                self.close()
                return len(data)
            size, pdu = self.framer.handleFrame(data[used:], 0, 0)
            if not size:
                break
            used += size
            if pdu is not None:
                task = self.loop.create_task(self._answer(pdu, addr))
                self._tasks.add(task)
                task.add_done_callback(self._tasks.discard)
        self._kept = data[used:]
        if self._kept and not self._rtu:
            self._partial = self.loop.call_later(_TCP_PARTIAL_S, self.close)
        return used

    def _noise_before_silence(self, data: bytes) -> int:
        """RTU: how many leading bytes to drop — those kept from before a silence of
        ``_RTU_SILENCE_S`` (a frame ends at a silence: an incomplete one was noise)."""
        now, last = self.loop.time(), self._last_rx
        self._last_rx = now
        if self._kept and data.startswith(self._kept) and now - last >= _RTU_SILENCE_S:
            return len(self._kept)
        return 0

    def _cancel_partial(self) -> None:
        if self._partial is not None:
            self._partial.cancel()
            self._partial = None

    def callback_disconnected(self, exc: Exception | None) -> None:
        self._cancel_partial()
        super().callback_disconnected(exc)

    async def _answer(self, pdu: ModbusPDU, addr: _Addr | None) -> None:
        unit = pdu.dev_id
        before = getattr(self.server, "before_request", None)
        if before is not None:
            await before()
        seen = getattr(self.server, "request_seen", None)
        if seen is not None:
            for device_id in (self._ids if unit == 0 else (unit,)):
                seen(device_id)
        if unit == 0:
            for device_id in sorted(self._ids):
                await self._execute(pdu, device_id)
            return
        device_id = self._own_id if unit == 255 and self._own_id is not None else unit
        if device_id not in self._ids:
            return
        response = await self._execute(pdu, device_id)
        response.transaction_id, response.dev_id = pdu.transaction_id, unit
        self.pdu_send(response, addr=addr)

    async def _execute(self, pdu: ModbusPDU, device_id: int) -> ModbusPDU:
        try:
            return await pdu.datastore_update(self.server.context, device_id)
        except Exception:  # as pymodbus: a datastore failure answers 04
            _log.exception("datastore failed on %s for device %s", pdu, device_id)
            return ExceptionResponse(pdu.function_code, ExcCodes.DEVICE_FAILURE)

    def send(self, data: bytes, addr: _Addr | None = None) -> None:
        frame, delay_s = self._faults.apply(data)
        if frame is None:
            return
        slow = self._faults.slow_byte_s
        if slow > 0:  # a slow device: one byte at a time
            for i in range(len(frame)):
                self.loop.call_later(delay_s + i * slow, self._send_now, frame[i:i + 1], addr)
        elif delay_s > 0:
            self.loop.call_later(delay_s, self._send_now, frame, addr)
        else:
            self._send_now(frame, addr)

    def _send_now(self, frame: bytes, addr: _Addr | None) -> None:
        pending = self.recv_buffer  # pymodbus' send empties it (a client's flush)
        super().send(frame, addr)
        self.recv_buffer = pending


class _SimHook:
    """Server mixin: pymodbus asks ``callback_new_connection`` for each connection's
    handler (TCP accept, or the serial port opening); we hand out ours."""

    faults: ModbusFaults
    device_ids: frozenset[int]
    own_id: int | None  # the device unit id 255 reaches (TCP); None on RTU
    request_seen: Callable[[int], None]  # called with each addressed device id
    before_request: Callable[[], Awaitable[None]]  # awaited before each request

    def callback_new_connection(self) -> _SimHandler:
        return _SimHandler(self)  # type: ignore[arg-type]


class SimTcpServer(_SimHook, ModbusTcpServer):
    """pymodbus' TCP server with our connection handler."""


class SimSerialServer(_SimHook, ModbusSerialServer):
    """pymodbus' serial (RTU) server with our connection handler."""
