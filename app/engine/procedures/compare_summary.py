"""``compare-bench``'s arithmetic: the controllers, the step metrics of one row, the
summary and the verdict table (no engine, no I/O: the report rebuilds it from points).

Metrics of a row (one controller, one case = a step from rest to one target) are those of
``fertibench simulate --json`` (:data:`METRIC_KEYS`, :func:`control.metrics.step_metrics`
from 0 to the target, ``band`` of the options, default 2 %), computed twice:

* ``metrics`` -- on the **measured** signal the controller sees: the Hall edge-period
  speed (G5) on the granular rig, 0 until the first edge after the step; the
  flowmeter's reading on the liquid rig;
* ``truth_metrics`` -- on the simulator's **truth** (the true shaft speed / the true
  line flow); ``None`` on a real bench, which has no truth.

``j`` is the granular paper's fitness J (G8, :func:`control.metrics.granular_fitness_j`)
on the granular rig and the liquid paper's ITAE (L31, :func:`control.metrics.liquid_itae`)
on the liquid rig, as in ``simulate``.

Verdict (decision, stated in the summary as ``criterion``): per case the best controller
is the one with the lowest ITAE (∫ t·|e| dt over the hold), on the truth when there is one,
else on the measured signal; a response that does not settle in the band within the
hold ranks after every one that does. Overall: the controller with the most per-case
wins; a tie goes to the lower mean rank over the cases.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from control.metrics import granular_fitness_j, liquid_itae, step_metrics

__all__ = ["CONTROLLERS", "DEFAULT_CONTROLLERS", "METRIC_KEYS", "CRITERION",
           "CONTROLLER_SETTINGS", "DESCRIPTIONS", "row_metrics", "decimate", "summarize_compare", "verdict",
           "case_label", "UNITS", "LIQUID_PLANT_NOTE"]

#: The metric keys of ``fertibench simulate --json`` (app.commands.simulate.METRIC_KEYS).
METRIC_KEYS = ("rise_time_s", "peak_time_s", "settling_time_s", "overshoot_pct",
               "steady_state_error", "iae", "itae", "itse", "j")

#: Controller names per rig -> (config ``controller.kind``, ``schedule_preset``).
CONTROLLER_SETTINGS: dict[str, dict[str, tuple[str, str]]] = {
    "granular": {
        # one PID with the runtime gains [controller] kp, ki_per_s, kd_s
        "pid": ("pid", ""),
        # G Table 2 as printed (kind segmented, schedule_preset paper-table2)
        "paper-table2": ("segmented", "paper-table2"),
        # the tuned schedule: the store's active version, else schedule_file, else the
        # built-in HALL_DEFAULT (app.engine.service.resolve_schedule)
        "predictive": ("predictive", ""),
    },
    "liquid": {
        "pid": ("pid", ""),  # incremental PID, Cohen-Coon gains from the formula (L9)
        # the fair baseline: positional, derivative on the measurement (issue 15)
        "pid-positional": ("pid-positional", ""),
        "bp-pid": ("bp-pid", ""),
        "ba-bp-pid": ("ba-bp-pid", ""),
    },
}
#: What each compared controller is, for the tables.
DESCRIPTIONS: dict[str, dict[str, str]] = {
    "granular": {"pid": "one PID on the edge-period speed, the runtime gains",
                 "paper-table2": "G Table 2's schedule as printed (segmented PID)",
                 "predictive": "the tuned Hall-predictive schedule"},
    "liquid": {"pid": "incremental PID, Cohen-Coon gains from the formula (L9)",
               "pid-positional": "positional PID, derivative on the measurement, "
                                 "conditional integration, the same Cohen-Coon gains",
               "bp-pid": "BP-PID from random initial weights (simulator seed)",
               "ba-bp-pid": "BP-PID from the bat algorithm's initial weights (seed)"},
}
CONTROLLERS: dict[str, tuple[str, ...]] = {rig: tuple(c) for rig, c in
                                           CONTROLLER_SETTINGS.items()}
DEFAULT_CONTROLLERS = CONTROLLERS
UNITS = {"granular": "r/min", "liquid": "m³/h"}

CRITERION = ("best per case: lowest ITAE (∫ t·|e| dt over the hold) on the simulator's "
             "truth (on the measured signal where there is no truth); a response that "
             "does not settle in the band within the hold ranks after every one that "
             "does. Overall: most per-case wins, a tie to the lower mean rank")

LIQUID_PLANT_NOTE = ("control.plants.LiquidLine, K = 1, T = 3.63 s, dead time τ = "
                     "6 s -- the identified plant of L1; the liquid paper's simulation "
                     "section (L §4) uses τ = 11 s at a 1 ms sample, which this bench does "
                     "not: its controller runs at the engine's sample time")


def case_label(target: float, rig: str) -> str:
    """``50 r/min`` / ``0.3 m³/h``."""
    return f"{target:g} {UNITS[rig]}"


def row_metrics(t_s: Sequence[float], y: Sequence[float], target: float, rig: str,
                band: float) -> dict[str, float | None]:
    """The :data:`METRIC_KEYS` of one response ``y`` [r/min or m³/h] sampled at ``t_s``
    [s from the step], a step from 0 to ``target``."""
    t, yy = np.asarray(t_s, float), np.asarray(y, float)
    m: dict[str, Any] = step_metrics(t, yy, target, band=band, initial=0.0).to_dict()
    if rig == "granular":
        m["j"] = granular_fitness_j(t, yy, target, band=band, initial=0.0)
    else:
        period = float(np.median(np.diff(t)))
        m["j"] = liquid_itae(target - yy, period)
    return {k: (None if m[k] is None else float(m[k])) for k in METRIC_KEYS}


def decimate(values: Sequence[float | None], step: int, digits: int = 4) -> list[float | None]:
    """Every ``step``-th value, rounded to ``digits`` (a plot trace, not the metrics)."""
    return [None if x is None else round(float(x), digits) for x in values[::step]]


def _score(row: dict[str, Any]) -> tuple[int, float] | None:
    m = row.get("truth_metrics") or row.get("metrics")
    if not m or m.get("itae") is None:
        return None
    return (0 if m.get("settling_time_s") is not None else 1, float(m["itae"]))


def verdict(rows: list[dict[str, Any]], controllers: Sequence[str],
            cases: Sequence[float], rig: str) -> dict[str, Any]:
    """``{criterion, per_case: [{case, target, best, basis, ranking}], overall, wins}``;
    ``best`` None for a case no controller could run (unreachable)."""
    per_case, wins = [], {c: 0 for c in controllers}
    ranks: dict[str, list[int]] = {c: [] for c in controllers}
    for target in cases:
        scored = []
        for r in rows:
            if r["target"] == target and r["controller"] in wins:
                s = _score(r)
                if s is not None:
                    scored.append((s, controllers.index(r["controller"]), r))
        scored.sort(key=lambda x: (x[0], x[1]))
        ranking = [r["controller"] for _, _, r in scored]
        for i, name in enumerate(ranking):
            ranks[name].append(i + 1)
        best = ranking[0] if ranking else None
        if best is not None:
            wins[best] += 1
        basis = None
        if scored:
            basis = "truth" if scored[0][2].get("truth_metrics") else "measured"
        per_case.append({"case": case_label(target, rig), "target": target, "best": best,
                         "basis": basis, "ranking": ranking})
    ran = [c for c in controllers if ranks[c]]
    overall = min(ran, key=lambda c: (-wins[c], sum(ranks[c]) / len(ranks[c]),
                                      controllers.index(c))) if ran else None
    return {"criterion": CRITERION, "per_case": per_case, "overall": overall, "wins": wins}


def summarize_compare(points: list[dict[str, Any]], controllers: Sequence[str],
                      cases: Sequence[float], rig: str, band: float) -> dict[str, Any]:
    """Keys: ``rig``, ``unit``, ``band``, ``controllers``, ``cases``, ``rows``
    [{controller, case, target, kind, metrics, truth_metrics, unreachable}], ``verdict``
    (:func:`verdict`), ``plant`` (liquid: which dead time), ``rows_missing``, ``passed``
    (every planned row done and at least one case ran)."""
    pts = [p for p in points if p.get("type") == "compare_step"]
    order = {(c, t): i for i, (c, t) in enumerate((c, t) for c in controllers for t in cases)}
    pts.sort(key=lambda p: order.get((p["controller"], p["target"]), len(order)))
    rows = [{"controller": p["controller"], "case": p["case"], "target": p["target"],
             "kind": p.get("kind"), "metrics": p.get("metrics"),
             "truth_metrics": p.get("truth_metrics"), "unreachable": p.get("unreachable")}
            for p in pts]
    missing = len(order) - len(rows)
    ran = any(r["metrics"] is not None for r in rows)
    return {"rig": rig, "unit": UNITS[rig], "band": band, "controllers": list(controllers),
            "cases": list(cases), "rows": rows,
            "verdict": verdict(rows, list(controllers), list(cases), rig),
            "plant": LIQUID_PLANT_NOTE if rig == "liquid" else None,
            "rows_missing": missing, "passed": missing == 0 and ran}
