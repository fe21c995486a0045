"""Cohen-Coon PID tuning of a first-order-plus-dead-time plant (L9).

For ``G(s) = K e^{-tau s}/(T s + 1)`` the liquid paper's (L9) rules are::

    Kp = T/(K tau) (4/3 + tau/(4T))
    Ti = tau (32 + 6 tau/T) / (13 + 8 tau/T)
    Td = 4 tau / (11 + 2 tau/T)

returned as per-second :class:`control.pid.PIDGains` with ``ki_per_s = Kp/Ti`` and
``kd_s = Kp Td`` (the paper's own ``Ki = Kp/Ti``, ``Kd = Kp Td``). For the liquid line
(K = 1, tau = 6 s, T = 3.63 s) this gives Kp = 1.057, Ti = 9.59 s, Td = 1.678 s, i.e.
Ki = 0.110 /s and Kd = 1.773 s.

The paper prints Kp = 1.71, Ki = 0.18, Kd = 2.86 (:data:`PAPER_COHEN_COON`). Its Ti and
Td agree with the formula (0.18 = 1.71/9.59, 2.86 = 1.71 x 1.678); its Kp does not. That
Kp exceeds the P-only ultimate gain of the exact-delay plant, ``Ku ~ 1.67`` (phase
crossover ``w tau + atan(w T) = pi`` at w ~ 0.368 rad/s, ``Ku = sqrt(1 + (w T)^2)``),
and with its I and D terms the loop is unstable: on the exact delay the oscillation
grows (it only looks stable with a Pade approximation of the dead time). It is kept
as a named preset to reproduce the paper, never as a default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from control import _validate as v
from control.pid import PIDGains
from control.plants import LiquidLine

__all__ = ["PAPER_COHEN_COON", "CohenCoon", "cohen_coon", "ultimate_gain"]

#: The gains printed in the liquid paper (per second); unstable on the exact plant.
PAPER_COHEN_COON = PIDGains(kp=1.71, ki_per_s=0.18, kd_s=2.86)


@dataclass(frozen=True)
class CohenCoon:
    """Cohen-Coon result: ``kp``, integral time ``ti_s``, derivative time ``td_s``."""

    kp: float
    ti_s: float
    td_s: float

    @property
    def gains(self) -> PIDGains:
        """Per-second gains ``(kp, kp/Ti, kp*Td)``."""
        return PIDGains(self.kp, self.kp / self.ti_s, self.kp * self.td_s)


def cohen_coon(gain: float = 1.0, delay_s: float = 6.0, lag_s: float = 3.63) -> CohenCoon:
    """Cohen-Coon PID settings (L9) for ``K e^{-tau s}/(T s + 1)``; defaults: the liquid line.

    ``gain`` K > 0 (process gain, output per input unit), ``delay_s`` tau > 0,
    ``lag_s`` T > 0.
    """
    k = v.positive("gain", gain)
    tau = v.positive("delay_s", delay_s)
    t = v.positive("lag_s", lag_s)
    ratio = tau / t
    kp = t / (k * tau) * (4.0 / 3.0 + ratio / 4.0)
    ti = tau * (32.0 + 6.0 * ratio) / (13.0 + 8.0 * ratio)
    td = 4.0 * tau / (11.0 + 2.0 * ratio)
    return CohenCoon(kp, ti, td)


def cohen_coon_for(plant: LiquidLine) -> CohenCoon:
    """:func:`cohen_coon` with the parameters of ``plant``."""
    return cohen_coon(plant.gain, plant.delay_s, plant.lag_s)


def ultimate_gain(gain: float = 1.0, delay_s: float = 6.0, lag_s: float = 3.63
                  ) -> tuple[float, float]:
    """Continuous-time P-only ultimate gain and frequency [rad/s] of the exact FOPDT.

    Solves ``w tau + atan(w T) = pi`` by bisection on ``(0, pi/tau]`` (the left side is
    increasing), then ``Ku = sqrt(1 + (w T)^2) / K``.
    """
    k = v.positive("gain", gain)
    tau = v.positive("delay_s", delay_s)
    t = v.positive("lag_s", lag_s)
    lo, hi = 0.0, math.pi / tau
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid * tau + math.atan(mid * t) < math.pi:
            lo = mid
        else:
            hi = mid
    w = 0.5 * (lo + hi)
    return math.sqrt(1.0 + (w * t) ** 2) / k, w
