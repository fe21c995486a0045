"""Plausibility of one read of the granular rig's PLC registers (sensor sanity).

Modbus TCP has no checksum of its own: a corrupted reply, or a PLC that restarted and
zeroed its counters, gives register values that are numbers but not measurements (a
ground speed of 3e8 km/h, a shaft counter 2^32 pulses ahead). Each read is judged
against the last *accepted* one before any estimator or controller sees it; a rejected
read is not used at all (the estimators keep their baseline, so the next good read
covers both periods), and the caller flags the cycle and raises SENSOR_FAULT.

Rules (``elapsed`` is the PLC clock's advance since the accepted read, ``host`` the
engine clock's; limits in :class:`SanityLimits`):

* the PLC clock advances, by at most ``host`` + 5 % + ``clock_slack_s`` (0.2 s: the
  exchange latency and the PLC's scan put a read's clock up to that far from the
  engine's cycle start; a clock that jumps further is not a clock, one that went
  backwards is a restarted PLC: re-based below). A flipped low bit that stays inside
  the slack is accepted, and the next true read, now "backwards", is rejected until
  three consistent reads re-base it;
* shaft pulses: at most what ``max_shaft_rpm`` turns in ``elapsed`` (4 per revolution)
  + 1; wheel pulses likewise at ``max_ground_kmh`` on the roller (16 per revolution);
* a new shaft edge: its period at least the edge period at ``max_shaft_rpm`` times
  ``min_period_share`` (the magnets' spacing may make one gap shorter), and its
  time-stamp at most ``elapsed`` + 1 ms old and at most one scan (20 ms) ahead of the
  clock register (which holds the ms of its scan); no new edge: period and time-stamp
  unchanged;
* the applied DA voltage within [0, ``max_da_v``].

Re-basing: a counter that was reset (a PLC restart, a power cut of the counters) is
wrong against the old baseline forever. When ``rebase_after`` consecutive rejected reads
are plausible against *each other*, the newest becomes the baseline and the verdict says
so (the caller re-bases its estimators: the pulses across the reset are unknown).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from control import _validate as v
from control.rates import ROLLER_MAGNETS, SHAFT_MAGNETS
from control.text import Msg

_WRAP = 1 << 32
_STAMP_AHEAD_TICKS = 200  # 20 ms: one PLC scan


@dataclass(frozen=True)
class SanityLimits:
    """Physical limits of the bench (see the module docstring)."""

    max_shaft_rpm: float = 150.0  # 2.5 x the drive's 58 r/min at 5 V
    max_ground_kmh: float = 40.0
    roller_diameter_m: float = 0.2
    max_da_v: float = 10.5
    clock_slack_s: float = 0.2
    min_period_share: float = 0.5
    rebase_after: int = 3

    def __post_init__(self) -> None:
        v.in_range("max_shaft_rpm", self.max_shaft_rpm, 1.0, 10_000.0, "r/min")
        v.in_range("max_ground_kmh", self.max_ground_kmh, 1.0, 200.0, "km/h")
        v.in_range("roller_diameter_m", self.roller_diameter_m, 0.01, 2.0, "m")
        v.in_range("max_da_v", self.max_da_v, 0.1, 20.0, "V")
        v.in_range("clock_slack_s", self.clock_slack_s, 0.0, 60.0, "s")
        v.in_range("min_period_share", self.min_period_share, 0.01, 1.0)
        v.count("rebase_after", self.rebase_after, 1)


@dataclass(frozen=True)
class RawRead:
    """The registers one read gives (raw, as the PLC holds them)."""

    clock_ms: int
    shaft_count: int
    shaft_period_raw: int  # 0.1 ms, 0 = none yet
    shaft_edge_raw: int  # 0.1 ms ticks
    wheel_1: int
    wheel_2: int
    da_v: float


@dataclass(frozen=True)
class Verdict:
    """``ok``: use this read. ``reason``: why not (names the register and the limit).
    ``rebased``: the read was accepted as a new baseline after a counter reset."""

    ok: bool
    reason: str | None = None
    rebased: bool = False


class ReadingSanity:
    """Judges each read against the last accepted one (module docstring)."""

    def __init__(self, limits: SanityLimits | None = None) -> None:
        self.limits = limits or SanityLimits()
        self._base: RawRead | None = None
        self._base_host_s = 0.0
        self._pending: list[tuple[RawRead, float]] = []
        self.rejected = 0

    def reset(self) -> None:
        self._base, self._pending = None, []

    def check(self, r: RawRead, host_s: float) -> Verdict:
        """Judge ``r`` read at engine time ``host_s`` [s]."""
        if self._base is None:
            reason = self._static(r)
            if reason is None:
                self._accept(r, host_s)
                return Verdict(True)
            return self._reject(r, host_s, reason)
        reason = self._static(r) or self._against(self._base, self._base_host_s, r, host_s)
        if reason is None:
            self._accept(r, host_s)
            return Verdict(True)
        return self._reject(r, host_s, reason)

    # ------------------------------------------------------------------------------
    def _accept(self, r: RawRead, host_s: float) -> None:
        self._base, self._base_host_s, self._pending = r, host_s, []

    def _reject(self, r: RawRead, host_s: float, reason: str) -> Verdict:
        self.rejected += 1
        if self._static(r) is None and (not self._pending or self._against(
                self._pending[-1][0], self._pending[-1][1], r, host_s) is None):
            self._pending.append((r, host_s))
        else:
            self._pending = []
        if len(self._pending) >= self.limits.rebase_after:
            self._accept(r, host_s)
            return Verdict(True, Msg("{reason}; {reads} consistent reads since: counters "
                                     "re-based", reason=reason,
                                     reads=self.limits.rebase_after), rebased=True)
        return Verdict(False, reason)

    def _static(self, r: RawRead) -> str | None:
        lim = self.limits
        if not (math.isfinite(r.da_v) and -0.05 <= r.da_v <= lim.max_da_v):
            return Msg("DA applied {da_v!r} V outside [0, {max_da_v:g}] V", da_v=r.da_v,
                       max_da_v=lim.max_da_v)
        return None

    def _against(self, b: RawRead, b_host_s: float, r: RawRead, host_s: float) -> str | None:
        lim = self.limits
        d_clock = (r.clock_ms - b.clock_ms) % _WRAP
        host = max(0.0, host_s - b_host_s)
        max_clock_ms = (host * 1.05 + lim.clock_slack_s) * 1000.0
        if d_clock > max_clock_ms:
            return Msg("PLC clock advanced {clock_ms} ms in {host_ms:.0f} ms (a clock that "
                       "jumps, or went backwards)", clock_ms=d_clock, host_ms=host * 1000)
        elapsed = d_clock / 1000.0
        d_shaft = (r.shaft_count - b.shaft_count) % _WRAP
        max_shaft = lim.max_shaft_rpm / 60.0 * SHAFT_MAGNETS * elapsed + 1
        if d_shaft > max_shaft:
            return Msg("shaft counter +{pulses} pulses in {elapsed_s:.2f} s (at most "
                       "{max_pulses:.0f} at {max_rpm:g} r/min)", pulses=d_shaft,
                       elapsed_s=elapsed, max_pulses=max_shaft, max_rpm=lim.max_shaft_rpm)
        per_pulse_m = math.pi * lim.roller_diameter_m / ROLLER_MAGNETS
        max_wheel = lim.max_ground_kmh / 3.6 * elapsed / per_pulse_m + 1
        for wheel, new, old in ((1, r.wheel_1, b.wheel_1), (2, r.wheel_2, b.wheel_2)):
            d = (new - old) % _WRAP
            if d > max_wheel:
                return Msg("wheel {wheel} counter +{pulses} pulses in {elapsed_s:.2f} s (at "
                           "most {max_pulses:.0f} at {max_kmh:g} km/h)", wheel=wheel,
                           pulses=d, elapsed_s=elapsed, max_pulses=max_wheel,
                           max_kmh=lim.max_ground_kmh)
        if d_shaft == 0:
            if (r.shaft_period_raw, r.shaft_edge_raw) != (b.shaft_period_raw,
                                                         b.shaft_edge_raw):
                return Msg("shaft edge registers changed without a pulse")
            return None
        min_period = 60.0 / (SHAFT_MAGNETS * lim.max_shaft_rpm) * lim.min_period_share
        if r.shaft_period_raw != 0 and r.shaft_period_raw / 1e4 < min_period:
            return Msg("shaft edge period {period_ms:.1f} ms below {min_ms:.0f} ms "
                       "({max_rpm:g} r/min)", period_ms=r.shaft_period_raw / 10,
                       min_ms=min_period * 1000, max_rpm=lim.max_shaft_rpm)
        age = (r.clock_ms * 10 - r.shaft_edge_raw) % _WRAP
        if age >= _WRAP // 2:
            # A stamp up to a scan *after* the clock register: the clock is rounded to
            # the ms of its scan, the stamp taken in the edge's interrupt.
            age -= _WRAP
        if not -_STAMP_AHEAD_TICKS <= age <= d_clock * 10 + 10:
            return Msg("shaft edge time-stamp {age_ms:.1f} ms old, outside [-20, {clock_ms}] "
                       "ms (the time since the last read)", age_ms=age / 10, clock_ms=d_clock)
        return None
