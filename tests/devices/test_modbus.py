"""ModbusLink against a real ModbusSimServer (TCP on 127.0.0.1, RTU over a pty), the
server's fault injection, and byte-exact RTU exchanges written from the Modbus spec."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import serial

from devices.errors import (
    DeviceConfigError,
    DeviceDisconnected,
    DeviceError,
    DeviceProtocolError,
    DeviceTimeout,
)
from devices.modbus import (
    ModbusLink,
    ModbusSettings,
    decode_float32,
    decode_uint32,
    encode_float32,
    encode_uint32,
)
from devices.sim.faults import ModbusFaults
from devices.sim.modbus_server import ModbusSimServer, SimDeviceSpec
from devices.sim.nullmodem import NullModem
from tests.devices.device_fixtures import *  # noqa: F403 (fixtures, leak check)
from tests.devices.device_fixtures import adu, crc16_modbus

FAST = {"timeout_s": 0.1, "retries": 0}


def test_crc_matches_spec_example() -> None:
    # The classic example frame 01 03 00 00 00 0A has CRC C5 CD on the wire.
    assert crc16_modbus(bytes.fromhex("01030000000A")) == bytes.fromhex("C5CD")


@pytest.fixture
def server() -> Iterator[ModbusSimServer]:
    faults = ModbusFaults(np.random.default_rng(7))
    spec = SimDeviceSpec(1, holding=((0, 100),), input=((0x1000, 8),))
    with ModbusSimServer([spec], faults=faults) as srv:
        yield srv


@pytest.fixture
def link(server: ModbusSimServer) -> Iterator[ModbusLink]:
    with ModbusLink(ModbusSettings(port=server.port, name="plc-test", **FAST)) as lk:
        yield lk


# --- settings and argument validation ------------------------------------------------

@pytest.mark.parametrize(("kwargs", "field"), [
    ({"transport": "udp"}, "transport"), ({"port": 0}, "port"), ({"port": 70000}, "port"),
    ({"baudrate": 1234}, "baudrate"), ({"parity": "X"}, "parity"),
    ({"timeout_s": 0.0}, "timeout_s"), ({"retries": 9}, "retries"),
    ({"transport": "rtu"}, "serial_port"), ({"bytesize": 6}, "bytesize"),
])
def test_settings_reject_bad_values_naming_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(DeviceConfigError, match=field):
        ModbusSettings(**kwargs)


def test_request_arguments_are_range_checked(link: ModbusLink) -> None:
    with pytest.raises(ValueError, match=r"count must be an integer in \[1, 125\]"):
        link.read_holding(0, 126)
    with pytest.raises(ValueError, match="values\\[1\\]"):
        link.write_registers(0, [1, 70000])
    with pytest.raises(ValueError, match="address"):
        link.read_holding(-1, 1)


def test_codecs_word_orders() -> None:
    assert encode_float32(1.5, "big") == [0x3FC0, 0x0000]
    assert encode_float32(1.5, "little") == [0x0000, 0x3FC0]
    assert decode_float32([0x0000, 0x3FC0], "little") == 1.5
    assert encode_uint32(0x12345678) == [0x5678, 0x1234]  # low word first by default
    assert decode_uint32([0x1234, 0x5678], "big") == 0x12345678
    with pytest.raises(ValueError, match="finite"):
        encode_float32(float("nan"))


# --- TCP round trips ------------------------------------------------------------------

def test_read_write_holding_and_input(server: ModbusSimServer, link: ModbusLink) -> None:
    server.set_registers(10, [1, 2, 65535])
    assert link.read_holding(10, 3) == [1, 2, 65535]
    link.write_register(20, 1234)
    link.write_registers(21, [5, 6, 7])
    assert server.get_registers(20, 4) == [1234, 5, 6, 7]
    server.set_registers(0x1000, [42, 43], input_registers=True)
    assert link.read_input(0x1000, 2) == [42, 43]


@pytest.mark.parametrize("order", ["big", "little"])
def test_float32_and_uint32_both_word_orders(server: ModbusSimServer, link: ModbusLink,
                                             order: str) -> None:
    link.write_float32(30, -12.25, word_order=order)
    expected = [0xC144, 0x0000] if order == "big" else [0x0000, 0xC144]
    assert server.get_registers(30, 2) == expected
    assert link.read_float32(30, word_order=order) == -12.25
    link.write_uint32(40, 0xDEADBEEF, word_order=order)
    words = [0xDEAD, 0xBEEF] if order == "big" else [0xBEEF, 0xDEAD]
    assert server.get_registers(40, 2) == words
    assert link.read_uint32(40, word_order=order) == 0xDEADBEEF


def test_exception_reply_names_register_and_device(link: ModbusLink) -> None:
    with pytest.raises(DeviceProtocolError) as info:
        link.read_holding(99, 2)  # 99..100 runs past the 0..99 block
    assert info.value.code == 2
    assert "register 99" in str(info.value) and "plc-test" in str(info.value)
    with pytest.raises(DeviceProtocolError, match="register 0 ") as info:
        link.read_input(0, 1)  # no input register at 0
    assert info.value.code == 2


def test_unknown_station_stays_silent(link: ModbusLink) -> None:
    with pytest.raises(DeviceTimeout):
        link.read_holding(0, 1, device_id=5)
    assert link.read_holding(0, 1) == [0]


# --- faults -----------------------------------------------------------------------------

def test_outage_times_out_then_recovers(server: ModbusSimServer, link: ModbusLink) -> None:
    server.set_registers(0, [77])
    server.faults.start_outage(0.25)
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match="no valid reply"):
        link.read_holding(0, 1)
    assert time.monotonic() - t0 < 0.2  # one 0.1 s try, no retries
    time.sleep(0.25)
    assert link.read_holding(0, 1) == [77]


def test_an_outage_is_a_cut_cable_writes_never_arrive(server: ModbusSimServer,
                                                     link: ModbusLink) -> None:
    """Both directions: a write sent during the outage (a safe write, say) is not
    executed; dropped replies (drop_probability) are the other fault, where it is."""
    server.set_registers(0, [5])
    server.faults.start_outage(0.3)
    with pytest.raises(DeviceTimeout):
        link.write_register(0, 99)
    assert server.faults.requests_lost > 0
    time.sleep(0.35)
    assert link.read_holding(0, 1) == [5]
    server.faults.set(drop_probability=1.0)
    with pytest.raises(DeviceTimeout):
        link.write_register(0, 42)
    server.faults.clear()
    assert link.read_holding(0, 1) == [42]  # the request arrived, only its reply was lost


def test_drop_all_then_clear(server: ModbusSimServer, link: ModbusLink) -> None:
    server.faults.set(drop_probability=1.0)
    for _ in range(3):
        with pytest.raises(DeviceTimeout):
            link.read_holding(0, 1)
    assert server.faults.dropped == 3
    server.faults.clear()
    assert link.read_holding(0, 1) == [0]


def test_late_reply_is_a_timeout_and_does_not_poison_the_next(server: ModbusSimServer,
                                                              link: ModbusLink) -> None:
    server.set_registers(0, [11, 22])
    server.faults.set(delay_s=0.15)
    with pytest.raises(DeviceTimeout):
        link.read_holding(0, 1)
    server.faults.clear()
    time.sleep(0.1)  # the late reply to the first request arrives meanwhile
    assert link.read_holding(1, 1) == [22]  # transaction id check discards the stale one
    server.faults.set(delay_s=0.03)
    assert link.read_holding(0, 2) == [11, 22]  # late but within the timeout


def test_corrupted_tcp_frames_give_errors_not_crashes(server: ModbusSimServer,
                                                      link: ModbusLink) -> None:
    server.set_registers(0, list(range(1000, 1008)))
    server.faults.set(corrupt_probability=1.0)
    outcomes = set()
    for _ in range(40):
        try:
            link.read_holding(0, 8)
            outcomes.add("value")  # TCP has no CRC: a flipped data bit reads as data
        except DeviceError as exc:
            outcomes.add(type(exc).__name__)
    assert server.faults.corrupted == 40
    assert outcomes & {"DeviceTimeout", "DeviceProtocolError"}
    server.faults.clear()
    assert link.read_holding(0, 8) == list(range(1000, 1008))


def test_fault_settings_are_validated() -> None:
    faults = ModbusFaults(np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"drop_probability must be in \[0, 1\]"):
        faults.set(drop_probability=1.5)
    with pytest.raises(ValueError, match="outage_s"):
        faults.start_outage(-1)


def test_faults_are_reproducible_from_the_seed() -> None:
    def run(seed: int) -> list[bytes | None]:
        f = ModbusFaults(np.random.default_rng(seed), drop_probability=0.3,
                         corrupt_probability=0.5)
        return [f.apply(b"\x01\x03\x02\x00\x01")[0] for _ in range(50)]
    assert run(3) == run(3)
    assert run(3) != run(4)


# --- connection loss -------------------------------------------------------------------

def test_server_stop_is_disconnected_then_recovers_on_same_port(
        server: ModbusSimServer, link: ModbusLink) -> None:
    """Stopped server → DeviceDisconnected (closed by peer, then connection refused);
    the next request after the restart reconnects on its own. Registers are kept."""
    server.set_registers(5, [555])
    assert link.read_holding(5, 1) == [555]
    port = server.port
    server.stop()
    with pytest.raises(DeviceDisconnected):
        link.read_holding(5, 1)
    with pytest.raises(DeviceDisconnected, match="cannot connect"):
        link.read_holding(5, 1)
    server.start()
    assert server.port == port
    assert link.read_holding(5, 1) == [555]


def test_failed_first_connect_then_server_appears() -> None:
    with socket.socket() as probe:  # a port nobody listens on (yet)
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    link = ModbusLink(ModbusSettings(port=port, **FAST))
    try:
        with pytest.raises(DeviceDisconnected, match="cannot connect"):
            link.connect()
        with ModbusSimServer([SimDeviceSpec(1)], port=port) as srv:
            srv.set_registers(0, [9])
            assert link.read_holding(0, 1) == [9]  # reconnect on demand
    finally:
        link.close()


def test_server_that_cannot_listen_reports_disconnected() -> None:
    srv = ModbusSimServer([SimDeviceSpec(1)], transport="rtu",
                          serial_port="/nonexistent/ttyUSB9", name="no-port")
    with pytest.raises(DeviceDisconnected, match="no-port: server did not start"):
        srv.start()
    assert not srv.running


# --- null-modem -------------------------------------------------------------------------

def test_nullmodem_relays_both_ways_and_survives_reopen(nullmodem: NullModem) -> None:
    with serial.Serial(nullmodem.port_a, timeout=0.5) as a:
        with serial.Serial(nullmodem.port_b, timeout=0.5) as b:
            a.write(b"\x01\x03\x00")
            assert b.read(3) == b"\x01\x03\x00"
            b.write(bytes(range(256)))  # raw: no echo, no line editing of 0x0A/0x0D/0x03
            assert a.read(256) == bytes(range(256))
        with serial.Serial(nullmodem.port_b, timeout=0.5) as b:
            a.write(b"again")
            assert b.read(5) == b"again"
    # The relay counts a chunk after its write returns, so the reader can be ahead of the
    # counters by one chunk: wait for them (bounded) instead of reading them at once.
    deadline = time.monotonic() + 2.0
    while (nullmodem.bytes_a_to_b, nullmodem.bytes_b_to_a) != (8, 256):
        assert time.monotonic() < deadline, (nullmodem.bytes_a_to_b, nullmodem.bytes_b_to_a)
        time.sleep(0.005)
    assert nullmodem.bytes_dropped == 0


# --- RTU on a pty: raw bytes from the spec against our server ---------------------------

@pytest.fixture
def rtu_server(nullmodem: NullModem) -> Iterator[ModbusSimServer]:
    spec = SimDeviceSpec(1, holding=((0, 16),))
    with ModbusSimServer([spec], transport="rtu", serial_port=nullmodem.port_a,
                         faults=ModbusFaults(np.random.default_rng(1))) as srv:
        yield srv


@pytest.fixture
def raw_port(nullmodem: NullModem) -> Iterator[serial.Serial]:
    with serial.Serial(nullmodem.port_b, 9600, timeout=0.2) as port:
        yield port


def test_rtu_read_holding_exact_bytes(rtu_server: ModbusSimServer,
                                      raw_port: serial.Serial) -> None:
    rtu_server.set_registers(0, [0x1234, 0xABCD])
    request = adu(0x01, 0x03, 0x00, 0x00, 0x00, 0x02)
    assert request == bytes.fromhex("010300000002C40B")
    raw_port.write(request)
    assert raw_port.read(9) == adu(0x01, 0x03, 0x04, 0x12, 0x34, 0xAB, 0xCD)


def test_rtu_write_single_register_is_echoed(rtu_server: ModbusSimServer,
                                             raw_port: serial.Serial) -> None:
    request = adu(0x01, 0x06, 0x00, 0x05, 0x03, 0xE8)
    raw_port.write(request)
    assert raw_port.read(8) == request  # FC 06 reply echoes the request
    assert rtu_server.get_registers(5, 1) == [1000]


def test_rtu_bad_crc_request_gets_no_reply(rtu_server: ModbusSimServer,
                                           raw_port: serial.Serial) -> None:
    bad = bytearray(adu(0x01, 0x03, 0x00, 0x00, 0x00, 0x02))
    bad[-1] ^= 0x01
    raw_port.write(bad)
    assert raw_port.read(9) == b""


def test_rtu_illegal_address_exception_bytes(rtu_server: ModbusSimServer,
                                             raw_port: serial.Serial) -> None:
    raw_port.write(adu(0x01, 0x03, 0x00, 0x20, 0x00, 0x01))  # 0x20 is outside 0..15
    assert raw_port.read(5) == adu(0x01, 0x83, 0x02)


def test_rtu_other_station_is_silent(rtu_server: ModbusSimServer,
                                     raw_port: serial.Serial) -> None:
    raw_port.write(adu(0x07, 0x03, 0x00, 0x00, 0x00, 0x01))
    assert raw_port.read(7) == b""


def test_rtu_link_and_corrupt_replies(rtu_server: ModbusSimServer,
                                      nullmodem: NullModem) -> None:
    rtu_server.set_registers(3, [321])
    settings = ModbusSettings(transport="rtu", serial_port=nullmodem.port_b, **FAST)
    with ModbusLink(settings) as link:
        assert link.read_holding(3, 1) == [321]
        rtu_server.faults.set(corrupt_probability=1.0)
        for _ in range(3):
            with pytest.raises(DeviceTimeout):  # CRC catches every single-bit flip
                link.read_holding(3, 1)
        rtu_server.faults.clear()
        assert link.read_holding(3, 1) == [321]


def test_rtu_server_stopped_is_timeout_then_recovers(rtu_server: ModbusSimServer,
                                                     nullmodem: NullModem) -> None:
    """On a serial line a vanished device is silence: DeviceTimeout, not Disconnected."""
    rtu_server.set_registers(0, [4242])
    settings = ModbusSettings(transport="rtu", serial_port=nullmodem.port_b, **FAST)
    with ModbusLink(settings) as link:
        rtu_server.stop()
        with pytest.raises(DeviceTimeout):
            link.read_holding(0, 1)
        rtu_server.start()
        assert link.read_holding(0, 1) == [4242]


# --- RTU on a pty: our client against a hand-written responder --------------------------

class CannedResponder:
    """Reads 8-byte requests on a pty and answers with canned bytes from ``reply``."""

    def __init__(self, path: str, reply: Callable[[bytes], bytes]) -> None:
        self.requests: list[bytes] = []
        self._reply = reply
        self._port = serial.Serial(path, 9600, timeout=0.02)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="canned-responder")
        self._thread.start()

    def _run(self) -> None:
        buf = b""
        while not self._stop.is_set():
            buf += self._port.read(64)
            if len(buf) >= 8:
                request, buf = buf[:8], buf[8:]
                self.requests.append(request)
                self._port.write(self._reply(request))

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self._port.close()


Responder = Callable[[Callable[[bytes], bytes]], tuple[ModbusLink, CannedResponder]]


@pytest.fixture
def responder(nullmodem: NullModem) -> Iterator[Responder]:
    """Factory: a canned responder on port B and our RTU link on port A."""
    opened: list[tuple[CannedResponder, ModbusLink]] = []

    def make(reply: Callable[[bytes], bytes]) -> tuple[ModbusLink, CannedResponder]:
        canned = CannedResponder(nullmodem.port_b, reply)
        link = ModbusLink(ModbusSettings(transport="rtu", serial_port=nullmodem.port_a,
                                         name="canned", **FAST))
        opened.append((canned, link))
        return link, canned

    yield make
    for canned, link in opened:
        link.close()
        canned.close()


def test_client_request_bytes_and_float_decoding(responder: Responder) -> None:
    link, canned = responder(lambda req: adu(0x01, 0x03, 0x04, 0x00, 0x00, 0x3F, 0xC0))
    assert link.read_float32(0x0A, word_order="little") == 1.5  # CDAB: low word first
    assert canned.requests == [adu(0x01, 0x03, 0x00, 0x0A, 0x00, 0x02)]


def test_client_bad_crc_reply_is_timeout(responder: Responder) -> None:
    def bad_crc(_req: bytes) -> bytes:
        frame = bytearray(adu(0x01, 0x03, 0x02, 0x00, 0x01))
        frame[-2] ^= 0xFF
        return bytes(frame)
    link, canned = responder(bad_crc)
    with pytest.raises(DeviceTimeout):
        link.read_holding(0, 1)
    assert len(canned.requests) == 1  # retries=0: one attempt only


def test_client_exception_reply_is_protocol_error(responder: Responder) -> None:
    link, _ = responder(lambda req: adu(0x01, 0x83, 0x02))
    with pytest.raises(DeviceProtocolError, match="register 256") as info:
        link.read_holding(0x100, 1)
    assert info.value.code == 2


def test_a_slow_device_trickles_its_reply(server: ModbusSimServer, link: ModbusLink) -> None:
    """slow_byte_s: each reply byte that much after the previous one. 11 bytes at 5 ms
    arrive within the link's 100 ms; at 20 ms per byte they do not."""
    server.set_registers(0, [321])
    server.faults.set(slow_byte_s=0.005)
    t0 = time.monotonic()
    assert link.read_holding(0, 1) == [321]
    assert time.monotonic() - t0 >= 0.04
    server.faults.set(slow_byte_s=0.02)
    with pytest.raises(DeviceTimeout):
        link.read_holding(0, 1)
    server.faults.clear()
    time.sleep(0.3)  # the trickle of the timed-out reply ends
    link.close()
    assert link.read_holding(0, 1) == [321]
