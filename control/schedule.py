"""Gain schedule (G §3.4): segments of the target voltage (or speed) -> PID gains.

The granular paper splits the 1.5-5 V range into four segments, each tuned at its own
reference speed, and switches the gain set by *target*. A table is validated when
built: segments sorted, each ``low < high``, contiguous (no gap, no overlap). Every
segment is half-open ``[low, high)`` except the last, which is closed ``[low, high]``,
so a lookup anywhere in the covered range finds exactly one segment and a target
outside it is an error naming the range (never the nearest segment by silence).

Paper Table 2 (``PAPER_TABLE2``) is kept as printed, read as per-second gains (the
paper tuned in continuous-time Simulink). DOMAIN §4: at Ts = 100 ms with the 0-5 V
clamp these gains do not settle; they are a reference, not the recommended schedule.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from control import _validate as v
from control.pid import PIDGains
from control.text import Msg

KEYS = {"voltage_v": "V", "speed_rpm": "r/min"}


@dataclass(frozen=True)
class GainSegment:
    """One row: the target range ``[low, high)`` in the schedule's key unit, the gains,
    the reference target it was tuned at [r/min] and, for the Hall-predictive controller
    (:mod:`control.hall_control`), the edge ``correction`` gain kappa in (0, 1] (None: a
    plain PID schedule, run on the edge-period speed)."""

    low: float
    high: float
    gains: PIDGains
    reference_rpm: float | None = None
    correction: float | None = None

    def __post_init__(self) -> None:
        v.finite("low", self.low)
        v.finite("high", self.high)
        if self.low >= self.high:
            raise ValueError(Msg("segment low must be < high, got [{low:g}, {high:g}]",
                                 low=self.low, high=self.high))
        if self.reference_rpm is not None:
            v.non_negative("reference_rpm", self.reference_rpm)
        if self.correction is not None:
            v.in_range("correction", self.correction, 0.01, 1.0)


class GainSchedule:
    """A validated, contiguous table of :class:`GainSegment` keyed by ``key``."""

    def __init__(self, segments: Iterable[GainSegment], key: str = "voltage_v") -> None:
        if key not in KEYS:
            raise ValueError(Msg("key must be one of {choices}, got {key!r}",
                                 choices=sorted(KEYS), key=key))
        segs = sorted(segments, key=lambda s: s.low)
        if not segs:
            raise ValueError(Msg("segments must contain at least one segment"))
        for a, b in zip(segs, segs[1:], strict=False):
            if b.low < a.high:
                raise ValueError(
                    Msg("segments overlap: [{low:g}, {high:g}) and [{low2:g}, {high2:g})",
                        low=a.low, high=a.high, low2=b.low, high2=b.high))
            if b.low > a.high:
                raise ValueError(
                    Msg("segments leave a gap between {high:g} and {low:g} {unit}",
                        high=a.high, low=b.low, unit=KEYS[key]))
        self.key = key
        self.segments: tuple[GainSegment, ...] = tuple(segs)

    @property
    def low(self) -> float:
        return self.segments[0].low

    @property
    def high(self) -> float:
        return self.segments[-1].high

    def index_for(self, target: float) -> int:
        """Index of the segment holding ``target`` (in the key's unit)."""
        x = v.finite("target", target)
        unit = KEYS[self.key]
        if not self.low <= x <= self.high:
            raise ValueError(
                Msg("target must be within the schedule's range [{low:g}, {high:g}] {unit}, "
                    "got {x:g} {unit}",
                    low=self.low, high=self.high, unit=unit, x=x))
        for i, s in enumerate(self.segments):
            if s.low <= x < s.high:
                return i
        return len(self.segments) - 1  # x == high: the closed top edge

    def gains_for(self, target: float) -> PIDGains:
        """Gains of the segment holding ``target``."""
        return self.segments[self.index_for(target)].gains

    def to_dict(self) -> dict[str, Any]:
        """A TOML/JSON-friendly mapping (the ``tune --out`` schedule format)."""
        return {
            "key": self.key,
            "segments": [
                {"low": s.low, "high": s.high, **s.gains.as_dict(),
                 **({} if s.reference_rpm is None else {"reference_rpm": s.reference_rpm}),
                 **({} if s.correction is None else {"correction": s.correction})}
                for s in self.segments
            ],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> GainSchedule:
        """Inverse of :meth:`to_dict`; unknown keys are errors, not ignored."""
        allowed = {"key", "segments"}
        extra = set(data) - allowed
        if extra:
            raise ValueError(Msg("unknown schedule key(s) {extra}; allowed {allowed}",
                                 extra=sorted(extra), allowed=sorted(allowed)))
        rows = data.get("segments")
        if not isinstance(rows, list) or not rows:
            raise ValueError(Msg("segments must be a non-empty list of tables"))
        row_keys = {"low", "high", "kp", "ki_per_s", "kd_s", "reference_rpm", "correction"}
        segs = []
        for i, row in enumerate(rows):
            if not isinstance(row, Mapping):
                raise ValueError(Msg("segments[{i}] must be a table", i=i))
            bad = set(row) - row_keys
            if bad:
                raise ValueError(Msg("segments[{i}] has unknown key(s) {bad}; allowed "
                                     "{row_keys}",
                                     i=i, bad=sorted(bad), row_keys=sorted(row_keys)))
            missing = {"low", "high", "kp"} - set(row)
            if missing:
                raise ValueError(Msg("segments[{i}] is missing {missing}",
                                     i=i, missing=sorted(missing)))
            gains = PIDGains(row["kp"], row.get("ki_per_s", 0.0), row.get("kd_s", 0.0))
            segs.append(GainSegment(row["low"], row["high"], gains, row.get("reference_rpm"),
                                    row.get("correction")))
        return cls(segs, key=data.get("key", "voltage_v"))

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, GainSchedule) and self.key == other.key
                and self.segments == other.segments)

    @property
    def predictive(self) -> bool:
        """True when every segment carries a correction gain (a Hall-predictive schedule)."""
        return all(s.correction is not None for s in self.segments)

    def __repr__(self) -> str:
        return f"GainSchedule(key={self.key!r}, segments={list(self.segments)!r})"


#: G Table 2 as printed: voltage segments, gains read as per-second, paper's references.
PAPER_TABLE2 = GainSchedule(
    [
        GainSegment(4.0, 5.0, PIDGains(2.00, 0.98, 0.32), reference_rpm=50.0),
        GainSegment(3.0, 4.0, PIDGains(2.00, 0.94, 0.23), reference_rpm=35.0),
        GainSegment(2.0, 3.0, PIDGains(1.40, 0.97, 0.12), reference_rpm=19.0),
        GainSegment(1.5, 2.0, PIDGains(2.00, 0.93, 0.10), reference_rpm=3.0),
    ],
    key="voltage_v",
)

#: Reference speeds the tuner uses (segment midpoints, DOMAIN/issue): 50, 35, 19, 6.5.
SEGMENT_REFERENCE_RPM = (50.0, 35.0, 19.0, 6.5)
