"""Liquid-rig back end of ``fertibench simulate / tune / compare --rig liquid``.

This module has no subcommand of its own: the granular commands call these functions
for ``--rig liquid`` and print the JSON-ready dicts they return. (``app.cli`` calls
``register`` on every module of :mod:`app.commands`, hence the no-op below.)

Controllers (L §2, all on the sampled exact-delay line of :mod:`control.liquid_loop`):

* ``pid`` -- incremental PID (L7-8) with Cohen-Coon gains from the formula (L9), or the
  per-second ``kp``/``ki``/``kd`` given (explicit gains replace Cohen-Coon entirely:
  an omitted one is 0);
* ``pid-positional`` -- the fair baseline: positional PID (:class:`control.pid.PID`,
  derivative on the measurement, conditional integration) with the same gains as
  ``pid`` (:func:`control.liquid_loop.simulate_positional_pid`); the incremental form's
  clamp cancels its proportional action after the derivative kick, which inflates
  BA-BP-PID's lead over it;
* ``bp-pid`` -- BP-PID (L10-23) from random initial weights, uniform [-1, 1], drawn
  from ``numpy.random.default_rng(seed)``;
* ``ba-bp-pid`` -- BP-PID from the initial weights found by the bat algorithm
  (L24-31) with ``seed``. **Tuning setpoints**: the fitness is the ITAE summed over the
  paper's three setpoints 0.3, 0.6, 0.8 m^3/h (a network tuned at 0.6 alone does not
  reliably beat Cohen-Coon at 0.8), over a 50 s horizon (the paper's simulation
  length); one tuning per (seed, iterations, population, sample time) is cached for
  the process, so a comparison tunes once.

Metrics: :func:`control.metrics.step_metrics` with the 2 % band from 0 to the target,
plus ``j`` = the liquid paper's ITAE (L31, :func:`control.metrics.liquid_itae`).
``bound_s`` is the pump-limited minimum settling time
(:func:`control.liquid_loop.settling_bound_s`).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from control import _validate as v
from control.bat import BatResult, tune_ba_bp_pid
from control.bppid import random_weights, simulate_bp_pid_fast
from control.cohen_coon import PAPER_COHEN_COON, cohen_coon_for, ultimate_gain
from control.liquid_loop import (
    DEFAULT_SAMPLE_TIME_S,
    LiquidLoopResult,
    check_target,
    horizon_steps,
    settling_bound_s,
    simulate_pid_fast,
    simulate_positional_pid,
)
from control.metrics import liquid_itae, step_metrics
from control.pid import PIDGains
from control.plants import LiquidLine
from control.text import Msg

CONTROLLERS = ("pid", "pid-positional", "bp-pid", "ba-bp-pid")
#: Controllers whose gains are PID gains (Cohen-Coon by default, or --kp/--ki/--kd).
PID_CONTROLLERS = ("pid", "pid-positional")
METHODS = ("cohen-coon", "ba-bp")
#: The paper's rig setpoints [m^3/h] (L Tables 2-4); also the BA tuning setpoints.
SETPOINTS_M3_H = (0.3, 0.6, 0.8)
TUNING_HORIZON_S = 50.0
PLANT = LiquidLine()


# --------------------------------------------------------------------------- checks
def _choice(name: str, value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ValueError(Msg("{name} must be one of {choices}; got {value!r}",
                             name=name, choices=', '.join(allowed), value=value))
    return value


def _target(target_m3_h: float) -> float:
    return check_target(target_m3_h, PLANT)


def _tuning_horizon_s(sample_time_s: float) -> float:
    ts = v.positive("sample_time_s", sample_time_s)
    return max(2, round(TUNING_HORIZON_S / ts)) * ts


@lru_cache(maxsize=16)
def _tuned(seed: int, iterations: int, population: int, sample_time_s: float) -> BatResult:
    return tune_ba_bp_pid(seed, population=population, iterations=iterations,
                          horizon_s=_tuning_horizon_s(sample_time_s),
                          sample_time_s=sample_time_s, target_m3_h=SETPOINTS_M3_H)


def _tuned_checked(seed: int, iterations: int, population: int,
                   sample_time_s: float) -> BatResult:
    return _tuned(v.count("seed", seed, 0), v.count("iterations", iterations, 0),
                  v.count("population", population, 2),
                  v.positive("sample_time_s", sample_time_s))


# --------------------------------------------------------------------------- helpers
def _num(x) -> float | None:
    return None if x is None else float(x)


def _metrics(res: LiquidLoopResult) -> dict[str, float | None]:
    m = step_metrics(res.t_s, res.measured_m3_h, res.target_m3_h, band=0.02, initial=0.0)
    return {
        "rise_time_s": _num(m.rise_time_s),
        "peak_time_s": _num(m.peak_time_s),
        "settling_time_s": _num(m.settling_time_s),
        "overshoot_pct": _num(m.overshoot_pct),
        "steady_state_error": _num(m.steady_state_error),
        "iae": _num(m.iae),
        "itae": _num(m.itae),
        "itse": _num(m.itse),
        "j": liquid_itae(res.error, res.sample_time_s),
    }


def _gains_dict(kp: float, ki: float, kd: float) -> dict[str, float]:
    return {"kp": float(kp), "ki_per_s": float(ki), "kd_s": float(kd)}


def _pid_gains(kp, ki, kd) -> PIDGains:
    if kp is None and ki is None and kd is None:
        return cohen_coon_for(PLANT).gains
    return PIDGains(v.non_negative("kp", 0.0 if kp is None else kp),
                    v.non_negative("ki", 0.0 if ki is None else ki),
                    v.non_negative("kd", 0.0 if kd is None else kd))


def _run(controller: str, target: float, *, gains: PIDGains | None, sample_time_s: float,
         horizon_s: float, seed: int, iterations: int, population: int
         ) -> tuple[LiquidLoopResult, dict]:
    """One closed loop; returns the result and the controller description."""
    if controller == "pid":
        assert gains is not None, "controller 'pid' needs gains"
        res = simulate_pid_fast(gains, target, plant=PLANT, sample_time_s=sample_time_s,
                                horizon_s=horizon_s)
        return res, {"gains": gains.as_dict()}
    if controller == "pid-positional":
        assert gains is not None, "controller 'pid-positional' needs gains"
        res = simulate_positional_pid(gains, target, plant=PLANT, sample_time_s=sample_time_s,
                                      horizon_s=horizon_s)
        return res, {"gains": gains.as_dict(), "anti_windup": "conditional",
                     "derivative_on": "measurement"}
    if controller == "bp-pid":
        w = random_weights(np.random.default_rng(v.count("seed", seed, 0)))
        info: dict = {"initial_weights": "uniform [-1, 1]"}
    else:
        tuned = _tuned_checked(seed, iterations, population, sample_time_s)
        w = tuned.weights
        info = {"tuning": {"seed": tuned.seed, "iterations": tuned.iterations,
                           "population": tuned.population,
                           "targets_m3_h": list(tuned.targets_m3_h),
                           "horizon_s": tuned.horizon_s, "itae": tuned.itae}}
    res = simulate_bp_pid_fast(w, target, plant=PLANT, sample_time_s=sample_time_s,
                               horizon_s=horizon_s)
    assert res.gains_per_s is not None, "the BP-PID kernel records the gains"
    info["gains"] = _gains_dict(*res.gains_per_s[-1])
    info["gains_note"] = "per-second gains at the end of the run (learned online)"
    return res, info


# --------------------------------------------------------------------------- public API
def simulate(controller: str, target_m3_h: float, *, kp: float | None = None,
             ki: float | None = None, kd: float | None = None,
             sample_time_s: float = DEFAULT_SAMPLE_TIME_S, horizon_s: float = 60.0,
             seed: int = 0, iterations: int = 1000, population: int = 50) -> dict:
    """One step response 0 -> ``target_m3_h`` of ``controller`` on the liquid line.

    ``kp`` [-], ``ki`` [1/s], ``kd`` [s] (per second) only for ``pid`` and
    ``pid-positional``; ``seed``,
    ``iterations``, ``population`` for the BP controllers (``iterations`` and
    ``population`` are the bat algorithm's, used by ``ba-bp-pid``).
    """
    _choice("controller", controller, CONTROLLERS)
    target = _target(target_m3_h)
    horizon_steps(horizon_s, sample_time_s)
    if controller not in PID_CONTROLLERS:
        for name, value in (("kp", kp), ("ki", ki), ("kd", kd)):
            if value is not None:
                raise ValueError(Msg("{name} applies only to controllers 'pid' and "
                                     "'pid-positional', not {controller!r}",
                                     name=name, controller=controller))
    gains = _pid_gains(kp, ki, kd) if controller in PID_CONTROLLERS else None
    res, info = _run(controller, target, gains=gains, sample_time_s=sample_time_s,
                     horizon_s=horizon_s, seed=seed, iterations=iterations,
                     population=population)
    return {
        "rig": "liquid",
        "controller": controller,
        "target": target,
        "sample_time_s": float(sample_time_s),
        "horizon_s": float(horizon_s),
        "metrics": _metrics(res),
        "bound_s": settling_bound_s(target, plant=PLANT),
        **info,
        "trajectory": {"t_s": res.t_s.tolist(), "measured": res.measured_m3_h.tolist(),
                       "output": res.output_m3_h.tolist()},
    }


def tune(method: str, *, seed: int, iterations: int = 1000, population: int = 50,
         sample_time_s: float = DEFAULT_SAMPLE_TIME_S) -> dict:
    """Tuning of the liquid controllers: ``cohen-coon`` (formula + paper preset) or ``ba-bp``."""
    _choice("method", method, METHODS)
    seed = v.count("seed", seed, 0)
    if method == "cohen-coon":
        cc = cohen_coon_for(PLANT)
        ku, wu = ultimate_gain(PLANT.gain, PLANT.delay_s, PLANT.lag_s)
        return {
            "rig": "liquid", "method": method,
            "plant": {"gain": PLANT.gain, "delay_s": PLANT.delay_s, "lag_s": PLANT.lag_s},
            "formula": {"kp": cc.kp, "ti_s": cc.ti_s, "td_s": cc.td_s,
                        **{k: x for k, x in cc.gains.as_dict().items() if k != "kp"}},
            "paper_preset": {**PAPER_COHEN_COON.as_dict(),
                             "note": f"paper's printed gains: kp exceeds the ultimate gain "
                                     f"{ku:.3f}; unstable on the exact-delay plant"},
            "ultimate_gain": ku, "ultimate_frequency_rad_s": wu,
        }
    res = _tuned_checked(seed, iterations, population, sample_time_s)
    w = res.weights
    return {
        "rig": "liquid", "method": method, "seed": res.seed, "iterations": res.iterations,
        "population": res.population, "targets_m3_h": list(res.targets_m3_h),
        "horizon_s": res.horizon_s, "sample_time_s": res.sample_time_s,
        "itae": res.itae, "accepted_moves": res.accepted,
        "weights": {"w2": w[:20].reshape(5, 4).tolist(), "w3": w[20:].reshape(3, 5).tolist()},
        "weights_summary": {"count": int(w.size), "min": float(w.min()),
                            "max": float(w.max()), "mean_abs": float(np.abs(w).mean()),
                            "at_bound": int(np.sum(np.abs(w) >= 1.0))},
        "convergence": res.convergence.tolist(),
    }


def compare(*, seed: int, iterations: int = 1000, population: int = 50,
            sample_time_s: float = DEFAULT_SAMPLE_TIME_S, horizon_s: float = 60.0) -> dict:
    """PID (Cohen-Coon; incremental and positional) vs BP-PID vs BA-BP-PID at 0.3, 0.6,
    0.8 m^3/h on the same seed."""
    seed = v.count("seed", seed, 0)
    horizon_steps(horizon_s, sample_time_s)
    gains = cohen_coon_for(PLANT).gains
    rows = []
    for controller in CONTROLLERS:
        for target in SETPOINTS_M3_H:
            res, _ = _run(controller, target, gains=gains, sample_time_s=sample_time_s,
                          horizon_s=horizon_s, seed=seed, iterations=iterations,
                          population=population)
            metrics = _metrics(res)
            bound = settling_bound_s(target, plant=PLANT)
            settle = metrics["settling_time_s"]
            rows.append({"controller": controller, "target": target, "metrics": metrics,
                         "bound_s": bound,
                         "settling_over_bound": None if settle is None else settle / bound})
    return {"rig": "liquid", "seed": seed, "sample_time_s": float(sample_time_s),
            "horizon_s": float(horizon_s), "rows": rows}
