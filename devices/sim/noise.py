"""Seeded noise of the simulated granular bench, so that its reports and calibrations
look like a real rig's (magnitudes and why: docs/simulator.md, "Simulator noise").

* :class:`SpeedDisturbance` -- the load-torque disturbance of the DC motor and fluted
  roller, as a relative disturbance ``d`` of the motor's static speed (the bench runs
  at ``n_ss * (1 + d)``, then through its own lag). ``d`` is the sum of two
  Ornstein-Uhlenbeck processes (first-order filtered Gaussians): a *ripple* (flute
  filling, gearbox; correlation time ~1 s) and a *drift* (supply voltage, winding
  temperature, hopper load; tens of seconds). Each is scaled so that the **speed**,
  after the motor lag ``T``, has the configured rms: an OU of correlation time ``tau``
  through a first-order lag keeps the fraction ``tau / (tau + T)`` of its variance.
* :class:`EdgeJitter` -- the random timing error of each Hall edge [s] (the sensor's
  switching point and the PLC's interrupt latency), Gaussian, clipped at 3 standard
  deviations; on top of the magnet ring's fixed spacing errors.
* :class:`FlutePulsation` -- the discharge of a fluted roller pulses once per flute
  passage: relative flow ``1 + A sin(2 pi F theta + phi)`` over the shaft angle
  ``theta`` [revolutions], ``F`` flutes; it averages out over whole flute passages.

Every term draws from its own Generator (give each a child of the bench's: see
``GranularBench``), so switching one off (0) leaves the others' sequences as they were,
and a term that is 0 draws nothing. Normals are drawn in blocks (one numpy call per
``_BLOCK`` values: the bench ticks every 20 ms of simulated time).
"""

from __future__ import annotations

import math

import numpy as np

#: Defaults (realistic, noise on) and bounds of each noise setting: name -> (default,
#: low, high, unit). The config's ``[simulator]`` and ``GranularBenchSettings`` both read
#: them from here.
NOISE_SETTINGS: dict[str, tuple[float, float, float, str]] = {
    "speed_noise": (0.003, 0.0, 0.05, ""),  # rms speed ripple, fraction of the speed
    "speed_noise_tau_s": (1.0, 0.05, 20.0, "s"),  # its correlation time
    "speed_drift": (0.004, 0.0, 0.05, ""),  # rms slow speed drift, fraction of the speed
    "speed_drift_tau_s": (30.0, 1.0, 600.0, "s"),  # its correlation time
    "edge_noise_ms": (0.2, 0.0, 2.0, "ms"),  # std of each Hall edge's timing error
    "pulsation": (0.10, 0.0, 0.5, ""),  # flute pulsation amplitude, fraction of the flow
    "flutes": (12, 1, 60, ""),  # flutes on the roller (pulses per revolution)
}

#: The settings that switch every noise term of the shaft and discharge off (keyword
#: arguments for ``GranularBenchSettings`` or the config's ``SimulatorSection``): for
#: checks of an exact relation on a noise-free bench.
OFF: dict[str, float] = {"speed_noise": 0.0, "speed_drift": 0.0, "edge_noise_ms": 0.0,
                         "pulsation": 0.0}

_BLOCK = 256


def default(name: str) -> float:
    """The default of noise setting ``name`` (see :data:`NOISE_SETTINGS`)."""
    return NOISE_SETTINGS[name][0]


class _Normals:
    """Standard normal draws from ``rng``, fetched ``_BLOCK`` at a time (deterministic)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self._buf: list[float] = []

    def __call__(self) -> float:
        if not self._buf:
            self._buf = self._rng.standard_normal(_BLOCK).tolist()[::-1]
        return self._buf.pop()


class OrnsteinUhlenbeck:
    """Stationary first-order filtered Gaussian of rms ``rms`` and correlation time
    ``tau_s`` [s], advanced exactly over a step of any length; ``rms = 0``: always 0."""

    def __init__(self, rms: float, tau_s: float, rng: np.random.Generator) -> None:
        self.rms, self.tau_s = float(rms), float(tau_s)
        self._normal = _Normals(rng)
        self._dt_s = -1.0
        self._a = self._b = 0.0
        self.value = self.rms * self._normal() if self.rms > 0.0 else 0.0

    def step(self, dt_s: float) -> float:
        """Advance by ``dt_s`` [s]; returns the new value."""
        if self.rms == 0.0:
            return 0.0
        if dt_s != self._dt_s:  # the bench mostly ticks at one step: compute once
            self._dt_s, self._a = dt_s, math.exp(-dt_s / self.tau_s)
            self._b = self.rms * math.sqrt(1.0 - self._a * self._a)
        self.value = self._a * self.value + self._b * self._normal()
        return self.value


class SpeedDisturbance:
    """Relative disturbance ``d`` of the static speed (see the module doc): ``ripple``
    and ``drift`` are the rms of the resulting speed (fractions), ``*_tau_s`` their
    correlation times and ``lag_s`` the motor lag they pass through [s]."""

    def __init__(self, ripple: float, ripple_tau_s: float, drift: float,
                 drift_tau_s: float, lag_s: float, rng: np.random.Generator) -> None:
        fast, slow = rng.spawn(2)
        self.ripple = OrnsteinUhlenbeck(_through_lag(ripple, ripple_tau_s, lag_s),
                                        ripple_tau_s, fast)
        self.drift = OrnsteinUhlenbeck(_through_lag(drift, drift_tau_s, lag_s),
                                       drift_tau_s, slow)

    @property
    def value(self) -> float:
        return self.ripple.value + self.drift.value

    def step(self, dt_s: float) -> float:
        """Advance by ``dt_s`` [s]; returns ``d`` (a fraction of the static speed)."""
        return self.ripple.step(dt_s) + self.drift.step(dt_s)


def _through_lag(speed_rms: float, tau_s: float, lag_s: float) -> float:
    """rms of the disturbance that gives ``speed_rms`` after a first-order lag."""
    return speed_rms * math.sqrt((tau_s + lag_s) / tau_s)


class EdgeJitter:
    """Timing error of one Hall edge [s]: Gaussian of ``std_ms`` [ms], clipped at 3 std."""

    def __init__(self, std_ms: float, rng: np.random.Generator) -> None:
        self.std_s = float(std_ms) / 1000.0
        self._normal = _Normals(rng)

    def __call__(self) -> float:
        if self.std_s == 0.0:
            return 0.0
        return self.std_s * min(3.0, max(-3.0, self._normal()))


class FlutePulsation:
    """Relative discharge of a fluted roller over the shaft angle (see the module doc):
    ``amplitude`` A (fraction of the mean flow), ``flutes`` F; a random starting phase."""

    def __init__(self, amplitude: float, flutes: int, rng: np.random.Generator) -> None:
        self.amplitude, self.flutes = float(amplitude), int(flutes)
        self.position = float(rng.random()) if self.amplitude > 0.0 else 0.0  # [rev]

    def factor(self, turns: float) -> float:
        """Mean relative flow while the shaft turns ``turns`` [rev] onward (uniformly
        within the step: exact over the angle), and advance; 1.0 when A = 0."""
        if self.amplitude == 0.0 or turns <= 0.0:
            return 1.0
        x0 = 2.0 * math.pi * self.flutes * self.position
        dx = 2.0 * math.pi * self.flutes * turns
        self.position = (self.position + turns) % 1.0
        if dx < 1e-9:
            return 1.0 + self.amplitude * math.sin(x0)
        return 1.0 + self.amplitude * (math.cos(x0) - math.cos(x0 + dx)) / dx
