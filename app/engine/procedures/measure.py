"""Shaft-speed measurement helpers fed once per cycle: settle detection and windows.

Two ways to get a speed from the shaft's Hall sensor (4 magnets, DOMAIN §3):

* **edge period** (``ctx.shaft_speed_rpm``): exact per edge (the FX3U times edges to
  0.1 ms) but only refreshed when an edge arrives; a sample is *fresh* on a cycle where
  ``shaft_pulses_total`` increased. The mean speed over ``k`` fresh edges is their
  harmonic mean ``k / sum(1/n_i)``, i.e. ``15 k / (sum of the k periods)``.
* **pulse count** over a window (G5 ``n = 15 m / t``): resolves ``15 / t`` r/min, so
  0.25 r/min over a 60 s catch but 1.5 r/min over 10 s.

Settling (decision): steady when every edge-period sample of the last
``max(window_s, min_edges * period)`` seconds is within ±``band_pct`` of their mean and at
least ``min_edges`` fresh edges fell in that window -- at low speed (one edge per 5 s at
3 r/min) a fixed 3 s window would hold one stale value and look steady.
"""

from __future__ import annotations

from collections import deque

from control.rates import SHAFT_MAGNETS

__all__ = ["SettleDetector", "PulseWindow"]

#: Seconds per pulse at 1 r/min: 60 s / 4 magnets.
_S_PER_PULSE_AT_1_RPM = 60.0 / SHAFT_MAGNETS


class SettleDetector:
    """Decides when the edge-period speed is steady (see the module doc).

    ``band_pct`` [%] half-width of the band, ``window_s`` [s] minimum window,
    ``min_edges`` fresh edges the window must contain.
    """

    def __init__(self, band_pct: float, window_s: float, min_edges: int = 2) -> None:
        self.band = band_pct / 100.0
        self.window_s = window_s
        self.min_edges = min_edges
        self._samples: deque[tuple[float, float | None, int]] = deque()
        self.mean_rpm: float | None = None

    def reset(self) -> None:
        self._samples.clear()
        self.mean_rpm = None

    def update(self, now_s: float, speed_rpm: float | None, pulses: int) -> bool:
        """Add this cycle's sample; True if steady now (``mean_rpm`` then holds the mean)."""
        s = self._samples
        s.append((now_s, speed_rpm, pulses))
        if speed_rpm is None or speed_rpm <= 0.0:
            self.mean_rpm = None
            return False
        window = max(self.window_s, self.min_edges * _S_PER_PULSE_AT_1_RPM / speed_rpm)
        start = now_s - window
        while len(s) > 1 and s[1][0] <= start:
            s.popleft()  # keep exactly one sample at or before the window start
        if s[0][0] > start + 1e-9 or pulses - s[0][2] < self.min_edges:
            return False
        speeds = [x[1] for x in s if x[1] is not None]
        if len(speeds) < len(s):  # a sample without a speed in the window
            return False
        lo, hi = min(speeds), max(speeds)
        mean = sum(speeds) / len(speeds)
        self.mean_rpm = mean
        return hi <= mean * (1.0 + self.band) and lo >= mean * (1.0 - self.band)


class PulseWindow:
    """Pulses and fresh edge-period samples since :meth:`start`.

    ``count_speed_rpm`` is G5 over the window (``15 m / t``); ``edge_speed_rpm`` the
    harmonic mean of the fresh edge-period speeds (``None`` without fresh edges).
    """

    def __init__(self, now_s: float, pulses: int) -> None:
        self.t0_s, self.p0 = now_s, pulses
        self.t_s, self.pulses = now_s, pulses
        self._inv_sum = 0.0
        self.edges = 0

    def update(self, now_s: float, speed_rpm: float | None, pulses: int) -> bool:
        """Add this cycle; True if an edge arrived since the previous cycle."""
        fresh = pulses > self.pulses
        if fresh and speed_rpm is not None and speed_rpm > 0.0:
            self._inv_sum += 1.0 / speed_rpm
            self.edges += 1
        self.t_s, self.pulses = now_s, pulses
        return fresh

    @property
    def elapsed_s(self) -> float:
        return self.t_s - self.t0_s

    @property
    def count(self) -> int:
        return self.pulses - self.p0

    @property
    def count_speed_rpm(self) -> float:
        t = self.elapsed_s
        return _S_PER_PULSE_AT_1_RPM * self.count / t if t > 0.0 else 0.0

    @property
    def edge_speed_rpm(self) -> float | None:
        return self.edges / self._inv_sum if self.edges else None
