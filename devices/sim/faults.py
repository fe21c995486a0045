"""Fault injection for the simulated Modbus devices (pure Python, no pymodbus).

:class:`devices.sim.modbus_server.ModbusSimServer` passes every reply frame it is about to send
through :meth:`ModbusFaults.apply`; tests and the bench simulator tune the faults live
from another thread. Reproducible: all randomness comes from one seeded numpy Generator.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from control.text import Msg

#: Numeric faults: (lowest, highest, unit). ``wheel_1_slip`` is the fraction of the true
#: travel the wheel-1 roller sees (1 = no slip).
FAULT_RANGES: dict[str, tuple[float, float, str]] = {
    "drop_probability": (0.0, 1.0, ""),
    "corrupt_probability": (0.0, 1.0, ""),
    "delay_s": (0.0, 10.0, " s"),
    "slow_byte_s": (0.0, 0.1, " s"),
    "outage_s": (0.0, 3600.0, " s"),
    "wheel_1_slip": (0.0, 1.0, ""),
}
#: On/off faults (true or false).
FLAG_FAULTS = ("wheel_1_stuck", "wheel_2_stuck", "shaft_stuck", "hopper_empty",
               "scale_unstable", "scale_no_reply")
#: ``scale_error_reply``: the scale's error code answered to every command, or null
#: (the scale simulator checks the code against its protocol).
TEXT_FAULTS = ("scale_error_reply",)


def fault_number(name: str, value: Any) -> float:
    """Numeric fault ``name`` as a float; ``ValueError`` naming it and its range."""
    lo, hi, unit = FAULT_RANGES[name]
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not (math.isfinite(value) and lo <= value <= hi):
        if unit.strip():
            raise ValueError(Msg("{name} must be in [{lo:g}, {hi:g}] {unit}, got {value!r}",
                                 name=name, lo=lo, hi=hi, unit=unit.strip(), value=value))
        raise ValueError(Msg("{name} must be in [{lo:g}, {hi:g}], got {value!r}",
                             name=name, lo=lo, hi=hi, value=value))
    return float(value)


def check_faults(faults: Mapping[str, Any]) -> dict[str, Any]:
    """Every fault of a ``sim_faults`` request checked (names, types, ranges) before any
    is applied; ``ValueError`` naming the first bad one and what it allows."""
    known = (*FAULT_RANGES, *FLAG_FAULTS, *TEXT_FAULTS)
    out: dict[str, Any] = {}
    for name, value in faults.items():
        if name in FAULT_RANGES:
            out[name] = fault_number(name, value)
        elif name in FLAG_FAULTS:
            if not isinstance(value, bool):
                raise ValueError(Msg("{name} must be true or false, got {value!r}",
                                     name=name, value=value))
            out[name] = value
        elif name in TEXT_FAULTS:
            if value is not None and not (isinstance(value, str) and value.isalpha()
                                          and len(value) == 2):
                raise ValueError(Msg("{name} must be a scale error code such as 'ES', or null, "
                                     "got {value!r}",
                                     name=name, value=value))
            out[name] = value
        else:
            raise ValueError(Msg("unknown fault {name!r}; known: {known}",
                                 name=name, known=', '.join(known)))
    return out


class ModbusFaults:
    """Fault injection for :class:`ModbusSimServer`'s replies (thread-safe, live-tunable).

    An outage (:meth:`start_outage`) is a pulled cable: requests are lost too (a write
    sent during it never reaches the device -- the safe write included) and nothing is
    answered. Per reply, in this order: during an outage nothing is sent; with
    ``drop_probability`` the reply is swallowed; with ``corrupt_probability`` one random
    bit of one random byte is flipped (RTU: bad CRC, the client drops it; TCP has no CRC,
    so it may decode as a wrong value or a malformed frame); every reply that is sent
    goes out ``delay_s`` late, and with ``slow_byte_s`` each of its bytes that much after
    the previous one (a slow device: the reply trickles in). Randomness only from ``rng`` (default seeded 0). Counters:
    ``replies`` (every reply the server produced), ``dropped``, ``corrupted``, ``delayed``,
    ``requests_lost`` (request bytes that never reached the device).
    """

    def __init__(self, rng: np.random.Generator | None = None, *, drop_probability: float = 0.0,
                 delay_s: float = 0.0, corrupt_probability: float = 0.0) -> None:
        self._lock = threading.Lock()
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._drop = self._corrupt = self._delay = 0.0
        self.slow_byte_s = 0.0
        self._outage_until = 0.0
        self.replies = self.dropped = self.corrupted = self.delayed = 0
        self.requests_lost = 0
        self.set(drop_probability=drop_probability, delay_s=delay_s,
                 corrupt_probability=corrupt_probability)

    def set(self, *, drop_probability: float | None = None, delay_s: float | None = None,
            corrupt_probability: float | None = None,
            slow_byte_s: float | None = None) -> None:
        """Change any of the settings; the others keep their values."""
        with self._lock:
            if slow_byte_s is not None:
                self.slow_byte_s = fault_number("slow_byte_s", slow_byte_s)
            if drop_probability is not None:
                self._drop = fault_number("drop_probability", drop_probability)
            if delay_s is not None:
                self._delay = fault_number("delay_s", delay_s)
            if corrupt_probability is not None:
                self._corrupt = fault_number("corrupt_probability", corrupt_probability)

    def start_outage(self, outage_s: float) -> None:
        """The link is cut both ways for ``outage_s`` seconds (0–3600) from now."""
        duration = fault_number("outage_s", outage_s)
        with self._lock:
            self._outage_until = time.monotonic() + duration

    def clear(self) -> None:
        """Back to a perfect device (counters are kept)."""
        with self._lock:
            self._drop = self._corrupt = self._delay = self.slow_byte_s = 0.0
            self._outage_until = 0.0

    @property
    def outage_active(self) -> bool:
        return time.monotonic() < self._outage_until

    def request_lost(self, data: bytes) -> bool:
        """True when incoming request bytes are lost (an outage cuts both directions)."""
        with self._lock:
            if time.monotonic() < self._outage_until:
                self.requests_lost += len(data)
                return True
            return False

    def apply(self, frame: bytes) -> tuple[bytes | None, float]:
        """(frame to send or None to stay silent, delay in s) for one outgoing reply."""
        with self._lock:
            self.replies += 1
            if time.monotonic() < self._outage_until or (
                    self._drop > 0 and self._rng.random() < self._drop):
                self.dropped += 1
                return None, 0.0
            if frame and self._corrupt > 0 and self._rng.random() < self._corrupt:
                buf = bytearray(frame)
                buf[int(self._rng.integers(len(buf)))] ^= 1 << int(self._rng.integers(8))
                frame = bytes(buf)
                self.corrupted += 1
            if self._delay > 0:
                self.delayed += 1
            return frame, self._delay
