"""The simulated Modbus devices' server: :class:`ModbusSimServer`, a pymodbus server (TCP
on 127.0.0.1 or RTU on a serial path) on the ``pymodbus.simulator`` datastore, in a
background thread with its own event loop, with thread-safe register access and
:class:`ModbusFaults` injection. The simulated FX3U, flowmeter and VFD sit behind it.
It answers as the Modbus spec says where pymodbus alone does not (exception replies,
unit ids 0 and 255, recovery from garbage): see :mod:`devices.sim.modbus_handler`.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable, Coroutine, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

from pymodbus.framer import FramerType
from pymodbus.simulator import DataType, SimData, SimDevice

from control.text import Msg, text_of
from devices.errors import DeviceConfigError, DeviceDisconnected
from devices.modbus import _int_in
from devices.sim.faults import ModbusFaults
from devices.sim.modbus_handler import SimSerialServer, SimTcpServer, SpecDecoder

_R = TypeVar("_R")


class _Stoppable(Protocol):
    """A typed view of the servers' ``shutdown()`` (pymodbus leaves it unannotated)."""

    async def shutdown(self) -> None: ...


@dataclass(frozen=True)
class SimDeviceSpec:
    """Registers one simulated device serves: (start, count) ranges, all starting at 0.
    Addresses outside the ranges answer exception 02 (illegal data address)."""

    device_id: int
    holding: tuple[tuple[int, int], ...] = ((0, 100),)
    input: tuple[tuple[int, int], ...] = ()

    def __post_init__(self) -> None:
        try:
            _int_in("device_id", self.device_id, 1, 247)
            for kind, ranges in (("holding", self.holding), ("input", self.input)):
                end = -1
                for start, count in sorted(ranges):
                    _int_in(f"{kind} start", start, end + 1, 65535)
                    _int_in(f"{kind} count", count, 1, 65535 - start)
                    end = start + count - 1
        except ValueError as exc:
            where = f"sim device {self.device_id}"  # a name, not a message
            raise DeviceConfigError(where, text_of(exc)) from None

    def build(self) -> SimDevice:
        def block(ranges: tuple[tuple[int, int], ...]) -> list[SimData]:
            if not ranges:  # pymodbus needs one entry per block; INVALID answers 02
                return [SimData(0, datatype=DataType.INVALID)]
            return [SimData(a, count=n, values=0, datatype=DataType.REGISTERS) for a, n in ranges]
        bits = [SimData(0, values=[False] * 16, datatype=DataType.BITS)]
        return SimDevice(id=self.device_id, simdata=(bits, list(bits), block(self.holding),
                                                     block(self.input)))


class ModbusSimServer:
    """A Modbus server in its own thread and event loop, for tests and the simulator.

    TCP listens on ``host`` (127.0.0.1) and ``port`` (0 = a free port, see :attr:`port`;
    a restart reuses it); RTU serves ``serial_port`` (a pty path). Register values
    survive :meth:`stop`/:meth:`start`, as a PLC's latched D registers do. On TCP, unit
    id 255 reaches the first of ``devices``; unit id 0 is a broadcast on both.
    """

    def __init__(self, devices: Sequence[SimDeviceSpec], *, transport: str = "tcp",
                 host: str = "127.0.0.1", port: int = 0, serial_port: str = "",
                 baudrate: int = 9600, faults: ModbusFaults | None = None,
                 name: str = "modbus-sim") -> None:
        self.name = name
        if not devices or len({d.device_id for d in devices}) != len(devices):
            raise DeviceConfigError(name, Msg("devices must be non-empty with unique device_id"))
        if transport not in ("tcp", "rtu") or (transport == "rtu" and not serial_port):
            raise DeviceConfigError(name, Msg("transport must be 'tcp' or 'rtu' (with serial_port)"))
        if transport == "tcp":
            _int_in("port", port, 0, 65535)
        self.devices = tuple(devices)
        self.transport, self.host, self.serial_port, self.baudrate = (
            transport, host, serial_port, baudrate)
        self.faults = faults if faults is not None else ModbusFaults()
        #: Time [s, on ``request_clock``] of the last request each station received (its
        #: own comms watchdog, e.g. a VFD's time-out detection, watches it). The
        #: simulated bench sets its own clock, so a stepped bench times in bench seconds.
        self.last_request_s: dict[int, float] = {}
        self.request_clock: Callable[[], float] = time.monotonic
        #: Called on a worker thread before each request is served (``None``: nothing).
        #: The ticking simulated bench advances its physics to the request's arrival, so
        #: a write takes effect and a read sees the state at that moment, not at the
        #: ticker's last scan (20 ms of real time: 0.4 s of bench time at 20x).
        self.before_request: Callable[[], None] | None = None
        self._port = port
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: SimTcpServer | SimSerialServer | None = None
        self._stop_event: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._snapshot: list[tuple[int, int, int, list[int]]] = []

    async def _before_request(self) -> None:
        hook = self.before_request
        if hook is not None:  # off the loop: the hook reads registers through it
            await asyncio.get_running_loop().run_in_executor(None, hook)

    def _request_seen(self, device_id: int) -> None:
        self.last_request_s[device_id] = self.request_clock()

    @property
    def port(self) -> int:
        """The TCP port actually listened on (known after :meth:`start`)."""
        return self._port

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self, timeout_s: float = 5.0) -> None:
        """Start serving; returns once the server listens (DeviceDisconnected if it cannot)."""
        if self.running:
            return
        self._ready.clear()
        self._error = None
        self._thread = threading.Thread(target=self._thread_main, name=f"{self.name}-loop",
                                        daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s) or self._error is not None:
            self.stop()
            raise DeviceDisconnected(self.name, Msg("server did not start: {error!r}",
                                                    error=self._error))

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop serving, close every connection and join the thread (idempotent)."""
        thread, loop, event = self._thread, self._loop, self._stop_event
        if thread is None:
            return
        if loop is not None and event is not None and thread.is_alive():
            try:
                loop.call_soon_threadsafe(event.set)
            except RuntimeError:  # loop already closed: the thread is finishing anyway
                pass
        thread.join(timeout_s)
        if thread.is_alive():
            raise RuntimeError(Msg("{name}: server thread did not stop in {timeout_s} s",
                                   name=self.name, timeout_s=timeout_s))
        self._thread = None

    def __enter__(self) -> ModbusSimServer:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    def _thread_main(self) -> None:
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)  # pymodbus and gather() look the loop up
        self._loop = loop
        try:
            loop.run_until_complete(self._serve())
        except BaseException as exc:  # reported to start(); the thread must end cleanly
            self._error = exc
        finally:
            pending = asyncio.all_tasks(loop)
            for task in pending:
                task.cancel()
            loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            loop.run_until_complete(asyncio.sleep(0.01))  # close callbacks of cancelled tasks
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()
            asyncio.set_event_loop(None)
            self._loop = None
            self._ready.set()

    async def _serve(self) -> None:
        self._stop_event = asyncio.Event()
        sim = [d.build() for d in self.devices]
        server: SimTcpServer | SimSerialServer
        if self.transport == "tcp":
            server = SimTcpServer(sim, address=(self.host, self._port))
        else:
            server = SimSerialServer(sim, port=self.serial_port, framer=FramerType.RTU,
                                      baudrate=self.baudrate)
        server.decoder = SpecDecoder()  # read by each connection's framer
        server.faults = self.faults
        server.request_seen = self._request_seen
        server.before_request = self._before_request
        server.device_ids = frozenset(d.device_id for d in self.devices)
        server.own_id = self.devices[0].device_id if self.transport == "tcp" else None
        try:
            await server.serve_forever(background=True)
            self._server = server
            if self.transport == "tcp":
                self._port = server.transport.sockets[0].getsockname()[1]  # type: ignore[attr-defined]
            for device_id, fc, address, values in self._snapshot:
                await server.async_setValues(device_id, fc, address, values)
            self._ready.set()
            await self._stop_event.wait()
            self._snapshot = [
                (d.device_id, fc, a, list(await server.async_getValues(d.device_id, fc, a, n)))
                for d in self.devices for fc, ranges in ((3, d.holding), (4, d.input))
                for a, n in ranges]
        finally:
            self._server = None
            await self._quiesce(server)
            stoppable: _Stoppable = server
            await stoppable.shutdown()
            await asyncio.sleep(0.01)  # let the transports run their close callbacks

    @staticmethod
    async def _quiesce(server: SimTcpServer | SimSerialServer) -> None:
        # Why: asyncio (3.11) leaks the socket of a connection whose accept is still in
        # flight when the listener closes. Stop accepting first, let in-flight accepts
        # and requests finish, and only then close the listener and its connections.
        listener = server.transport
        if isinstance(listener, asyncio.Server):  # what create_server returned (TCP)
            for sock in listener.sockets:
                asyncio.get_running_loop().remove_reader(sock.fileno())
        others = asyncio.all_tasks() - {asyncio.current_task()}
        if others:
            await asyncio.wait(others, timeout=0.5)

    def _run(self, coro_fn: Callable[[SimTcpServer | SimSerialServer],
                                     Coroutine[Any, Any, _R]]) -> _R:
        loop, server = self._loop, self._server
        if loop is None or server is None or not self.running:
            raise RuntimeError(Msg("{name}: server is not running", name=self.name))
        return asyncio.run_coroutine_threadsafe(coro_fn(server), loop).result(5.0)

    def get_registers(self, address: int, count: int = 1, device_id: int = 1, *,
                      input_registers: bool = False) -> list[int]:
        """Holding (or input) registers as the device holds them (thread-safe)."""
        fc = 4 if input_registers else 3
        _int_in("address", address, 0, 65535)
        _int_in("count", count, 1, 65536 - address)
        try:
            return list(self._run(lambda s: s.async_getValues(device_id, fc, address, count)))
        except (TypeError, KeyError):
            raise ValueError(Msg("registers {address}..{last} are not served by device "
                                 "{device_id}",
                                 address=address, last=address + count - 1, device_id=device_id)) from None

    def set_registers(self, address: int, values: Sequence[int], device_id: int = 1, *,
                      input_registers: bool = False) -> None:
        """Overwrite holding (or input) registers: the simulated device's own update,
        bypassing the fault injection (thread-safe)."""
        fc = 4 if input_registers else 3
        vals = [_int_in("value", v, 0, 0xFFFF) for v in values]
        _int_in("address", address, 0, 65535)
        _int_in("len(values)", len(vals), 1, 65536 - address)
        try:
            self._run(lambda s: s.async_setValues(device_id, fc, address, vals))
        except (TypeError, KeyError):
            raise ValueError(Msg("registers {address}..{last} are not served by device "
                                 "{device_id}",
                                 address=address, last=address + len(vals) - 1,
                                 device_id=device_id)) from None
