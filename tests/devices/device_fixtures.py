"""Fixtures shared by the Modbus device tests: leak checks, a null-modem, quiet pymodbus;
and the RTU frame helpers (:func:`adu`, :func:`crc16_modbus`) written from the spec.

Not a conftest on purpose: a test module opts in with
``from tests.devices.device_fixtures import *``, so the autouse leak check applies to
those modules only. Every such test runs real protocol code against a real server
(127.0.0.1 or a pty); the check fails a test that leaves a thread or a file descriptor
(socket, pty, serial port) behind.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Iterator

import pytest

from devices.sim.nullmodem import NullModem

__all__ = ["no_leaks", "nullmodem", "quiet_pymodbus"]


def _open_fds() -> set[int]:
    return {int(fd) for fd in os.listdir("/proc/self/fd")}


def _describe(fds: set[int]) -> list[str]:
    names = []
    for fd in sorted(fds):
        try:
            names.append(f"{fd} -> {os.readlink(f'/proc/self/fd/{fd}')}")
        except OSError:
            names.append(f"{fd} (closed meanwhile)")
    return names


def crc16_modbus(frame: bytes) -> bytes:
    """CRC-16/MODBUS (poly 0xA001 reflected, init 0xFFFF), low byte first on the wire —
    written from the spec, independent of pymodbus' table implementation."""
    crc = 0xFFFF
    for byte in frame:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return bytes([crc & 0xFF, crc >> 8])


def adu(*pdu: int) -> bytes:
    """An RTU frame: ``pdu`` (unit id, function code, data) followed by its CRC."""
    body = bytes(pdu)
    return body + crc16_modbus(body)


@pytest.fixture(autouse=True)
def no_leaks() -> Iterator[None]:
    """Threads and descriptors after the test (and its fixtures) equal those before."""
    threads_before = set(threading.enumerate())
    fds_before = _open_fds()
    yield
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        extra_threads = set(threading.enumerate()) - threads_before
        extra_fds = _open_fds() - fds_before
        if not extra_threads and not extra_fds:
            return
        time.sleep(0.02)
    assert not extra_threads, f"threads left running: {extra_threads}"
    assert not extra_fds, f"descriptors left open: {_describe(extra_fds)}"


@pytest.fixture(autouse=True)
def quiet_pymodbus() -> Iterator[None]:
    """pymodbus logs every timeout at ERROR with frame dumps; the tests provoke many."""
    logger = logging.getLogger("pymodbus")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    yield
    logger.setLevel(level)


@pytest.fixture
def nullmodem() -> Iterator[NullModem]:
    """A started virtual null-modem cable (port_a <-> port_b)."""
    with NullModem() as nm:
        yield nm
