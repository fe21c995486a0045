"""Saving a new calibration and activating it only after a confirmed diff.

Stored form (``Store.save_calibration``; the engine rebuilds the live calibration with
:func:`apply_coefficients` from the active ``speed`` and ``discharge`` rows):

* kind ``speed``: ``{"slope_rpm_per_v", "intercept_rpm", "r2", "stop_voltage_v"}`` (G3
  and the stop threshold [V]);
* kind ``discharge``: ``{"c0_g_min", "cn_g_min_per_rpm", "cl_g_min_per_mm", "r2"}`` (G4).

``data`` holds the run id, the points, residuals and fit statistics. A saved calibration
is *not* active: :func:`save_and_activate` first asks for an override reason when the fit
failed a check, saves a new version, then shows :func:`calibration_diff` and activates
only on an ``activate`` input with ``{"activate": true}``. Re-entered after a restart it
finds the version already saved for the run and does not save it twice. The activate
request's ``proposed`` also carries ``fit`` (:func:`fit_plot`): the measured points with
their fitted values and residuals, which the TUI draws.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from app.engine.procedures._text import joined
from app.engine.procedures.base import InputRequest, Steps
from control.calibration import Calibration, DischargeFit, LinearFit, OutOfRange, SpeedFit
from control.text import Msg, text_of

if TYPE_CHECKING:
    from app.engine.procedures.procedure import Procedure

__all__ = ["SPEED_KIND", "DISCHARGE_KIND", "apply_coefficients", "calibration_diff",
           "save_and_activate", "check_reason", "check_activate", "flag_outliers", "fit_plot"]

SPEED_KIND = "speed"
DISCHARGE_KIND = "discharge"
_MAX_REASON = 500

# (coefficient, unit, getter) rows of the diff, in display order.
_ROWS = (
    ("slope_rpm_per_v", "r/min/V", lambda c: c.speed.slope_rpm_per_v),
    ("intercept_rpm", "r/min", lambda c: c.speed.intercept_rpm),
    ("speed_r2", "1", lambda c: c.speed.r2),
    ("stop_voltage_v", "V", lambda c: c.stop_voltage_v),
    ("max_voltage_v", "V", lambda c: c.max_voltage_v),
    ("c0_g_min", "g/min", lambda c: c.discharge.c0_g_min),
    ("cn_g_min_per_rpm", "g/min/(r/min)", lambda c: c.discharge.cn_g_min_per_rpm),
    ("cl_g_min_per_mm", "g/min/mm", lambda c: c.discharge.cl_g_min_per_mm),
    ("discharge_r2", "1", lambda c: c.discharge.r2),
)


def flag_outliers(fit: LinearFit, threshold: float, min_abs_residual: float
                  ) -> tuple[list[float], list[bool]]:
    """Externally studentised residuals and the outlier flags of a fit.

    Decision: ``fit.standardised_residuals`` are *internally* studentised, which can never
    exceed ``sqrt(n - p)`` (2.45 for the 8 points and 2 coefficients of G Table 1), so a
    2.5 threshold would never fire. The external form
    ``t = r * sqrt((d - 1) / (d - r^2))`` (``d = n - p``) is unbounded. A point is an
    outlier when ``|t| > threshold`` *and* ``|residual| > min_abs_residual`` (the unit of
    y): with a near-exact fit any point is "outlying" by a noise-level amount.
    """
    d = fit.n_points - len(fit.coef)
    t_values, flags = [], []
    for r, e in zip(fit.standardised_residuals, fit.residuals, strict=True):
        if d < 2:
            t = 0.0
        elif d - r * r <= 1e-12:
            t = math.copysign(math.inf, r) if r else 0.0
        else:
            t = r * math.sqrt((d - 1) / (d - r * r))
        t_values.append(t)
        flags.append(abs(t) > threshold and abs(e) > min_abs_residual)
    return t_values, flags


Column = tuple[str, str, str]
"""A summary row's ``(key, label, unit)``, e.g. ``("voltage_v", "control voltage Vc", "V")``."""


def fit_plot(rows: list[dict[str, Any]], *, x: Column, y: Column, fitted: str, residual: str,
             r2: float, group: Column | None = None) -> dict[str, Any]:
    """The fit as the TUI draws it, from a summary's ``points`` rows (plain JSON values).

    Returns ``{"x"|"y"|"group": {"label", "unit"} (group None without one), "r2",
    "points": [{"x", "y", "fitted", "residual", "outlier", "group"}]}``; ``fitted`` and
    ``residual`` are ``None`` for a point the fit left out (a motor that did not turn).
    """
    def axis(column: Column | None) -> dict[str, str] | None:
        return None if column is None else {"label": column[1], "unit": column[2]}

    points = [{"x": r[x[0]], "y": r[y[0]], "fitted": r[fitted], "residual": r[residual],
               "outlier": bool(r.get("outlier")), "group": r[group[0]] if group else None}
              for r in rows]
    return {"x": axis(x), "y": axis(y), "group": axis(group), "r2": float(r2),
            "points": points}


def _num(kind: str, coefficients: Mapping[str, Any], name: str) -> float:
    value = coefficients.get(name)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(Msg("{kind} calibration coefficient {name} must be a number, got "
                             "{value!r}",
                             kind=kind, name=name, value=value))
    return float(value)


def apply_coefficients(base: Calibration, kind: str, coefficients: Mapping[str, Any],
                       version: str | None = None) -> Calibration:
    """``base`` with the stored ``coefficients`` of ``kind`` (speed | discharge) applied."""
    if kind == SPEED_KIND:
        speed = SpeedFit(_num(kind, coefficients, "slope_rpm_per_v"),
                         _num(kind, coefficients, "intercept_rpm"),
                         _num(kind, coefficients, "r2"))
        return dataclasses.replace(base, speed=speed, version=version or base.version,
                                   stop_voltage_v=_num(kind, coefficients, "stop_voltage_v"))
    if kind == DISCHARGE_KIND:
        discharge = DischargeFit(_num(kind, coefficients, "c0_g_min"),
                                 _num(kind, coefficients, "cn_g_min_per_rpm"),
                                 _num(kind, coefficients, "cl_g_min_per_mm"),
                                 _num(kind, coefficients, "r2"))
        return dataclasses.replace(base, discharge=discharge, version=version or base.version)
    raise ValueError(Msg("kind must be {SPEED_KIND!r} or {DISCHARGE_KIND!r}, got {kind!r}",
                         SPEED_KIND=SPEED_KIND, DISCHARGE_KIND=DISCHARGE_KIND, kind=kind))


def _operating_point(cal: Calibration, flow_g_min: float, gate_mm: float) -> dict[str, Any]:
    try:
        reach = cal.check_reachable_flow(flow_g_min, gate_mm)
        return {"speed_rpm": reach.speed_rpm, "voltage_v": reach.voltage_v,
                "reachable": True, "reason": None}
    except OutOfRange as exc:
        return {"speed_rpm": exc.needed_rpm, "voltage_v": exc.needed_voltage_v,
                "reachable": False, "reason": text_of(exc)}


def calibration_diff(old: Calibration, new: Calibration, at_flow_g_min: float,
                     gate_mm: float) -> dict[str, Any]:
    """Side-by-side comparison of two calibrations, and what it means at a target.

    ``at_flow_g_min`` [g/min per motor] and ``gate_mm`` [mm] are the current target.
    Returns ``{"coefficients": [{name, unit, old, new, change, change_pct}], "at":
    {flow_g_min, gate_mm}, "old": {speed_rpm, voltage_v, reachable, reason}, "new": {...},
    "delivered_with_old_g_min", "delivered_error_pct", "range": {"old"|"new": {min_speed_rpm,
    max_speed_rpm, min_flow_g_min, max_flow_g_min}}}``. ``delivered_with_old_g_min`` is
    what the rig delivers, if the new calibration is right, at the voltage the old one
    commands for the target (``None`` if that voltage is out of range) -- the error the
    old settings make, in g/min and % of the target.
    """
    for cal, name in ((old, "old"), (new, "new")):
        if not isinstance(cal, Calibration):
            raise ValueError(Msg("{name} must be a Calibration, got {type_name}",
                                 name=name, type_name=type(cal).__name__))
    if isinstance(at_flow_g_min, bool) or not isinstance(at_flow_g_min, (int, float)) \
            or not at_flow_g_min > 0:
        raise ValueError(Msg("at_flow_g_min must be > 0 g/min, got {at_flow_g_min!r}",
                             at_flow_g_min=at_flow_g_min))
    if isinstance(gate_mm, bool) or not isinstance(gate_mm, (int, float)) or not gate_mm > 0:
        raise ValueError(Msg("gate_mm must be > 0 mm, got {gate_mm!r}", gate_mm=gate_mm))
    rows = []
    for name, unit, get in _ROWS:
        a, b = float(get(old)), float(get(new))
        rows.append({"name": name, "unit": unit, "old": a, "new": b, "change": b - a,
                     "change_pct": (b - a) / abs(a) * 100.0 if a else None})
    at_old = _operating_point(old, at_flow_g_min, gate_mm)
    at_new = _operating_point(new, at_flow_g_min, gate_mm)
    delivered = None
    if 0.0 <= at_old["voltage_v"] <= new.max_voltage_v:
        n = new.speed_for_voltage_rpm(at_old["voltage_v"])
        delivered = new.flow_for_speed_g_min(n, gate_mm)
    ranges = {}
    for label, cal in (("old", old), ("new", new)):
        ranges[label] = {"min_speed_rpm": cal.min_speed_rpm, "max_speed_rpm": cal.max_speed_rpm,
                         "min_flow_g_min": cal.flow_for_speed_g_min(cal.min_speed_rpm, gate_mm),
                         "max_flow_g_min": cal.flow_for_speed_g_min(cal.max_speed_rpm, gate_mm)}
    return {"coefficients": rows, "at": {"flow_g_min": float(at_flow_g_min),
                                         "gate_mm": float(gate_mm)},
            "old": at_old, "new": at_new, "delivered_with_old_g_min": delivered,
            "delivered_error_pct": (None if delivered is None
                                    else (delivered - at_flow_g_min) / at_flow_g_min * 100.0),
            "range": ranges}


def check_reason(data: Mapping[str, Any]) -> str:
    """The ``override`` input's ``reason``: a non-empty single line of <= 500 characters."""
    unknown = sorted(set(data) - {"reason"})
    if unknown:
        raise ValueError(Msg("override input has unknown field {name!r}; allowed: reason",
                             name=unknown[0]))
    reason = data.get("reason")
    if not isinstance(reason, str) or not reason.strip():
        raise ValueError(Msg("reason must be a non-empty text explaining the override, got "
                             "{reason!r}",
                             reason=reason))
    if "\n" in reason or "\r" in reason or len(reason) > _MAX_REASON:
        raise ValueError(Msg("reason must be a single line of at most {max_chars} characters",
                             max_chars=_MAX_REASON))
    return reason.strip()


def check_activate(data: Mapping[str, Any]) -> bool:
    unknown = sorted(set(data) - {"activate"})
    if unknown:
        raise ValueError(Msg("activate input has unknown field {name!r}; allowed: activate",
                             name=unknown[0]))
    value = data.get("activate")
    if not isinstance(value, bool):
        raise ValueError(Msg("activate must be true or false, got {value!r}", value=value))
    return value


def _check_repeat(data: Mapping[str, Any]) -> None:
    """The ``repeat`` input takes no fields (it repeats every outlier point)."""
    if data:
        raise ValueError(Msg("repeat input has unknown field {name!r}; it takes none",
                             name=sorted(data)[0]))


def save_and_activate(proc: Procedure, *, kind: str, coefficients: dict[str, Any],
                      data: dict[str, Any], r2: float, problems: list[str],
                      new: Calibration, at_flow_g_min: float, gate_mm: float,
                      plot: dict[str, Any] | None = None,
                      repeatable: list[str] | None = None) -> Steps:
    """Override (if ``problems``), save, confirm the diff, activate; returns
    ``{"calibration_version", "activated", "override_reason"}``. ``plot``
    (:func:`fit_plot`) goes with the diff as ``fit``. ``repeatable``: point keys (the
    outliers) the operator may choose to catch and weigh again instead of overriding
    (input ``repeat``); the result is then ``{"repeat": [keys]}`` and nothing is saved."""
    store, run_id = proc.store, proc.run_id
    saved = [c for c in store.calibrations(kind)
             if isinstance(c.data, dict) and c.data.get("run_id") == run_id]
    reason = saved[0].override_reason if saved else None
    if problems and not saved:
        text = joined(problems)
        proc._set_step(Msg("fit needs an override to be saved"))
        proc._emit("warning", text)
        accepts: tuple[str, ...] = ("override", "repeat") if repeatable else ("override",)
        if repeatable:
            prompt = Msg("{problems}. Saving needs an override with a reason (or abort to "
                         "discard); or repeat the point(s) {points}: catch and weigh again",
                         problems=text, points=", ".join(repeatable))
        else:
            prompt = Msg("{problems}. Saving needs an override with a reason (or abort to "
                         "discard)", problems=text)

        def validate(kind_in: str, fields: Mapping[str, Any]) -> None:
            """Reject a bad input in submit_input (nothing is committed here)."""
            if kind_in == "repeat":
                _check_repeat(fields)
            else:
                check_reason(fields)

        kind_given, body = yield from proc._ask(
            InputRequest(accepts, prompt, proposed={"problems": problems,
                                                    "repeatable": repeatable or []}),
            validate)
        if kind_given == "repeat":
            return {"repeat": list(repeatable or [])}
        reason = check_reason(body)
    if saved:
        version = saved[0].version
    else:
        version = store.save_calibration(kind, coefficients, {**data, "run_id": run_id},
                                         r2=r2, note=Msg("{procedure} run {run_id}",
                                                         procedure=proc.name, run_id=run_id),
                                         override_reason=reason)
    activated = store.calibration(version).active
    if not activated:
        diff = calibration_diff(proc.ctx.calibration, new, at_flow_g_min, gate_mm)
        diff["version"] = version
        if plot is not None:
            diff["fit"] = plot
        proc._set_step(Msg("calibration version {version} saved: activate it?",
                           version=version))
        _, body = yield from proc._ask(
            InputRequest(("activate",), Msg("Calibration saved as version {version} (not "
                                            "active). Compare old and new, then activate it "
                                            "or keep the current one", version=version),
                         proposed=diff),
            lambda k, d: (check_activate(d), None)[1])
        if check_activate(body):
            proc.ctx.activate_calibration(version)
            activated = True
    return {"calibration_version": version, "activated": activated, "override_reason": reason}
