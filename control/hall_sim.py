"""Sensor-faithful closed loop of the granular rig: plant + Hall edges + PLC registers +
the compiled controller of :mod:`control.hall_kernel`, in numba.

What one simulated cycle does (the same as the engine on the simulated bench, with the
simulated FX3U of ``devices.sim``):

1. at ``t_k = k Ts`` the PLC registers are read: the shaft pulse count, the last
   edge-to-edge period and the last edge time (0.1 ms ticks, the difference of two
   rounded edge times, as the ladder's interrupt computes them) and the PLC clock
   ``round(1000 t_k)`` ms;
2. :func:`control.hall_kernel.hall_cycle` computes the voltage, held over
   ``[t_k, t_{k+1})``;
3. the true motor advances in scans of ``scan_s`` (20 ms) -- exact zero-order hold of
   the first-order lag and of its integral (the shaft angle); an edge is where the angle
   crosses a magnet, interpolated linearly inside the scan, as the simulator does.

The true plant of one grid point (:class:`HallPlant`) is expressed *relative to the
controller's calibration* ``n = a Vc + b`` (zero-speed voltage ``u0 = -b/a``):
``n_ss = gain_factor * a * (Vc - u0 - dead_zone_v)`` for
``Vc >= stop_voltage_v + dead_zone_v`` (else 0), lag ``lag_factor * T``, magnets at
``(m + offset_m)/4`` of a revolution (spacing errors, a fraction of one spacing), the
shaft starting at rest at angle ``phase/4``, the DA holding whole counts (400 per volt,
as the FX3U's 0-2000 = 0-5 V). With ``gain_factor`` 1.05 and
``dead_zone_v`` -0.05 the feed-forward of 6.5 r/min gives 7.65 r/min (+17.6 %), as the
issue's figure says.

Metrics on the *true* speed at the sample instants, 2 % band of the step: settling time
(last sample outside the band + Ts), overshoot %, steady error % (mean of the last 30 %
of the window), tail peak-to-peak % over the same 30 %, ITAE (trapezoid, t from the
step). Each call runs from rest unless ``speed0_rpm`` is set (then the plant starts at
that steady speed and the controller has tracked it for ``warm_s``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from control import _validate as v
from control import hall_kernel as hk
from control.text import Msg

SCAN_S = 0.02
METRIC_NAMES = ("settling_s", "overshoot_pct", "steady_error_pct", "tail_pp_pct", "itae",
                "itse")
N_METRICS = len(METRIC_NAMES)


@dataclass(frozen=True)
class HallPlant:
    """One true plant relative to the calibration (see the module docstring)."""

    gain_factor: float = 1.0
    dead_zone_v: float = 0.0
    lag_factor: float = 1.0
    magnet_offsets: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    phase: float = 0.5
    #: Shift of the true stop voltage against the calibration's [V] (None: the dead zone).
    stop_shift_v: float | None = None
    #: DA resolution: the PLC holds whole counts (devices.fx3u.DaScaling: 400 per volt);
    #: 0 = a continuous output.
    da_counts_per_volt: float = 400.0

    def __post_init__(self) -> None:
        v.in_range("gain_factor", self.gain_factor, 0.5, 1.5)
        v.in_range("dead_zone_v", self.dead_zone_v, -1.0, 1.0, "V")
        v.in_range("lag_factor", self.lag_factor, 0.2, 5.0)
        if len(self.magnet_offsets) != 4:
            raise ValueError(Msg("magnet_offsets must hold 4 values (one per magnet)"))
        for i, x in enumerate(self.magnet_offsets):
            v.in_range(f"magnet_offsets[{i}]", x, -0.3, 0.3)
        v.in_range("phase", self.phase, 0.0, 0.999999)
        if self.stop_shift_v is not None:
            v.in_range("stop_shift_v", self.stop_shift_v, -1.0, 1.0, "V")
        v.in_range("da_counts_per_volt", self.da_counts_per_volt, 0.0, 1e6)

    def row(self) -> np.ndarray:
        shift = self.dead_zone_v if self.stop_shift_v is None else self.stop_shift_v
        return np.array([self.gain_factor, self.dead_zone_v, self.lag_factor,
                         *self.magnet_offsets, self.phase, shift, self.da_counts_per_volt])



def plant_grid(gain_pct: float, dead_zone_v: float, lag_pct: float, *,
               phases: tuple[float, ...] = (0.5,),
               magnet_offsets: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
               ) -> list[HallPlant]:
    """Nominal + the 8 corners of ``gain ±gain_pct %``, ``dead zone ±dead_zone_v``,
    ``lag ±lag_pct %`` (the issue's narrow grid is (5, 0.05, 20), the wide (20, 0.2, 20)),
    each at every ``phase``; the nominal plants come first."""
    out = []
    corners = [(1.0, 0.0, 1.0)] + [
        (1 + sg * gain_pct / 100, sd * dead_zone_v, 1 + sl * lag_pct / 100)
        for sg in (-1, 1) for sd in (-1, 1) for sl in (-1, 1)]
    for g, d, lag in corners:
        for ph in phases:
            out.append(HallPlant(g, d, lag, magnet_offsets=magnet_offsets, phase=ph))
    return out


@dataclass(frozen=True)
class HallCase:
    """A step of the sensor-faithful loop: target [r/min] from ``speed0_rpm``, window."""

    target_rpm: float
    horizon_s: float
    speed0_rpm: float = 0.0
    sample_time_s: float = 0.1
    warm_s: float = 20.0

    def __post_init__(self) -> None:
        v.positive("target_rpm", self.target_rpm)
        v.in_range("horizon_s", self.horizon_s, 0.2, 3600.0, "s")
        v.non_negative("speed0_rpm", self.speed0_rpm)
        v.in_range("sample_time_s", self.sample_time_s, 0.01, 1.0, "s")
        v.in_range("warm_s", self.warm_s, 0.0, 600.0, "s")

    @property
    def cycles(self) -> int:
        return int(round(self.horizon_s / self.sample_time_s))

    @property
    def warm_cycles(self) -> int:
        return int(round(self.warm_s / self.sample_time_s)) if self.speed0_rpm > 0 else 0

    def targets(self) -> np.ndarray:
        """Target per cycle: ``warm_cycles`` at speed0 (if any), then the step's window."""
        return np.concatenate([np.full(self.warm_cycles, float(self.speed0_rpm)),
                               np.full(self.cycles + 1, float(self.target_rpm))])


def simulate_sequence(model: np.ndarray, plant: HallPlant, gains: np.ndarray,
                      targets: np.ndarray, sample_time_s: float = 0.1,
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(true speed [r/min], voltage [V]) per cycle for a target sequence (<= 0: off).

    ``gains``: one (kp, ki_per_s, kd_s, correction) row for every cycle, or one row per
    cycle (shape (K, 4)), e.g. the segment of each cycle's target."""
    tg = np.ascontiguousarray(np.asarray(targets, dtype=np.float64))
    if tg.ndim != 1 or not np.all(np.isfinite(tg)):
        raise ValueError(Msg("targets must be a 1-D array of finite speeds [r/min]"))
    g = np.asarray(gains, dtype=np.float64)
    g = np.ascontiguousarray(np.broadcast_to(g, (tg.size, 4)) if g.ndim == 1 else g)
    if g.shape != (tg.size, 4) or not np.all(np.isfinite(g)) or g.min() < 0.0:
        raise ValueError(Msg("gains must be 4 values >= 0 or one such row per target"))
    n = np.empty(tg.size)
    u = np.empty(tg.size)
    hk.sim_run(model, plant.row(), g, tg,
               v.in_range("sample_time_s", sample_time_s, 0.01, 1.0, "s"), SCAN_S, n, u)
    return n, u


def simulate_hall(model: np.ndarray, plant: HallPlant, gains: np.ndarray,
                  case: HallCase) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t_s, true speed [r/min], voltage [V], metrics[6]) of one step."""
    n_all, u_all = simulate_sequence(model, plant, gains, case.targets(), case.sample_time_s)
    first = case.warm_cycles
    n, u = n_all[first:], u_all[first:]
    m = np.empty(N_METRICS)
    hk.sim_metrics(n, case.target_rpm, case.speed0_rpm, case.sample_time_s, m)
    return np.arange(n.size) * case.sample_time_s, n, u, m


def population_metrics(model: np.ndarray, plants: list[HallPlant], params: np.ndarray,
                       case: HallCase) -> np.ndarray:
    """Metrics [N, P, 6] (:data:`METRIC_NAMES`) of N parameter rows on P plants."""
    x = np.ascontiguousarray(np.asarray(params, dtype=np.float64))
    if x.ndim != 2 or x.shape[1] != 4 or not np.all(np.isfinite(x)) or x.min() < 0.0:
        raise ValueError(Msg("params must have shape (N, 4) (kp, ki_per_s, kd_s, correction) "
                             "of finite values >= 0"))
    rows = np.array([p.row() for p in plants])
    out = np.empty((x.shape[0], rows.shape[0], N_METRICS))
    hk.sim_population(model, rows, x, case.targets(), case.warm_cycles, case.speed0_rpm,
                      case.target_rpm, case.sample_time_s, SCAN_S, out)
    return out
