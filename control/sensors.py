"""The measurement chain of the granular rig: raw PLC counters -> speeds (DOMAIN §3).

One home for the sensor formulas the engine, the simulator checks and the tuners' kernel
share: :func:`count_delta` (free-running 32-bit counters and clocks wrap), the shaft
estimate from the Hall edge period (G5) and the ground speed from the two press rollers
(G1). Pure: the caller passes every reading and the PLC clock.

Shaft speed: 4 pulses per revolution make counting inside a 100 ms cycle useless
(15/t r/min per pulse). The PLC times the edges; the estimate is the speed from the
last edge-to-edge period, *bounded by the time since the last edge*: when no pulse has
arrived for longer than the last period the shaft is slowing, so the speed cannot be
more than one quarter revolution per elapsed time, ``60 / (4 * elapsed)``. After
``stall_s`` without an edge the shaft counts as stopped (0 r/min). Time comes from the
PLC clock register, so a late Modbus read does not distort it.

Ground speed (G1): counts of the two press-roller sensors over a sliding window
(default 1 s, by the PLC clock) give V1 and V2; the larger is used (a slipping or
blocked roller reads low). Counters are free-running 32-bit: differences are modular.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from control.rates import ROLLER_MAGNETS, SHAFT_MAGNETS
from control.text import Msg

WHEEL_MAGNETS = ROLLER_MAGNETS


def count_delta(new: int, old: int, bits: int = 32) -> int:
    """Pulses (or ms) between two readings of a free-running counter, modulo 2**bits."""
    mod = 1 << bits
    for name, value in (("new", new), ("old", old)):
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < mod:
            raise ValueError(Msg("{name} must be an integer in [0, {hi}], got {value!r}",
                                 name=name, hi=mod - 1, value=value))
    return (new - old) % mod


class ShaftSpeedEstimator:
    """Shaft speed [r/min] from the edge period and the time since the last edge."""

    def __init__(self, stall_s: float = 6.0, magnets: int = SHAFT_MAGNETS) -> None:
        self.stall_s = stall_s
        self.magnets = magnets
        self._count: int | None = None
        self._edge_clock_ms: int | None = None  # PLC clock at the read that saw a new edge
        self.total_pulses = 0  # unwrapped, since the estimator started
        self.speed_rpm = 0.0
        self.seconds_since_edge: float | None = None

    def rebase(self) -> None:
        """The counter was reset: the next read is the new baseline (the pulse total
        carries on; the pulses across the reset are unknown)."""
        self._count = None

    def update(self, count: int, period_s: float | None, plc_clock_ms: int) -> float:
        """Feed one read; returns the speed estimate [r/min]."""
        if self._count is None or self._edge_clock_ms is None:  # (both set together)
            self._count = count
            self._edge_clock_ms = plc_clock_ms
            self.speed_rpm = 0.0
            return 0.0
        new = count_delta(count, self._count)
        self._count = count
        if new:
            self.total_pulses += new
            self._edge_clock_ms = plc_clock_ms
        elapsed = count_delta(plc_clock_ms, self._edge_clock_ms) / 1000.0
        self.seconds_since_edge = elapsed
        if period_s is None or period_s <= 0 or self.total_pulses == 0:
            self.speed_rpm = 0.0
        elif elapsed > self.stall_s:
            self.speed_rpm = 0.0
        else:
            from_period = 60.0 / (self.magnets * period_s)
            bound = math.inf if elapsed <= period_s else 60.0 / (self.magnets * elapsed)
            self.speed_rpm = min(from_period, bound)
        return self.speed_rpm


@dataclass(frozen=True)
class GroundSpeed:
    """Both sensors' speeds [km/h] over the window and the one used (the larger)."""

    speed_1_kmh: float
    speed_2_kmh: float

    @property
    def speed_kmh(self) -> float:
        return max(self.speed_1_kmh, self.speed_2_kmh)

    def disagreement_pct(self) -> float:
        """|V1 - V2| relative to the larger [%] (0 when both stand still)."""
        hi = self.speed_kmh
        return 0.0 if hi <= 0 else abs(self.speed_1_kmh - self.speed_2_kmh) / hi * 100.0


class GroundSpeedEstimator:
    """G1 over a sliding window of ``window_s`` of PLC clock."""

    def __init__(self, roller_diameter_m: float, window_s: float = 1.0,
                 magnets: int = WHEEL_MAGNETS) -> None:
        self.roller_diameter_m = roller_diameter_m
        self.window_s = window_s
        self.magnets = magnets
        self._samples: deque[tuple[int, int, int]] = deque()
        self._total = [0, 0]
        self._last: tuple[int, int] | None = None
        self.current = GroundSpeed(0.0, 0.0)

    def rebase(self) -> None:
        """The counters (or the clock) were reset: start the window again."""
        self._last = None
        self._samples.clear()

    def update(self, count_1: int, count_2: int, plc_clock_ms: int) -> GroundSpeed:
        if self._last is not None:
            self._total[0] += count_delta(count_1, self._last[0])
            self._total[1] += count_delta(count_2, self._last[1])
        self._last = (count_1, count_2)
        self._samples.append((plc_clock_ms, self._total[0], self._total[1]))
        # Keep one sample at or before the window start so the window is full.
        while (len(self._samples) > 2 and
               count_delta(plc_clock_ms, self._samples[1][0]) >= self.window_s * 1000):
            self._samples.popleft()
        t0, a0, b0 = self._samples[0]
        span_s = count_delta(plc_clock_ms, t0) / 1000.0
        if span_s <= 0:
            return self.current
        per_pulse_m = math.pi * self.roller_diameter_m / self.magnets
        v1 = 3.6 * (self._total[0] - a0) * per_pulse_m / span_s
        v2 = 3.6 * (self._total[1] - b0) * per_pulse_m / span_s
        self.current = GroundSpeed(v1, v2)
        return self.current
