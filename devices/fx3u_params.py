"""The FX3U's value conversions: DA raw counts <-> volts (:class:`DaScaling`) and the
PID instruction's parameter words (:class:`Fx3uPidParams`, :func:`to_fx3u_pid`,
:func:`from_fx3u_pid`). Re-exported by :mod:`devices.fx3u`, the driver that writes them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from control.pid import Fx3uPid, PIDGains, from_fx3u, to_fx3u
from control.text import Msg
from devices.errors import DeviceConfigError

#: The device name of the DA scaling's errors.
_DA_NAME = "da scaling"


@dataclass(frozen=True)
class DaScaling:
    """DA raw counts ↔ volts, linear: ``raw_min``..``raw_max`` ↔ ``voltage_min_v``..``_max_v``.

    Default 0–2000 counts = 0–5 V (a 0–10 V channel at 0–4000 counts, used up to 5 V).
    """

    raw_min: int = 0
    raw_max: int = 2000
    voltage_min_v: float = 0.0
    voltage_max_v: float = 5.0

    def __post_init__(self) -> None:
        if not (isinstance(self.raw_min, int) and isinstance(self.raw_max, int)
                and 0 <= self.raw_min < self.raw_max <= 32767):
            raise DeviceConfigError(_DA_NAME, Msg(
                "raw_min/raw_max must be integers with 0 <= raw_min < raw_max <= 32767, got "
                "{raw_min!r}, {raw_max!r}", raw_min=self.raw_min, raw_max=self.raw_max))
        if not (math.isfinite(self.voltage_min_v) and math.isfinite(self.voltage_max_v)
                and 0.0 <= self.voltage_min_v < self.voltage_max_v <= 10.0):
            raise DeviceConfigError(_DA_NAME, Msg(
                "voltage_min_v/voltage_max_v must satisfy 0 <= min < max <= 10 V, got "
                "{voltage_min_v!r}, {voltage_max_v!r}", voltage_min_v=self.voltage_min_v,
                voltage_max_v=self.voltage_max_v))

    @property
    def counts_per_volt(self) -> float:
        return (self.raw_max - self.raw_min) / (self.voltage_max_v - self.voltage_min_v)

    def to_raw(self, voltage_v: float) -> int:
        """Nearest raw count; ValueError outside the range (never clipped silently)."""
        lo, hi = self.voltage_min_v, self.voltage_max_v
        if isinstance(voltage_v, bool) or not isinstance(voltage_v, int | float) or not (
                lo <= voltage_v <= hi):
            raise ValueError(Msg("voltage_v must be within [{lo:g}, {hi:g}] V, got "
                                 "{voltage_v!r}",
                                 lo=lo, hi=hi, voltage_v=voltage_v))
        return self.raw_min + round((voltage_v - lo) * self.counts_per_volt)

    def to_voltage_v(self, raw: int) -> float:
        """Volts for a raw count (no range check: reports what the PLC holds)."""
        return self.voltage_min_v + (raw - self.raw_min) / self.counts_per_volt


#: Per-second gains (error r/min, output V); the one definition lives in control.pid.
PidGains = PIDGains


_PID_LIMITS = {"sample_time_ms": (1, 32767), "kp_percent": (1, 32767), "ti_100ms": (0, 32767),
               "td_10ms": (0, 32767), "input_filter_percent": (0, 99),
               "derivative_gain_percent": (0, 100), "output_lower_raw": (-32768, 32767),
               "output_upper_raw": (-32768, 32767)}


@dataclass(frozen=True)
class Fx3uPidParams:
    """The FX3U PID instruction's parameter words, in the PLC's own units.

    TI is in 100 ms units (0 = no integral), TD in 10 ms units (0 = no derivative) per
    the FX3U analog-control manual. Output limits (ACT bit5) are in MV raw counts.
    """

    kp_percent: int
    ti_100ms: int = 0
    td_10ms: int = 0
    sample_time_ms: int = 100
    reverse_action: bool = True
    output_lower_raw: int = 0
    output_upper_raw: int = 2000
    input_filter_percent: int = 0
    derivative_gain_percent: int = 0

    def __post_init__(self) -> None:
        for name, (lo, hi) in _PID_LIMITS.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(Msg("FX3U PID {name} must be an integer in [{lo}, {hi}], got "
                                     "{value!r}",
                                     name=name, lo=lo, hi=hi, value=value))
        if self.output_lower_raw >= self.output_upper_raw:
            raise ValueError(Msg("FX3U PID output_lower_raw must be < output_upper_raw, got "
                                 "{output_lower_raw} >= {output_upper_raw}",
                                 output_lower_raw=self.output_lower_raw,
                                 output_upper_raw=self.output_upper_raw))

    @property
    def act_word(self) -> int:
        """S3+1: bit0 reverse (backward) action, bit5 output limits enabled."""
        return (1 if self.reverse_action else 0) | (1 << 5)

    def block_words(self) -> dict[int, int]:
        """Offset in the S3 block → 16-bit register value to write."""
        def u16(v: int) -> int:
            return v & 0xFFFF
        return {0: self.sample_time_ms, 1: self.act_word, 2: self.input_filter_percent,
                3: self.kp_percent, 4: self.ti_100ms, 5: self.derivative_gain_percent,
                6: self.td_10ms, 22: u16(self.output_upper_raw), 23: u16(self.output_lower_raw)}


def to_fx3u_pid(kp: float, ki_per_s: float, kd_s: float, *, scaling: DaScaling = DaScaling(),
                pv_counts_per_rpm: float = 10.0, sample_time_ms: int = 100,
                reverse_action: bool = True) -> Fx3uPidParams:
    """FX3U parameter words for per-second gains (the arithmetic is control.pid.to_fx3u).

    PV and SV are in ``pv_counts_per_rpm`` counts per r/min (default 10: 0.1 r/min), MV
    in DA counts (``scaling``, 400 counts/V by default). The FX3U is a velocity-form PID
    with the derivative on the (filtered) PV: equal to these continuous gains apart from
    rounding to integers. Output limits are the DA raw range. Raises ValueError when a
    value does not fit the instruction.
    """
    p = to_fx3u(PIDGains(kp, ki_per_s, kd_s), sample_time_ms / 1000.0,
                pv_counts_per_unit=pv_counts_per_rpm,
                mv_counts_per_output=scaling.counts_per_volt)
    return Fx3uPidParams(kp_percent=p.kp_pct, ti_100ms=p.ti_100ms, td_10ms=p.td_10ms,
                         sample_time_ms=p.sample_ms, reverse_action=reverse_action,
                         output_lower_raw=scaling.raw_min, output_upper_raw=scaling.raw_max)


def from_fx3u_pid(params: Fx3uPidParams, *, scaling: DaScaling = DaScaling(),
                  pv_counts_per_rpm: float = 10.0) -> PIDGains:
    """Per-second gains the FX3U parameters implement (inverse of :func:`to_fx3u_pid`)."""
    gains, _ = from_fx3u(Fx3uPid(params.kp_percent, params.ti_100ms, params.td_10ms,
                                 params.sample_time_ms),
                         pv_counts_per_unit=pv_counts_per_rpm,
                         mv_counts_per_output=scaling.counts_per_volt)
    return gains
