"""The HTML report's plots (inline SVG): calibration scatter with fit and residuals,
measured vs weighed, θ per run, and flow vs time per catch from the cycle log.

Cycle-log columns used (when present): ``t_s`` [s, engine clock = the points'
``t_start_s``/``t_end_s``], ``flow_g_min``, ``target_flow_g_min`` [g/min per motor],
``shaft_speed_rpm``, ``voltage_v``. Long traces are decimated (every k-th row) to at most
``MAX_TRACE_POINTS`` so the file stays small; decimation is deterministic.
"""

from __future__ import annotations

import math
from typing import Any

from app.i18n import _
from app.reports import identify as _identify
from app.reports.compare import compare_plots
from app.reports.model import Report
from app.reports.svg import Series, chart

__all__ = ["plots", "MAX_TRACE_POINTS"]

MAX_TRACE_POINTS = 600
_PER_CATCH_POINTS = 150
_MARGIN_BEFORE_S, _MARGIN_AFTER_S = 10.0, 5.0


def _data(report: Report, kind: str) -> list[dict[str, Any]]:
    return [p["data"] for p in report.points
            if isinstance(p["data"], dict) and p["data"].get("type") == kind]


def _decimate(rows: list[dict[str, Any]], limit: int) -> list[dict[str, Any]]:
    step = max(1, math.ceil(len(rows) / limit))
    return rows[::step]


def _column(rows: list[dict[str, Any]], key: str) -> bool:
    return any(r.get(key) is not None for r in rows)


def _speed(report: Report) -> list[str]:
    s = report.summary
    pts = [p for p in s.get("points") or [] if p.get("speed_rpm") is not None]
    series = [Series(_("measured"), [(p["voltage_v"], p["speed_rpm"]) for p in pts], "scatter")]
    if s.get("slope") is not None and pts:
        vs = [p["voltage_v"] for p in pts]
        lo, hi = min(vs), max(vs)
        series.append(Series(_("fit n = {slope:.3f} Vc {intercept:+.2f}").format(
                                 slope=s["slope"], intercept=s["intercept"]),
                             [(lo, s["slope"] * lo + s["intercept"]),
                              (hi, s["slope"] * hi + s["intercept"])], dashed=True))
    out = [chart(_("Shaft speed against control voltage"), _("control voltage Vc [V]"),
                 _("shaft speed [r/min]"), series)]
    res = [(p["voltage_v"], p["residual_rpm"]) for p in pts if p.get("residual_rpm") is not None]
    if res:
        out.append(chart(_("Residuals of the n(Vc) fit"), _("control voltage Vc [V]"),
                         _("residual [r/min]"), [Series(_("residual"), res, "scatter")],
                         hlines=[(0.0, "0")], y_zero=True))
    return out


def _discharge(report: Report) -> list[str]:
    s, pts = report.summary, _data(report, "discharge")
    gates = sorted({p["gate_mm"] for p in pts})
    series = [Series(_("gate {gate_mm:g} mm").format(gate_mm=g),
                     [(p["speed_rpm"], p["flow_g_min"]) for p in pts if p["gate_mm"] == g],
                     "scatter") for g in gates]
    if s.get("coef_n") is not None and pts:
        ns = [p["speed_rpm"] for p in pts]
        lo, hi = min(ns), max(ns)
        for i, g in enumerate(gates):
            f = [(n, s["intercept"] + s["coef_n"] * n + s["coef_l"] * g) for n in (lo, hi)]
            series.append(Series(_("fit at {gate_mm:g} mm").format(gate_mm=g), f, dashed=True,
                                 color=("#1f77b4", "#d62728", "#2ca02c", "#9467bd")[i % 4]))
    out = [chart(_("Discharge against shaft speed"), _("shaft speed [r/min]"),
                 _("flow [g/min]"), series)]
    rows = s.get("points") or []
    res = [(r["speed_rpm"], r["residual_g_min"]) for r in rows
           if r.get("residual_g_min") is not None]
    if res:
        out.append(chart(_("Residuals of the q(n, L) fit"), _("shaft speed [r/min]"),
                         _("residual [g/min]"), [Series(_("residual"), res, "scatter")],
                         hlines=[(0.0, "0")], y_zero=True))
    return out


def _flowmeter(report: Report) -> list[str]:
    pts = [p for p in _data(report, "flowmeter") if p.get("measured_g") is not None]
    if not pts:
        return []
    both = [v for p in pts for v in (p["measured_g"], p["weighed_g"])]
    lo, hi = min(both), max(both)
    out = [chart(_("Hall-derived (measured) against weighed mass"), _("weighed [g]"),
                 _("measured [g]"),
                 [Series(_("runs"), [(p["weighed_g"], p["measured_g"]) for p in pts], "scatter"),
                  Series(_("measured = weighed"), [(lo, lo), (hi, hi)], dashed=True)])]
    limit = report.summary.get("error_limit_pct", report.options.error_limit_pct)
    out.append(chart(_("Error against shaft speed"), _("shaft speed (G5) [r/min]"),
                     _("error [%]"),
                     [Series(_("error"), [(p["speed_rpm"], p["error_pct"]) for p in pts],
                             "scatter")],
                     hlines=[(limit, _("limit {limit:g} %").format(limit=limit))], y_zero=True))
    return out


def _constant(report: Report) -> list[str]:
    pts = _data(report, "constant_speed")
    if not pts:
        return []
    targets = sorted({p["target_g_min"] for p in pts})
    series = [Series(f"{q:g} g/min", [(p["speed_kmh"], p["theta_pct"]) for p in pts
                                      if p["target_g_min"] == q], "scatter") for q in targets]
    limit = (report.summary.get("limits") or {}).get("theta_min_pct",
                                                     report.options.theta_min_pct)
    return [chart(_("Precision θ of every run"), _("simulated ground speed [km/h]"), _("θ [%]"),
                  series, hlines=[(limit, _("limit {limit:g} %").format(limit=limit))])]


def _traces(report: Report) -> list[str]:
    rows = report.log_rows
    if not rows or not _column(rows, "t_s"):
        return []
    windows = [(p["data"]["t_start_s"], p["data"]["t_end_s"], p) for p in report.points
               if isinstance(p["data"], dict) and p["data"].get("t_start_s") is not None
               and p["data"].get("type") not in ("speed", "catch")]
    out = []
    if _column(rows, "flow_g_min"):
        trace = _decimate(rows, MAX_TRACE_POINTS)
        series = [Series(_("flow (Hall, G4)"), [(r["t_s"], r.get("flow_g_min")) for r in trace])]
        if _column(rows, "target_flow_g_min"):
            series.append(Series(_("target flow"), [(r["t_s"], r.get("target_flow_g_min"))
                                                 for r in trace], dashed=True))
        out.append(chart(_("Flow against time (whole run; catches shaded)"), _("time [s]"),
                         _("flow per motor [g/min]"), series,
                         shade=[(a, b) for a, b, _point in windows]))
    if _column(rows, "shaft_speed_rpm"):
        trace = _decimate(rows, MAX_TRACE_POINTS)
        series = [Series(_("shaft speed"), [(r["t_s"], r.get("shaft_speed_rpm")) for r in trace])]
        out.append(chart(_("Shaft speed against time (whole run)"), _("time [s]"),
                         _("shaft speed [r/min]"), series,
                         shade=[(a, b) for a, b, _point in windows]))
    if not _column(rows, "flow_g_min"):
        return out
    for a, b, p in windows:
        cut = [r for r in rows if a - _MARGIN_BEFORE_S <= r["t_s"] <= b + _MARGIN_AFTER_S]
        if not cut:
            continue
        cut = _decimate(cut, _PER_CATCH_POINTS)
        series = [Series(_("flow"), [(r["t_s"], r.get("flow_g_min")) for r in cut])]
        if _column(cut, "target_flow_g_min"):
            series.append(Series(_("target"), [(r["t_s"], r.get("target_flow_g_min"))
                                                 for r in cut],
                                 dashed=True))
        out.append(chart(_("{point_key} #{repetition}: flow during the catch").format(
                             point_key=p["point_key"], repetition=p["repetition"]),
                         _("time [s]"), _("flow [g/min]"), series, shade=[(a, b)], width=520,
                         height=220))
    return out


def _sequence(report: Report) -> list[str]:
    """Shaft speed (measured, true, target) and the ground speed fed to auto mode over
    the whole run, each step shaded."""
    rows = report.log_rows
    if not rows or not _column(rows, "t_s"):
        return []
    steps = [p["data"] for p in report.points if isinstance(p["data"], dict)
             and p["data"].get("type") == "sequence_step"
             and p["data"].get("step_start_s") is not None]
    shade = [(d["step_start_s"], d["step_end_s"]) for d in steps]
    trace = _decimate(rows, MAX_TRACE_POINTS)
    if not _column(rows, "shaft_speed_rpm"):  # the liquid rig: the line flow
        if not _column(rows, "flow_m3_h"):
            return []
        flow = [Series(_("flowmeter"), [(r["t_s"], r.get("flow_m3_h")) for r in trace])]
        if _column(rows, "target_flow_m3_h"):
            flow.append(Series(_("target"), [(r["t_s"], r.get("target_flow_m3_h"))
                                          for r in trace], dashed=True))
        return [chart(_("Sequence: line flow against time (steps shaded)"), _("time [s]"),
                      _("flow [m³/h]"), flow, shade=shade)]
    series = [Series(_("measured (Hall)"), [(r["t_s"], r.get("shaft_speed_rpm")) for r in trace])]
    if _column(rows, "true_shaft_speed_rpm"):
        series.append(Series(_("true (simulator)"), [(r["t_s"], r.get("true_shaft_speed_rpm"))
                                                  for r in trace]))
    if _column(rows, "target_speed_rpm"):
        series.append(Series(_("target"), [(r["t_s"], r.get("target_speed_rpm"))
                                            for r in trace],
                             dashed=True))
    out = [chart(_("Sequence: shaft speed against time (steps shaded)"), _("time [s]"),
                 _("shaft speed [r/min]"), series, shade=shade)]
    if any(d.get("speed_trace") or d.get("speed_kmh") for d in steps) \
            and _column(rows, "speed_kmh"):
        out.append(chart(_("Ground speed fed to auto mode"), _("time [s]"),
                         _("ground speed [km/h]"),
                         [Series(_("ground speed"), [(r["t_s"], r.get("speed_kmh"))
                                                  for r in trace])], shade=shade, y_zero=True))
    return out


def plots(report: Report) -> list[str]:
    """The report's SVG charts, procedure plots first, then the cycle-log traces."""
    own = {"calibrate-speed": _speed, "calibrate-discharge": _discharge,
           "flowmeter-accuracy": _flowmeter, "constant-speed": _constant,
           "commission": lambda _report: [], "identify": _identify.plots,
           "sequence": _sequence, "compare-bench": compare_plots}[report.kind](report)
    return own + _traces(report)
