"""The granular rig's plain PID speed controller and its ideal-sensor closed loop.

:class:`GranularController` is the papers' controller: the engine runs it for
``controller.kind = "pid"`` / ``"segmented"`` on the Hall edge period (phase 1's law, kept
for comparison), and the ideal-sensor tuners' population kernel (control.popsim)
reproduces it step for step. What the engine runs by default is the Hall-predictive
controller of :mod:`control.hall_control`.

1. the target shaft speed [r/min] is checked against the calibration (a target the
   drive cannot hold raises :class:`control.calibration.OutOfRange`, never clipped);
2. the gain set comes from a fixed :class:`PIDGains` or from a :class:`GainSchedule`
   looked up by the *target voltage* (G §3.4), switched bumplessly;
3. the optional feed-forward is the target voltage from the calibration inverse (G3),
   as the PLC program does; the PID adds its correction and clamps to 0-5 V.

:func:`simulate_granular` closes the loop on :class:`GranularMotor` at the controller's
real sample time: at ``t_k = k*Ts`` the controller reads the speed, the voltage is held
(ZOH) until ``t_{k+1}``. The sensor here is ideal (the exact speed at the sample
instant); the simulated bench adds Hall quantisation on top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from control import _validate as v
from control.calibration import PAPER_CALIBRATION, Calibration
from control.pid import PID, PIDGains, PIDTerms
from control.plants import GranularMotor
from control.schedule import GainSchedule
from control.text import Msg

#: Ideal-sensor gains (V per r/min, 1/s, s): feed-forward + near-deadbeat PI at 100 ms --
#: the papers' setting (exact speed every sample), *not* what the engine runs on Hall
#: edges (those limit-cycle there: see control.hall_kernel).
#: kp ~ a/(K1 (1 - a)) with a = exp(-Ts/T) is the one-step deadbeat gain of the sampled
#: first-order plant (0.605 here); 0.55 keeps margin for an error in K1. The small
#: integral removes the calibration bias that the feed-forward leaves. With the paper's
#: plant this settles (2 %) at the minimum-time bound at 50, 35, 19 and 6.5 r/min.
DEFAULT_GAINS = PIDGains(kp=0.55, ki_per_s=0.3, kd_s=0.0)


class GranularController:
    """Feed-forward + PID speed controller for the metering motor (output volts)."""

    def __init__(self, gains: PIDGains | GainSchedule = DEFAULT_GAINS, *,
                 calibration: Calibration = PAPER_CALIBRATION, feedforward: bool = True,
                 anti_windup: str = "conditional", derivative_on: str = "measurement",
                 delay_scaling_rpm: float | None = None) -> None:
        """``delay_scaling_rpm``: with a Hall edge-period measurement the feedback is up
        to one pulse period old (60/(4 n) s), so the loop's dead time grows as the speed
        falls. When set, the gains are multiplied by ``min(1, target / delay_scaling_rpm)``
        -- constant loop gain x delay below that speed. ``None``: an ideal sensor (the
        tuning and the papers' comparisons)."""
        if delay_scaling_rpm is not None:
            v.positive("delay_scaling_rpm", delay_scaling_rpm)
        self.delay_scaling_rpm = delay_scaling_rpm
        self.calibration = calibration
        self.feedforward = bool(feedforward)
        self._source = gains
        first = gains if isinstance(gains, PIDGains) else gains.segments[-1].gains
        self.pid = PID(first, output_limits=(0.0, calibration.max_voltage_v),
                       anti_windup=anti_windup, derivative_on=derivative_on)
        self.target_rpm: float | None = None
        self.target_voltage_v = 0.0
        self.segment: int | None = None

    def set_target_rpm(self, target_rpm: float) -> None:
        """Set the target speed [r/min]; raises OutOfRange when the drive cannot hold it."""
        reach = self.calibration.check_reachable_speed(target_rpm)
        self.target_rpm = reach.speed_rpm
        self.target_voltage_v = reach.voltage_v
        if isinstance(self._source, GainSchedule):
            self.segment = self._source.index_for(reach.voltage_v)
            base = self._source.segments[self.segment].gains
        else:
            base = self._source
        if self.delay_scaling_rpm is not None:
            k = min(1.0, reach.speed_rpm / self.delay_scaling_rpm)
            base = PIDGains(base.kp * k, base.ki_per_s * k, base.kd_s * k)
        if base != self.pid.gains:
            self.pid.set_gains(base)

    def set_gains(self, gains: PIDGains | GainSchedule) -> None:
        """Replace the gains or schedule bumplessly (the current target is kept)."""
        self._source = gains
        self.segment = None
        if self.target_rpm is not None:
            self.set_target_rpm(self.target_rpm)
        elif isinstance(gains, PIDGains):
            self.pid.set_gains(gains)

    def update(self, measured_rpm: float, dt_s: float) -> float:
        """One control step: measured shaft speed [r/min], measured dt [s] -> volts."""
        if self.target_rpm is None:
            raise ValueError(Msg("target_rpm must be set before update (call set_target_rpm)"))
        ff = self.target_voltage_v if self.feedforward else 0.0
        return self.pid.update(self.target_rpm, measured_rpm, dt_s, feedforward=ff)

    def bumpless_start(self, output_v: float, measured_rpm: float) -> None:
        """Take over from a manual output [V] without a jump (manual -> auto)."""
        if self.target_rpm is None:
            raise ValueError(Msg("target_rpm must be set before bumpless_start (call "
                                 "set_target_rpm)"))
        ff = self.target_voltage_v if self.feedforward else 0.0
        self.pid.bumpless_start(output_v, self.target_rpm, measured_rpm, feedforward=ff)

    def reset(self) -> None:
        self.pid.reset()

    @property
    def terms(self) -> PIDTerms | None:
        return self.pid.last_terms


class EdgeTriggeredUpdate:
    """When a :class:`GranularController` on the Hall edge-period speed updates (phase 1's
    engine law, kept for ``controller.kind = "pid" / "segmented"``).

    The speed is only new when a Hall edge arrives (every 60/(4 n) s: 1.4 s at 11 r/min);
    integrating a held value every 100 ms winds the loop into a limit cycle. So the PID
    runs on a fresh edge, on a target change, and when an edge is overdue (1.5 expected
    periods: the estimate then decays as 60/(4 elapsed), so a motor that has not started
    still gets more voltage), over the time since its last update; between updates the
    last output is held.
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the timer and the held output (a new run: its first update covers one
        cycle, not the time since the last run)."""
        self.since_update_s = 0.0
        self.pulses_at_update = -1
        self.output_v: float | None = None

    def step(self, controller: GranularController, measured_rpm: float, pulses: int,
             dt_s: float, target_changed: bool) -> float:
        """The voltage [V] for this cycle; ``pulses`` the unwrapped shaft pulse count."""
        if controller.target_rpm is None:
            raise ValueError(Msg("target_rpm must be set before an update"))
        self.since_update_s += v.non_negative("dt_s", dt_s)
        fresh = pulses != self.pulses_at_update
        expected = 60.0 / (4.0 * max(controller.target_rpm, 1.0))
        overdue = self.since_update_s >= 1.5 * expected
        if fresh or target_changed or overdue or self.output_v is None:
            self.output_v = controller.update(measured_rpm, self.since_update_s)
            self.since_update_s = 0.0
            self.pulses_at_update = pulses
        return self.output_v


@dataclass(frozen=True)
class ClosedLoopResult:
    """Samples of a closed-loop run: times [s], speed [r/min], held voltage [V]."""

    t_s: np.ndarray
    speed_rpm: np.ndarray
    voltage_v: np.ndarray
    target_rpm: float


def simulate_granular(controller: GranularController, target_rpm: float, *,
                      sample_time_s: float = 0.1, horizon_s: float = 5.0,
                      motor: GranularMotor | None = None,
                      speed0_rpm: float = 0.0) -> ClosedLoopResult:
    """Run ``controller`` against ``motor`` (default: the paper's plant) from rest.

    Returns samples at ``t_k = k * sample_time_s`` for k = 0..round(horizon/Ts); the
    voltage at index k is the one held over [t_k, t_{k+1}).
    """
    ts = v.positive("sample_time_s", sample_time_s)
    horizon = v.positive("horizon_s", horizon_s)
    steps = int(round(horizon / ts))
    if steps < 2:
        raise ValueError(Msg("horizon_s must cover at least 2 samples of {ts:g} s, got "
                             "{horizon:g}",
                             ts=ts, horizon=horizon))
    motor = motor or GranularMotor()
    controller.set_target_rpm(target_rpm)
    n = v.non_negative("speed0_rpm", speed0_rpm)
    t = np.arange(steps + 1) * ts
    y = np.empty(steps + 1)
    u = np.empty(steps + 1)
    for k in range(steps + 1):
        y[k] = n
        u[k] = controller.update(n, ts)
        n = motor.step(n, u[k], ts)
    return ClosedLoopResult(t, y, u, float(target_rpm))


def minimum_time_bound_s(target_rpm: float, *, sample_time_s: float = 0.1, band: float = 0.02,
                         motor: GranularMotor | None = None, limit_s: float = 60.0) -> float:
    """Minimum-time bound [s]: full voltage from rest until the band is reachable.

    The first sample instant at which the speed under ``max_voltage_v`` from rest is
    inside ``band * target`` of the target: no controller limited to 0-5 V can settle
    earlier (it can at best apply full voltage, then hold). Raises when the target is
    above what full voltage reaches.
    """
    motor = motor or GranularMotor()
    target = v.positive("target_rpm", target_rpm)
    ts = v.positive("sample_time_s", sample_time_s)
    b = v.in_range("band", band, 1e-6, 0.5)
    n_max = motor.max_speed_rpm
    if n_max < target * (1 - b):
        raise ValueError(Msg("target_rpm {target:g} is above the {n_max:.2f} r/min reachable "
                             "at {max_voltage_v:g} V",
                             target=target, n_max=n_max, max_voltage_v=motor.max_voltage_v))
    # n(t) = n_max (1 - exp(-t/T)) first reaches target (1 - band) at t*.
    t_star = -motor.lag_s * np.log(1.0 - target * (1 - b) / n_max)
    k = int(np.ceil(t_star / ts - 1e-9))
    bound = round(k * ts, 9)
    if bound > limit_s:
        raise ValueError(Msg("bound exceeds limit_s = {limit_s:g} s", limit_s=limit_s))
    return float(bound)
