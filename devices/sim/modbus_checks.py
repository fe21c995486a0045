"""Request checks from the Modbus spec for the simulated server (pure Python, no pymodbus).

:mod:`devices.sim.modbus_server` answers a request that fails :func:`request_ok` with
exception 03 and closes a TCP connection whose stream fails :func:`mbap_ok`. The limits
are those of the Modbus Application Protocol v1.1b3 §6 (per function) and of the Modbus
Messaging on TCP/IP Implementation Guide v1.0b (MBAP header).
"""

from __future__ import annotations

#: §6 quantity limits per function code; outside 1..limit answers 03 ILLEGAL DATA VALUE.
MAX_QUANTITY = {1: 2000, 2: 2000, 3: 125, 4: 125, 15: 1968, 16: 123}
#: Bytes of request data (after the function code) each function needs at least.
MIN_DATA = {1: 4, 2: 4, 3: 4, 4: 4, 5: 4, 6: 4, 15: 5, 16: 5, 22: 6, 23: 9}


def request_ok(fc: int, data: bytes) -> bool:
    """Whether request ``data`` (the PDU after function code ``fc``) passes the §6
    checks that answer 03: the quantity, FC05's value (0x0000 or 0xFF00 only), and a
    byte count that matches both the quantity and the bytes that follow (FC15/16/23)."""
    def word(i: int) -> int:
        return int.from_bytes(data[i:i + 2], "big")
    if len(data) < MIN_DATA.get(fc, 0):
        return False
    if fc in MAX_QUANTITY and not 1 <= word(2) <= MAX_QUANTITY[fc]:
        return False
    if fc == 5:
        return word(2) in (0x0000, 0xFF00)
    if fc in (15, 16):
        count_bytes = (word(2) + 7) // 8 if fc == 15 else 2 * word(2)
        return data[4] == count_bytes and len(data) == 5 + count_bytes
    if fc == 23:  # read 1..125, write 1..121 registers
        return (1 <= word(2) <= 125 and 1 <= word(6) <= 121 and data[8] == 2 * word(6)
                and len(data) == 9 + data[8])
    return True


def mbap_ok(data: bytes) -> bool:
    """False when the start of a TCP stream cannot be an MBAP header: protocol id not 0,
    or a length outside 2..254 (unit id + a PDU of 1..253 bytes)."""
    if len(data) >= 4 and data[2:4] != b"\0\0":
        return False
    return len(data) < 6 or 2 <= int.from_bytes(data[4:6], "big") <= 254
