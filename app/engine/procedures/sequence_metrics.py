"""Per-step metrics of a scripted sequence, from the samples taken once per cycle.

* target steps (``speed_rpm``, ``rate_kg_h``, ``rate_kg_ha`` at a fixed ground speed):
  :func:`control.metrics.step_metrics` plus ``j`` (:func:`granular_fitness_j`), the names
  of ``fertibench simulate --json``, on the shaft speed [r/min] toward the step's target
  speed (a rate becomes a speed through the active calibration, G2/G4), from the speed
  at the step's start. When the step does not change the target speed (a repeat of the
  same target: less than 0.5 % of it apart) there is no step response: rise, peak,
  settling, overshoot and ``j`` are ``None`` and the errors are still computed;
* ``flow_m3_h`` steps (liquid rig): the same step metrics on the flowmeter's flow [m³/h],
  ``j`` being the liquid paper's ITAE (:func:`liquid_itae`, as ``simulate --rig liquid``);
* ``voltage_v`` steps: the mean and standard deviation of the speed over the second half
  of the hold (``speed_mean_rpm``, ``speed_std_rpm``);
* speed-trace steps: the tracking error of the applied rate in % of the target rate,
  ``100 (q(n) / q*(v) - 1)`` with ``q(n)`` the flow the calibration gives for the shaft
  speed ``n`` (G4) and ``q*(v)`` the target flow at the ground speed ``v`` of the trace at
  the sample's time (the controller's lag behind the trace is part of the error): mean,
  mean absolute and largest absolute error, from ``lag_s`` on -- the first time the rate
  comes within ±5 % of the target (the first lag: the start of the step) -- and over the
  samples where the ground speed is at least the machine's minimum (below it the meter
  stops by design). ``lag_s`` is ``None`` when the rate never gets within 5 %; the errors
  are then over the whole hold.

Each function takes the measured series; the caller adds ``truth`` computed on the
simulator's true shaft speed with the same function.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from control.metrics import (
    granular_fitness_j,
    iae,
    ise,
    itae,
    itse,
    liquid_itae,
    step_metrics,
)

__all__ = ["NO_STEP_FRACTION", "TRACKING_BAND_PCT", "hold_metrics", "step_response_metrics",
           "tracking_metrics"]

#: A target this close to the starting speed (fraction of the target) is no step.
NO_STEP_FRACTION = 0.005
#: The tracking error is counted from the first time the rate is within this band [%].
TRACKING_BAND_PCT = 5.0


def step_response_metrics(t_s: Sequence[float], y: Sequence[float], target: float,
                          initial: float, *, liquid: bool = False) -> dict[str, Any]:
    """Step metrics of ``y`` (r/min, or m³/h with ``liquid``) at times ``t_s`` [s from the
    step start] for a step ``initial -> target`` (module doc)."""
    t, yy = np.asarray(t_s, float), np.asarray(y, float)
    if abs(target - initial) < NO_STEP_FRACTION * max(abs(target), 1e-9):
        e = target - yy
        tail = t >= t[-1] - 0.1 * (t[-1] - t[0])
        return {"rise_time_s": None, "peak_time_s": None, "settling_time_s": None,
                "overshoot_pct": None, "steady_state_error": float(target - yy[tail].mean()),
                "iae": iae(t, e), "ise": ise(t, e), "itae": itae(t, e), "itse": itse(t, e),
                "j": None}
    out = step_metrics(t, yy, target, initial=initial).to_dict()
    if liquid:  # uniformly sampled at the cycle period
        out["j"] = liquid_itae(target - yy, float(np.median(np.diff(t))))
    else:
        out["j"] = granular_fitness_j(t, yy, target, initial=initial)
    return out


def hold_metrics(t_s: Sequence[float], y: Sequence[float]) -> dict[str, Any]:
    """Mean and standard deviation [r/min] of ``y`` over the second half of the hold."""
    t, yy = np.asarray(t_s, float), np.asarray(y, float)
    half = yy[t >= t[0] + 0.5 * (t[-1] - t[0])]
    return {"speed_mean_rpm": float(half.mean()), "speed_std_rpm": float(half.std()),
            "samples": int(half.size)}


def tracking_metrics(t_s: Sequence[float], speed_rpm: Sequence[float],
                     ground_kmh: Sequence[float], target_flow_g_min: Callable[[float], float],
                     flow_g_min: Callable[[float], float], min_speed_kmh: float
                     ) -> dict[str, Any]:
    """Tracking error of the rate [%] on a speed trace (module doc). ``target_flow_g_min``
    maps a ground speed [km/h] to the target flow, ``flow_g_min`` a shaft speed [r/min]
    to the flow (per motor, g/min)."""
    t, n = np.asarray(t_s, float), np.asarray(speed_rpm, float)
    ground = np.asarray(ground_kmh, float)
    moving = ground >= min_speed_kmh
    err = np.full(t.size, np.nan)
    for i in np.flatnonzero(moving):
        q_star = target_flow_g_min(float(ground[i]))
        if q_star > 0.0:
            err[i] = 100.0 * (flow_g_min(float(n[i])) / q_star - 1.0)
    inside = np.flatnonzero(np.abs(np.nan_to_num(err, nan=np.inf)) <= TRACKING_BAND_PCT)
    lag = float(t[inside[0]] - t[0]) if inside.size else None
    use = ~np.isnan(err) & (t >= t[0] + (lag or 0.0))
    e = err[use]
    if e.size == 0:
        return {"lag_s": lag, "mean_error_pct": None, "mean_abs_error_pct": None,
                "max_abs_error_pct": None, "samples": 0,
                "stopped_s": float(np.sum(~moving[1:] * np.diff(t)))}
    return {"lag_s": lag, "mean_error_pct": float(e.mean()),
            "mean_abs_error_pct": float(np.abs(e).mean()),
            "max_abs_error_pct": float(np.abs(e).max()), "samples": int(e.size),
            "stopped_s": float(np.sum(~moving[1:] * np.diff(t)))}
