"""Fault injection for the simulated Modbus devices (pure Python, no pymodbus).

:class:`devices.modbus.ModbusSimServer` passes every reply frame it is about to send
through :meth:`ModbusFaults.apply`; tests and the bench simulator tune the faults live
from another thread. Reproducible: all randomness comes from one seeded numpy Generator.
"""

from __future__ import annotations

import threading
import time

import numpy as np


class ModbusFaults:
    """Fault injection for :class:`ModbusSimServer`'s replies (thread-safe, live-tunable).

    Per reply, in this order: during an outage nothing is sent; with
    ``drop_probability`` the reply is swallowed; with ``corrupt_probability`` one random
    bit of one random byte is flipped (RTU: bad CRC, the client drops it; TCP has no CRC,
    so it may decode as a wrong value or a malformed frame); every reply that is sent
    goes out ``delay_s`` late. Randomness only from ``rng`` (default seeded 0). Counters:
    ``replies`` (every reply the server produced), ``dropped``, ``corrupted``, ``delayed``.
    """

    def __init__(self, rng: np.random.Generator | None = None, *, drop_probability: float = 0.0,
                 delay_s: float = 0.0, corrupt_probability: float = 0.0) -> None:
        self._lock = threading.Lock()
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._drop = self._corrupt = self._delay = 0.0
        self._outage_until = 0.0
        self.replies = self.dropped = self.corrupted = self.delayed = 0
        self.set(drop_probability=drop_probability, delay_s=delay_s,
                 corrupt_probability=corrupt_probability)

    @staticmethod
    def _check(name: str, value: float, hi: float, unit: str = "") -> float:
        if not isinstance(value, int | float) or not 0.0 <= value <= hi:
            raise ValueError(f"{name} must be in [0, {hi:g}]{unit}, got {value!r}")
        return float(value)

    def set(self, *, drop_probability: float | None = None, delay_s: float | None = None,
            corrupt_probability: float | None = None) -> None:
        """Change any of the settings; the others keep their values."""
        with self._lock:
            if drop_probability is not None:
                self._drop = self._check("drop_probability", drop_probability, 1.0)
            if delay_s is not None:
                self._delay = self._check("delay_s", delay_s, 10.0, " s")
            if corrupt_probability is not None:
                self._corrupt = self._check("corrupt_probability", corrupt_probability, 1.0)

    def start_outage(self, outage_s: float) -> None:
        """No replies at all for ``outage_s`` seconds (0–3600) from now."""
        duration = self._check("outage_s", outage_s, 3600.0, " s")
        with self._lock:
            self._outage_until = time.monotonic() + duration

    def clear(self) -> None:
        """Back to a perfect device (counters are kept)."""
        with self._lock:
            self._drop = self._corrupt = self._delay = 0.0
            self._outage_until = 0.0

    @property
    def outage_active(self) -> bool:
        return time.monotonic() < self._outage_until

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
