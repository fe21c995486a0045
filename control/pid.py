"""PID controllers with time injected: positional (G7) and incremental (L7-8).

Gain units are explicit everywhere (DOMAIN §4 "sample time versus gains"):

* :class:`PIDGains` holds *per-second* gains: ``kp`` [output unit per error unit],
  ``ki_per_s`` [1/s, times kp's unit], ``kd_s`` [s, times kp's unit]. On the granular rig
  the error is in r/min and the output in V, so ``kp`` is V/(r/min).
* The papers write per-sample gains (G7: ``u = Kp e + Ki sum(e) + Kd (e_k - e_{k-1})``);
  :meth:`PIDGains.to_per_sample` / :meth:`PIDGains.from_per_sample` convert with
  ``Ki_sample = Ki * Ts`` and ``Kd_sample = Kd / Ts``.
* The FX3U PID instruction's parameters (KP in %, TI in 100 ms units, TD in 10 ms units
  per the FX3U analog-control manual, computed on raw counts) come from
  :func:`to_fx3u` / :func:`from_fx3u`.

Discrete conventions (these are what the tuners' population kernel reproduces):

* integral: backward rectangle, ``I_k = I_{k-1} + ki * e_k * dt`` (includes the current
  error, as G7's sum does); ``I`` is stored in *output units*, so changing ``ki`` alone
  never makes the output jump;
* derivative: backward difference over the measured ``dt``; on measurement by default
  (no kick on a setpoint step), on error optionally; zero on the first sample;
* anti-windup: **conditional integration** by default — the integral is not advanced on
  a step whose unclamped output is beyond a limit *and* whose error pushes further
  beyond it; ``anti_windup="back-calculation"`` instead feeds back
  ``(u_clamped - u_raw) * dt / tracking_time_s``;
* feed-forward: an additive term passed to each update (on the granular rig the target
  voltage from the calibration inverse, as the PLC does), then the output is clamped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from control import _validate as v
from control.text import Msg


@dataclass(frozen=True)
class PIDGains:
    """Per-second PID gains: ``kp``, ``ki_per_s`` [1/s], ``kd_s`` [s]; all >= 0."""

    kp: float
    ki_per_s: float = 0.0
    kd_s: float = 0.0

    def __post_init__(self) -> None:
        v.non_negative("kp", self.kp)
        v.non_negative("ki_per_s", self.ki_per_s)
        v.non_negative("kd_s", self.kd_s)

    def to_per_sample(self, sample_time_s: float) -> tuple[float, float, float]:
        """The papers' per-sample gains (Kp, Ki*Ts, Kd/Ts) at ``sample_time_s``."""
        ts = v.positive("sample_time_s", sample_time_s)
        return (self.kp, self.ki_per_s * ts, self.kd_s / ts)

    @classmethod
    def from_per_sample(cls, kp: float, ki: float, kd: float, sample_time_s: float) -> PIDGains:
        """Per-second gains from per-sample ones tuned at ``sample_time_s``."""
        ts = v.positive("sample_time_s", sample_time_s)
        return cls(kp, v.non_negative("ki", ki) / ts, v.non_negative("kd", kd) * ts)

    def as_dict(self) -> dict[str, float]:
        return {"kp": self.kp, "ki_per_s": self.ki_per_s, "kd_s": self.kd_s}


#: Trial-and-error starting gains of the granular paper (G §2), read as per-second gains.
PAPER_START_GAINS = PIDGains(1.0, 0.1, 0.1)


@dataclass(frozen=True)
class Fx3uPid:
    """FX3U PID instruction parameters: KP [%], TI [100 ms], TD [10 ms], sample [ms].

    The FX3U computes on raw integers: PV and SV in ``pv_counts_per_unit`` counts per
    measured unit (e.g. 10 counts per r/min when the ladder stores 0.1 r/min), MV in
    ``mv_counts_per_output`` counts per output unit (400 counts/V for 0-2000 = 0-5 V).
    TI = 0 disables the integral, as on the PLC.
    """

    kp_pct: int
    ti_100ms: int
    td_10ms: int
    sample_ms: int


def to_fx3u(gains: PIDGains, sample_time_s: float, *, pv_counts_per_unit: float,
            mv_counts_per_output: float) -> Fx3uPid:
    """Convert per-second gains to FX3U PID parameters (rounded to the PLC's integers).

    ``Kp_raw = kp * mv_counts_per_output / pv_counts_per_unit``, KP% = 100 * Kp_raw,
    ``Ti = kp / ki`` (TI = 10 Ti), ``Td = kd / kp`` (TD = 100 Td). Raises when a value does
    not fit the instruction (KP 1..32767 %, TI 1..32767 when there is an integral — TI = 0
    would silently drop it — TD 0..32767, sample 1..32767 ms).
    """
    ts = v.positive("sample_time_s", sample_time_s)
    pv = v.positive("pv_counts_per_unit", pv_counts_per_unit)
    mv = v.positive("mv_counts_per_output", mv_counts_per_output)
    k = mv / pv  # raw MV counts per raw PV count, per unit of kp
    kp_pct = round(100.0 * gains.kp * k)
    if not 1 <= kp_pct <= 32767:
        raise ValueError(Msg("kp must be within [{lo:.5g}, {hi:.5g}] to fit FX3U KP "
                             "1..32767 %, got {kp!r}",
                             lo=0.005 / k, hi=32767.5 / 100 / k, kp=gains.kp))
    ti = 0 if gains.ki_per_s == 0 else round(10.0 * gains.kp / gains.ki_per_s)
    if gains.ki_per_s and not 1 <= ti <= 32767:
        # TI = 0 would silently switch the integral off: refuse instead.
        raise ValueError(Msg("ki_per_s gives Ti = {ti_s:.4g} s; FX3U TI fits 0.1..3276.7 s",
                             ti_s=gains.kp / gains.ki_per_s))
    td = round(100.0 * gains.kd_s / gains.kp)
    if not 0 <= td <= 32767:
        raise ValueError(Msg("kd_s gives Td = {td_s:.4g} s; FX3U TD fits 0..327.67 s",
                             td_s=gains.kd_s / gains.kp))
    sample_ms = round(ts * 1000.0)
    if not 1 <= sample_ms <= 32767:
        raise ValueError(Msg("sample time must be within [1, 32767] ms, got {sample_ms}",
                             sample_ms=sample_ms))
    return Fx3uPid(kp_pct, ti, td, sample_ms)


def from_fx3u(params: Fx3uPid, *, pv_counts_per_unit: float,
              mv_counts_per_output: float) -> tuple[PIDGains, float]:
    """Per-second gains and sample time [s] equivalent to FX3U PID parameters."""
    pv = v.positive("pv_counts_per_unit", pv_counts_per_unit)
    mv = v.positive("mv_counts_per_output", mv_counts_per_output)
    kp = params.kp_pct / 100.0 * pv / mv
    ki = 0.0 if params.ti_100ms == 0 else kp / (params.ti_100ms / 10.0)
    kd = kp * params.td_10ms / 100.0
    return PIDGains(kp, ki, kd), params.sample_ms / 1000.0


@dataclass(frozen=True)
class PIDTerms:
    """The terms of the last update, in output units (for telemetry and records)."""

    p: float
    i: float
    d: float
    ff: float
    output: float
    saturated: bool


def _limits(output_limits: tuple[float, float]) -> tuple[float, float]:
    lo = v.finite("output_limits[0]", output_limits[0])
    hi = v.finite("output_limits[1]", output_limits[1])
    if lo >= hi:
        raise ValueError(Msg("output_limits must satisfy low < high, got ({lo:g}, {hi:g})",
                             lo=lo, hi=hi))
    return lo, hi


class PID:
    """Positional PID ``u = ff + kp e + I + D`` with clamp and anti-windup (see module).

    ``update`` takes the measured ``dt_s`` (time injected, nothing read from a clock).
    """

    def __init__(self, gains: PIDGains, *, output_limits: tuple[float, float] = (0.0, 5.0),
                 derivative_on: str = "measurement", anti_windup: str = "conditional",
                 tracking_time_s: float | None = None) -> None:
        if derivative_on not in ("measurement", "error"):
            raise ValueError(Msg("derivative_on must be 'measurement' or 'error', got "
                                 "{derivative_on!r}",
                                 derivative_on=derivative_on))
        if anti_windup not in ("conditional", "back-calculation"):
            raise ValueError(
                Msg("anti_windup must be 'conditional' or 'back-calculation', got "
                    "{anti_windup!r}",
                    anti_windup=anti_windup))
        self.gains = gains
        self.output_limits = _limits(output_limits)
        self.derivative_on = derivative_on
        self.anti_windup = anti_windup
        if anti_windup == "back-calculation":
            # Astrom's rule of thumb Tt = sqrt(Ti*Td), or Ti without a derivative.
            if tracking_time_s is None:
                ti = gains.kp / gains.ki_per_s if gains.ki_per_s > 0 else 1.0
                td = gains.kd_s / gains.kp if gains.kp > 0 else 0.0
                tracking_time_s = math.sqrt(ti * td) if td > 0 else ti
            v.positive("tracking_time_s", tracking_time_s)
        self.tracking_time_s = tracking_time_s
        self.reset()

    def reset(self, output: float | None = None) -> None:
        """Forget history; the next update starts from ``output`` (default the low limit)."""
        self.integral = 0.0 if output is None else v.finite("output", output)
        self._last_error: float | None = None
        self._last_measurement: float | None = None
        self._last_rate = 0.0
        self.last_terms: PIDTerms | None = None

    def update(self, setpoint: float, measurement: float, dt_s: float,
               feedforward: float = 0.0) -> float:
        """One control step; returns the clamped output."""
        r = v.finite("setpoint", setpoint)
        y = v.finite("measurement", measurement)
        dt = v.positive("dt_s", dt_s)
        ff = v.finite("feedforward", feedforward)
        g = self.gains
        e = r - y
        if self._last_measurement is None or self._last_error is None:  # set together
            rate = 0.0
        elif self.derivative_on == "measurement":
            rate = -(y - self._last_measurement) / dt
        else:
            rate = (e - self._last_error) / dt
        d = g.kd_s * rate
        p = g.kp * e
        lo, hi = self.output_limits
        candidate = self.integral + g.ki_per_s * e * dt
        raw = ff + p + candidate + d
        u = min(max(raw, lo), hi)
        if self.anti_windup == "conditional":
            pushing_out = (raw > hi and e > 0) or (raw < lo and e < 0)
            if not pushing_out:
                self.integral = candidate
        else:
            # Back-calculation: __init__ always sets the tracking time for this mode.
            assert self.tracking_time_s is not None
            self.integral = candidate + (u - raw) * dt / self.tracking_time_s
        self._last_error, self._last_measurement, self._last_rate = e, y, rate
        self.last_terms = PIDTerms(p, self.integral, d, ff, u, raw != u)
        return u

    def set_gains(self, gains: PIDGains) -> None:
        """Change gains bumplessly: the integral absorbs the jump of the P and D terms."""
        if self._last_error is not None:
            old = self.gains.kp * self._last_error + self.gains.kd_s * self._last_rate
            new = gains.kp * self._last_error + gains.kd_s * self._last_rate
            self.integral += old - new
        self.gains = gains

    def bumpless_start(self, output: float, setpoint: float, measurement: float,
                       feedforward: float = 0.0) -> None:
        """Manual -> auto: preload the integral so the first auto output equals ``output``.

        ``output`` is what the actuator holds now (the manual value); the derivative
        starts from ``measurement`` so it does not kick.
        """
        u = v.finite("output", output)
        e = v.finite("setpoint", setpoint) - v.finite("measurement", measurement)
        self.integral = u - v.finite("feedforward", feedforward) - self.gains.kp * e
        self._last_error, self._last_measurement, self._last_rate = e, measurement, 0.0
        self.last_terms = PIDTerms(self.gains.kp * e, self.integral, 0.0, feedforward, u, False)


class IncrementalPID:
    """Velocity-form PID (L7-8): ``u_k = clamp(u_{k-1} + du)`` with per-sample gains

    ``du = Kp (e_k - e_{k-1}) + Ki e_k + Kd (e_k - 2 e_{k-1} + e_{k-2})``.

    Gains here are the *per-sample* ones the liquid paper and the BP network use; build
    them from per-second gains with ``PIDGains.to_per_sample``. Clamping the accumulated
    output is the anti-windup of the velocity form (no separate integrator to wind up).
    Errors before the first sample count as zero.
    """

    def __init__(self, kp: float, ki: float, kd: float, *,
                 output_limits: tuple[float, float] = (0.0, 1.0), output0: float = 0.0) -> None:
        self.set_gains(kp, ki, kd)
        self.output_limits = _limits(output_limits)
        self.reset(output0)

    def set_gains(self, kp: float, ki: float, kd: float) -> None:
        self.kp = v.finite("kp", kp)
        self.ki = v.finite("ki", ki)
        self.kd = v.finite("kd", kd)

    def reset(self, output0: float = 0.0) -> None:
        lo, hi = self.output_limits
        self.output = v.in_range("output0", output0, lo, hi)
        self.e1 = 0.0
        self.e2 = 0.0

    def increment(self, error: float) -> float:
        """The unclamped increment ``du`` for the current error (state not changed)."""
        e = v.finite("error", error)
        return self.kp * (e - self.e1) + self.ki * e + self.kd * (e - 2.0 * self.e1 + self.e2)

    def update(self, setpoint: float, measurement: float) -> float:
        """One sample: apply the increment, clamp, shift the error history."""
        e = v.finite("setpoint", setpoint) - v.finite("measurement", measurement)
        du = self.increment(e)
        lo, hi = self.output_limits
        self.output = min(max(self.output + du, lo), hi)
        self.e2, self.e1 = self.e1, e
        return self.output

