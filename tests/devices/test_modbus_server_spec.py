"""The simulated server answers as the Modbus spec says, byte for byte: hand-written MBAP
frames over raw sockets on 127.0.0.1 and RTU frames with CRC on a pty. Every expected
reply is written from the Modbus Application Protocol v1.1b3 (§6 request limits, §7
exception replies: function ``FC | 0x80``, 01 unknown function, 02 address outside the
map, 03 quantity or value outside the spec), not from what pymodbus produces."""

from __future__ import annotations

import socket
import struct
import time
from collections.abc import Iterator

import numpy as np
import pytest
import serial

from devices.sim import modbus_handler
from devices.sim.faults import ModbusFaults
from devices.sim.modbus_checks import mbap_ok, request_ok
from devices.sim.modbus_server import ModbusSimServer, SimDeviceSpec
from devices.sim.nullmodem import NullModem
from devices.sim.physics import GranularBench
from devices.sim.plc import SimulatedPlc
from tests.devices.device_fixtures import *  # noqa: F403 (fixtures, leak check)
from tests.devices.device_fixtures import adu

WAIT_S = 3.0  # upper bound for an awaited reply or close; never slept


def mbap(tid: int, unit: int, *pdu: int) -> bytes:
    """A Modbus TCP ADU: transaction id, protocol 0, length (unit + PDU), unit, PDU."""
    return struct.pack(">HHHB", tid, 0, len(pdu) + 1, unit) + bytes(pdu)


def recv_exact(sock: socket.socket, n: int) -> bytes:
    """``n`` bytes from ``sock``, or fewer if the peer closes first."""
    sock.settimeout(WAIT_S)
    data = b""
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            break
        data += chunk
    return data


def closed_by_peer(sock: socket.socket) -> bool:
    """True once the server closed ``sock`` (EOF or reset) with nothing sent before."""
    sock.settimeout(WAIT_S)
    try:
        return sock.recv(1) == b""
    except ConnectionResetError:
        return True


@pytest.fixture
def server() -> Iterator[ModbusSimServer]:
    with ModbusSimServer([SimDeviceSpec(1, holding=((0, 100),), input=((0, 10),))]) as srv:
        yield srv


@pytest.fixture
def connect(server: ModbusSimServer) -> Iterator:
    opened: list[socket.socket] = []

    def make() -> socket.socket:
        sock = socket.create_connection(("127.0.0.1", server.port), timeout=WAIT_S)
        opened.append(sock)
        return sock

    yield make
    for sock in opened:
        sock.close()


FC15_1969 = (0x0F, 0x00, 0x00, 0x07, 0xB1, 0xF7) + (0x00,) * 0xF7
FC15_8 = (0x0F, 0x00, 0x00, 0x00, 0x08, 0x02, 0xFF, 0x00)  # 8 coils need 1 byte, not 2

EXCEPTIONS = [  # (request PDU, exact exception PDU)
    ((0x03, 0x00, 0x00, 0x00, 0x00), (0x83, 0x03)),  # FC03 quantity 0
    ((0x03, 0x00, 0x00, 0x00, 0x7E), (0x83, 0x03)),  # FC03 quantity 126 > 125
    ((0x04, 0x00, 0x00, 0x00, 0x7E), (0x84, 0x03)),  # FC04 quantity 126
    ((0x03, 0x00, 0x00), (0x83, 0x03)),  # FC03 cut short: no quantity
    ((0x55,), (0xD5, 0x01)),  # unknown function code
    ((0x55, 0x00, 0x00, 0x00, 0x01), (0xD5, 0x01)),
    ((0x03, 0x00, 0xC8, 0x00, 0x01), (0x83, 0x02)),  # register 200 not in 0..99
    ((0x03, 0x00, 0x63, 0x00, 0x02), (0x83, 0x02)),  # 99..100 runs past the map
    ((0x06, 0x00, 0xC8, 0x00, 0x01), (0x86, 0x02)),
    ((0x10, 0x00, 0x00, 0x00, 0x7C, 0x02, 0x00, 0x01), (0x90, 0x03)),  # FC16 quantity 124
    ((0x10, 0x00, 0x00, 0x00, 0x02, 0x02, 0x00, 0x01), (0x90, 0x03)),  # byte count != 2N
    ((0x10, 0x00, 0x00, 0x00, 0x00, 0x00), (0x90, 0x03)),  # FC16 quantity 0
    ((0x05, 0x00, 0x00, 0x12, 0x34), (0x85, 0x03)),  # FC05 value not 0x0000 / 0xFF00
    ((0x01, 0x00, 0x00, 0x07, 0xD1), (0x81, 0x03)),  # FC01 quantity 2001 > 2000
    (FC15_1969, (0x8F, 0x03)),  # FC15 quantity 1969 > 1968
    (FC15_8, (0x8F, 0x03)),
]


@pytest.mark.parametrize(("pdu", "reply"), EXCEPTIONS)
def test_tcp_exception_reply_bytes(connect, pdu: tuple[int, ...], reply: tuple[int, ...]) -> None:
    sock = connect()
    sock.sendall(mbap(0x1234, 1, *pdu))
    expected = mbap(0x1234, 1, *reply)
    assert expected[4:6] == b"\x00\x03"  # unit + function + code
    assert recv_exact(sock, 9) == expected


def test_tcp_valid_requests_exact_bytes(server: ModbusSimServer, connect) -> None:
    server.set_registers(10, [0x1234, 0xABCD])
    sock = connect()
    sock.sendall(mbap(7, 1, 0x03, 0x00, 0x0A, 0x00, 0x02))
    assert recv_exact(sock, 13) == mbap(7, 1, 0x03, 0x04, 0x12, 0x34, 0xAB, 0xCD)
    sock.sendall(mbap(8, 1, 0x05, 0x00, 0x03, 0xFF, 0x00))  # FC05 echoes the request
    assert recv_exact(sock, 12) == mbap(8, 1, 0x05, 0x00, 0x03, 0xFF, 0x00)
    sock.sendall(mbap(9, 1, 0x01, 0x00, 0x00, 0x00, 0x08))  # coil 3 of 0..7 is on
    assert recv_exact(sock, 10) == mbap(9, 1, 0x01, 0x01, 0x08)


def test_tcp_pipelined_requests_are_answered_in_order(server: ModbusSimServer,
                                                      connect) -> None:
    server.set_registers(0, [11, 22])
    sock = connect()
    sock.sendall(mbap(1, 1, 0x03, 0x00, 0x00, 0x00, 0x01)
                 + mbap(2, 1, 0x03, 0x00, 0x01, 0x00, 0x01))
    assert recv_exact(sock, 22) == (mbap(1, 1, 0x03, 0x02, 0x00, 11)
                                    + mbap(2, 1, 0x03, 0x02, 0x00, 22))


@pytest.mark.parametrize("write", [
    (0x06, 0x00, 0x05, 0x03, 0xE8),  # FC06 register 5 = 1000
    (0x10, 0x00, 0x05, 0x00, 0x01, 0x02, 0x03, 0xE8),  # FC16 the same
])
def test_tcp_broadcast_is_executed_and_not_answered(server: ModbusSimServer, connect,
                                                    write: tuple[int, ...]) -> None:
    sock = connect()
    # Unit 0 write, a read for an absent unit, then our read: the first reply that
    # arrives must be the last one's, with the broadcast value in it.
    sock.sendall(mbap(1, 0, *write) + mbap(2, 7, 0x03, 0x00, 0x05, 0x00, 0x01)
                 + mbap(3, 1, 0x03, 0x00, 0x05, 0x00, 0x01))
    assert recv_exact(sock, 11) == mbap(3, 1, 0x03, 0x02, 0x03, 0xE8)
    assert server.get_registers(5) == [1000]


def test_tcp_unit_255_is_the_configured_device(server: ModbusSimServer, connect) -> None:
    server.set_registers(4, [0x0102])
    sock = connect()
    sock.sendall(mbap(5, 0xFF, 0x03, 0x00, 0x04, 0x00, 0x01))
    assert recv_exact(sock, 11) == mbap(5, 0xFF, 0x03, 0x02, 0x01, 0x02)
    sock.sendall(mbap(6, 0xFF, 0x06, 0x00, 0x04, 0x00, 0x09))
    assert recv_exact(sock, 12) == mbap(6, 0xFF, 0x06, 0x00, 0x04, 0x00, 0x09)
    assert server.get_registers(4) == [9]
    sock.sendall(mbap(7, 0xFF, 0x03, 0x00, 0x00, 0x00, 0x00))
    assert recv_exact(sock, 9) == mbap(7, 0xFF, 0x83, 0x03)


@pytest.mark.parametrize("garbage", [
    b"\xde\xad\xbe\xef" * 5,  # protocol id 0xBEEF
    bytes.fromhex("0001000000ff0103"),  # length 255: more than an ADU holds
    bytes.fromhex("000100000001ff"),  # length 1: no function code
])
def test_tcp_garbage_closes_that_connection_only(connect, garbage: bytes) -> None:
    bystander, victim = connect(), connect()
    t0 = time.monotonic()
    victim.sendall(garbage)
    assert closed_by_peer(victim)
    assert time.monotonic() - t0 < modbus_handler._TCP_PARTIAL_S  # at once, not timed out
    bystander.sendall(mbap(1, 1, 0x03, 0x00, 0x00, 0x00, 0x01))
    assert recv_exact(bystander, 11) == mbap(1, 1, 0x03, 0x02, 0x00, 0x00)
    fresh = connect()
    fresh.sendall(mbap(2, 1, 0x03, 0x00, 0x00, 0x00, 0x01))
    assert recv_exact(fresh, 11) == mbap(2, 1, 0x03, 0x02, 0x00, 0x00)


def test_tcp_request_split_around_a_reply_is_answered(connect) -> None:
    """The next request's first bytes arrive with the previous request; the reply goes
    out before the rest arrives (pymodbus' send used to drop those first bytes)."""
    sock = connect()
    second = mbap(2, 1, 0x03, 0x00, 0x01, 0x00, 0x01)
    sock.sendall(mbap(1, 1, 0x03, 0x00, 0x00, 0x00, 0x01) + second[:5])
    assert recv_exact(sock, 11) == mbap(1, 1, 0x03, 0x02, 0x00, 0x00)
    sock.sendall(second[5:])
    assert recv_exact(sock, 11) == mbap(2, 1, 0x03, 0x02, 0x00, 0x00)


def test_tcp_frame_left_incomplete_closes_the_connection(connect) -> None:
    """A plausible header announcing more than arrives would swallow the next requests;
    after ``_TCP_PARTIAL_S`` of silence the server closes instead of waiting forever."""
    sock = connect()
    t0 = time.monotonic()
    sock.sendall(bytes.fromhex("0001000000fe0103") + mbap(2, 1, 0x03, 0x00, 0x00, 0x00, 0x01))
    assert closed_by_peer(sock)
    assert time.monotonic() - t0 >= modbus_handler._TCP_PARTIAL_S - 0.05


def test_tcp_framed_junk_is_answered_and_the_connection_goes_on(connect) -> None:
    sock = connect()
    sock.sendall(mbap(1, 1, 0xFF, 0xFF, 0xFF))  # a well-framed PDU of junk
    assert recv_exact(sock, 9) == mbap(1, 1, 0xFF, 0x01)
    sock.sendall(mbap(2, 1, 0x03, 0x00, 0x00, 0x00, 0x01))
    assert recv_exact(sock, 11) == mbap(2, 1, 0x03, 0x02, 0x00, 0x00)


def test_simulated_plc_answers_by_the_spec() -> None:
    plc = SimulatedPlc(GranularBench()).start()
    try:
        with socket.create_connection(("127.0.0.1", plc.port), timeout=WAIT_S) as sock:
            for tid, (pdu, reply) in enumerate(EXCEPTIONS[:2] + EXCEPTIONS[4:5], start=1):
                sock.sendall(mbap(tid, 1, *pdu))
                assert recv_exact(sock, 9) == mbap(tid, 1, *reply)
            sock.sendall(mbap(9, 0xFF, 0x03, 0x1F, 0x40, 0x00, 0x01))  # D8000: not mapped
            assert recv_exact(sock, 9) == mbap(9, 0xFF, 0x83, 0x02)
    finally:
        plc.stop()


def test_spec_limits_at_their_edges() -> None:
    assert request_ok(3, bytes.fromhex("0000007d")) and not request_ok(3, bytes.fromhex("0000007e"))
    assert request_ok(16, bytes.fromhex("0000007bf6") + bytes(246))  # 123 registers
    assert request_ok(15, bytes.fromhex("000007b0f6") + bytes(246))  # 1968 coils
    assert request_ok(23, bytes.fromhex("0000007d00000079f2") + bytes(242))  # read 125, write 121
    assert not request_ok(23, bytes.fromhex("0000007d0000007af4") + bytes(244))  # write 122
    assert request_ok(5, bytes.fromhex("0000ff00")) and request_ok(5, bytes.fromhex("00000000"))
    assert mbap_ok(b"\x00\x01") and mbap_ok(mbap(1, 1, 3, 0, 0, 0, 1))
    assert mbap_ok(bytes.fromhex("0001000000fe"))  # 254: the longest ADU
    assert not mbap_ok(bytes.fromhex("00010001")) and not mbap_ok(bytes.fromhex("000100000100"))


# --- RTU on a pty -----------------------------------------------------------------------

@pytest.fixture
def rtu_server(nullmodem: NullModem) -> Iterator[ModbusSimServer]:
    specs = [SimDeviceSpec(1, holding=((0, 16),)), SimDeviceSpec(2, holding=((0, 16),))]
    with ModbusSimServer(specs, transport="rtu", serial_port=nullmodem.port_a,
                         faults=ModbusFaults(np.random.default_rng(1))) as srv:
        yield srv


@pytest.fixture
def raw_port(nullmodem: NullModem) -> Iterator[serial.Serial]:
    with serial.Serial(nullmodem.port_b, 9600, timeout=0.2) as port:
        yield port


@pytest.mark.parametrize(("request_adu", "reply"), [
    (adu(0x01, 0x03, 0x00, 0x00, 0x00, 0x00), adu(0x01, 0x83, 0x03)),
    (adu(0x01, 0x03, 0x00, 0x00, 0x00, 0x7E), adu(0x01, 0x83, 0x03)),
    (adu(0x01, 0x55), adu(0x01, 0xD5, 0x01)),
    (adu(0x01, 0x55, 0x00, 0x00, 0x00, 0x01), adu(0x01, 0xD5, 0x01)),
    (adu(0x02, 0x03, 0x00, 0x10, 0x00, 0x01), adu(0x02, 0x83, 0x02)),
    (adu(0x01, 0x10, 0x00, 0x00, 0x00, 0x7C, 0x02, 0x00, 0x01), adu(0x01, 0x90, 0x03)),
])
def test_rtu_exception_reply_bytes(rtu_server: ModbusSimServer, raw_port: serial.Serial,
                                   request_adu: bytes, reply: bytes) -> None:
    raw_port.write(request_adu)
    assert raw_port.read(len(reply)) == reply


def test_rtu_broadcast_reaches_every_station_without_reply(rtu_server: ModbusSimServer,
                                                          raw_port: serial.Serial) -> None:
    raw_port.write(adu(0x00, 0x06, 0x00, 0x05, 0x03, 0xE8))
    deadline = time.monotonic() + WAIT_S
    while [rtu_server.get_registers(5, 1, d)[0] for d in (1, 2)] != [1000, 1000]:
        assert time.monotonic() < deadline, "broadcast write not executed"
        time.sleep(0.01)
    raw_port.write(adu(0x02, 0x03, 0x00, 0x05, 0x00, 0x01))
    assert raw_port.read(7) == adu(0x02, 0x03, 0x02, 0x03, 0xE8)  # not a broadcast echo


def test_rtu_unit_255_is_reserved_and_silent(rtu_server: ModbusSimServer,
                                             raw_port: serial.Serial) -> None:
    raw_port.write(adu(0xFF, 0x03, 0x00, 0x00, 0x00, 0x01))
    assert raw_port.read(7) == b""


@pytest.mark.parametrize("garbage", [b"\xde\xad\xbe\xef" * 5, b"\x11\x03\x22"])
def test_rtu_garbage_then_a_request_is_answered(rtu_server: ModbusSimServer,
                                                raw_port: serial.Serial,
                                                garbage: bytes) -> None:
    # ``11 03 22`` starts like an FC03 frame: pymodbus kept it and it swallowed the
    # next request. The read's timeout is the line's silence that ends the noise.
    raw_port.write(garbage)
    assert raw_port.read(7) == b""
    rtu_server.set_registers(3, [0x4242])
    raw_port.write(adu(0x01, 0x03, 0x00, 0x03, 0x00, 0x01))
    assert raw_port.read(7) == adu(0x01, 0x03, 0x02, 0x42, 0x42)
