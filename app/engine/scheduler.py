"""Fixed-rate deadline scheduler for the engine control loop, and lateness statistics.

Deadlines lie on a grid ``t0 + k * period_s`` (``t0`` = the start of the first cycle), each
computed from the integer ``k`` so rounding never accumulates into drift. A cycle that
starts late but within one period of its deadline is simply late (the next deadline stays
on the grid, so the loop catches up). A cycle that starts more than one full period after
its deadline is an OVERRUN: it runs at once, is flagged, and the schedule RESYNCHRONISES -
the grid points already missed are skipped and the next deadline is the first grid point
after the late start. Bursting through the missed deadlines back-to-back instead would
feed the controller several cycles with dt near zero and hammer the devices.

``LatenessStats`` keeps the last ``window`` lateness samples in a numpy ring buffer
(O(1) per cycle) and computes p50/p99/max in milliseconds on demand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from app.engine._checks import finite, positive, whole
from app.engine.clock import Clock
from control.text import Msg

__all__ = ["CycleTiming", "LatenessStats", "LatenessSummary", "Scheduler"]


@dataclass(frozen=True, slots=True)
class CycleTiming:
    """Timing of one control cycle (all times in seconds on the clock's axis).

    ``index``: cycle number, 0, 1, 2, ... (consecutive even across an overrun).
    ``deadline_s``: the grid time this cycle was due. ``start_s``: when it started.
    ``lateness_s``: ``start_s - deadline_s`` (>= 0). ``dt_s``: ``start_s`` minus the previous
    cycle's ``start_s`` (the nominal period for cycle 0). ``overrun``: started more than one
    period after its deadline. ``skipped``: grid deadlines dropped by the resynchronisation
    that follows an overrun (0 otherwise).
    """

    index: int
    deadline_s: float
    start_s: float
    lateness_s: float
    dt_s: float
    overrun: bool
    skipped: int = 0


@dataclass(frozen=True, slots=True)
class LatenessSummary:
    """Lateness over the recent window, in milliseconds (``None`` before any cycle).

    ``overruns`` and ``cycles`` count everything since construction (or ``reset``);
    ``worst_ms`` is the largest lateness ever seen, ``max_ms`` the largest in the window.
    """

    p50_ms: float | None
    p99_ms: float | None
    max_ms: float | None
    worst_ms: float | None
    overruns: int
    cycles: int
    window_samples: int

    def as_dict(self) -> dict[str, float | int | None]:
        """Plain dict for telemetry and reports."""
        return {
            "p50_ms": self.p50_ms,
            "p99_ms": self.p99_ms,
            "max_ms": self.max_ms,
            "worst_ms": self.worst_ms,
            "overruns": self.overruns,
            "cycles": self.cycles,
            "window_samples": self.window_samples,
        }


class LatenessStats:
    """Bounded window of per-cycle lateness (default: the last 10 000 cycles).

    ``add`` is O(1) (one store into a preallocated array); ``summary`` sorts the window
    and is meant to be called about once per second, not every cycle.
    """

    def __init__(self, window: int = 10_000) -> None:
        self.window = whole("window", window, minimum=1)
        self._buf_s = np.zeros(self.window, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        """Forget all samples and counters."""
        self._next = 0
        self._filled = 0
        self.cycles = 0
        self.overruns = 0
        self._worst_s = -math.inf

    def add(self, lateness_s: float, overrun: bool = False) -> None:
        """Record one cycle's lateness in seconds (>= 0) and whether it overran."""
        lateness_s = finite("lateness_s", lateness_s)
        if lateness_s < 0.0:
            raise ValueError(Msg("lateness_s must be >= 0, got {lateness_s:g}",
                                 lateness_s=lateness_s))
        self._buf_s[self._next] = lateness_s
        self._next = (self._next + 1) % self.window
        self._filled = min(self._filled + 1, self.window)
        self.cycles += 1
        if overrun:
            self.overruns += 1
        if lateness_s > self._worst_s:
            self._worst_s = lateness_s

    def record(self, timing: CycleTiming) -> None:
        """Record a ``CycleTiming`` (its lateness and overrun flag)."""
        self.add(timing.lateness_s, timing.overrun)

    def summary(self) -> LatenessSummary:
        """p50/p99 (linear interpolation between order statistics) and max, in ms."""
        if self._filled == 0:
            return LatenessSummary(None, None, None, None, self.overruns, self.cycles, 0)
        window_s = self._buf_s[: self._filled]
        p50_s, p99_s = np.percentile(window_s, [50.0, 99.0])
        return LatenessSummary(
            p50_ms=float(p50_s) * 1e3,
            p99_ms=float(p99_s) * 1e3,
            max_ms=float(window_s.max()) * 1e3,
            worst_ms=self._worst_s * 1e3,
            overruns=self.overruns,
            cycles=self.cycles,
            window_samples=self._filled,
        )


class Scheduler:
    """Fixed-rate loop timing: call ``wait_next()`` at the top of every cycle.

    The first call returns immediately and fixes the grid origin at the current time;
    each later call sleeps on ``clock`` until the next deadline. Every timing is recorded
    in ``stats`` (a ``LatenessStats`` of ``stats_window`` cycles). Not thread-safe: one
    loop thread owns a scheduler.
    """

    def __init__(self, clock: Clock, period_s: float, stats_window: int = 10_000) -> None:
        if not callable(getattr(clock, "now_s", None)) or not callable(
            getattr(clock, "sleep_until", None)
        ):
            raise TypeError(Msg("clock must provide now_s() and sleep_until(t_s), got {clock!r}",
                                clock=clock))
        self.clock = clock
        self.period_s = positive("period_s", period_s)
        self.stats = LatenessStats(stats_window)
        self._origin_s: float | None = None
        self._slot = 0
        self._index = -1
        self._last_start_s = math.nan
        self.overruns = 0

    @property
    def next_deadline_s(self) -> float | None:
        """The deadline the next ``wait_next`` waits for (``None`` before the first cycle)."""
        if self._origin_s is None:
            return None
        return self._origin_s + (self._slot + 1) * self.period_s

    def wait_next(self) -> CycleTiming:
        """Sleep until the next deadline and return the timing of the cycle that starts."""
        clock, period_s = self.clock, self.period_s
        if self._origin_s is None:
            start_s = clock.now_s()
            self._origin_s = start_s
            self._index = 0
            self._last_start_s = start_s
            timing = CycleTiming(0, start_s, start_s, 0.0, period_s, False)
            self.stats.record(timing)
            return timing

        self._slot += 1
        deadline_s = self._origin_s + self._slot * period_s
        if clock.now_s() < deadline_s:
            clock.sleep_until(deadline_s)
        start_s = clock.now_s()
        lateness_s = max(0.0, start_s - deadline_s)
        overrun = lateness_s > period_s
        skipped = 0
        if overrun:
            self.overruns += 1
            # First grid slot strictly after the late start; everything between this
            # cycle's slot and that one is dropped.
            next_slot = math.floor((start_s - self._origin_s) / period_s) + 1
            skipped = max(0, next_slot - self._slot - 1)
            self._slot = next_slot - 1
        self._index += 1
        dt_s = start_s - self._last_start_s
        self._last_start_s = start_s
        timing = CycleTiming(self._index, deadline_s, start_s, lateness_s, dt_s, overrun,
                             skipped)
        self.stats.record(timing)
        return timing
