"""Per-procedure tables and summary lines shared by every report format.

A :class:`Table` has columns (key, label with unit, number format) and rows of raw
values; renderers format them with :func:`cell`. Summary items are (label, value, unit,
format) so JSON gets the raw value and the text formats the same rounded text.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from app.reports import identify as _identify
from app.reports.model import Report

__all__ = ["Column", "Table", "tables", "summary_items", "cell"]


@dataclass(frozen=True)
class Column:
    """``key`` in the row dicts, ``label`` (unit included) and a ``format`` spec."""

    key: str
    label: str
    format: str = ""


@dataclass(frozen=True)
class Table:
    title: str
    columns: list[Column]
    rows: list[dict[str, Any]]


def cell(value: Any, spec: str = "") -> str:
    """Display text of a value: ``–`` for none, yes/no for booleans, ``spec`` for numbers."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)) and spec:
        try:
            return format(value, spec)
        except ValueError:  # e.g. "d" for a float read back from JSON as 3.0
            return f"{value:.6g}"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _data(report: Report, kind: str) -> list[dict[str, Any]]:
    return [p["data"] for p in report.points
            if isinstance(p["data"], dict) and p["data"].get("type") == kind]


def _speed(report: Report) -> list[Table]:
    s = report.summary
    cols = [Column("voltage_v", "Vc [V]", ".2f"), Column("speed_rpm", "speed [r/min]", ".3f"),
            Column("source", "source"), Column("fitted_rpm", "fitted [r/min]", ".3f"),
            Column("residual_rpm", "residual [r/min]", "+.3f"), Column("settled", "settled"),
            Column("outlier", "outlier")]
    stop = [Column("voltage_v", "Vc [V]", ".2f"), Column("turned", "motor turned")]
    return [Table("n(Vc) points", cols, list(s.get("points") or [])),
            Table("Stop-threshold search", stop, list(s.get("stop_search") or []))]


def _discharge(report: Report) -> list[Table]:
    fits = report.summary.get("points") or []
    rows = []
    for i, d in enumerate(_data(report, "discharge")):
        f = fits[i] if i < len(fits) else {}
        rows.append({**d, "fitted_g_min": f.get("fitted_g_min"),
                     "residual_g_min": f.get("residual_g_min"), "outlier": f.get("outlier")})
    cols = [Column("gate_mm", "gate [mm]", "g"), Column("speed_target_rpm", "target [r/min]", "g"),
            Column("speed_rpm", "speed (G5) [r/min]", ".3f"), Column("catch_s", "catch [s]", ".1f"),
            Column("weighed_g", "weighed [g]", ".2f"), Column("flow_g_min", "flow [g/min]", ".2f"),
            Column("fitted_g_min", "fitted [g/min]", ".2f"),
            Column("residual_g_min", "residual [g/min]", "+.2f"), Column("outlier", "outlier"),
            Column("weight_source", "weight")]
    return [Table("Catches", cols, rows)]


def _flowmeter(report: Report) -> list[Table]:
    cols = [Column("speed", "speed [r/min]", "g"), Column("repetition", "rep.", "d"),
            Column("speed_rpm", "speed (G5) [r/min]", ".3f"), Column("catch_s", "catch [s]", ".1f"),
            Column("pulses", "pulses", "d"), Column("measured_g", "measured [g]", ".2f"),
            Column("weighed_g", "weighed [g]", ".2f"), Column("error_pct", "error [%]", ".2f"),
            Column("weight_source", "weight"), Column("note", "note")]
    stats = [Column("speed", "speed [r/min]", "g"), Column("n", "n", "d"),
             Column("flow_mean_g_min", "mean q [g/min]", ".2f"),
             Column("flow_sd_g_min", "SD [g/min]", ".3f"), Column("flow_cv_pct", "CV [%]", ".3f"),
             Column("error_mean_pct", "mean error [%]", ".2f")]
    return [Table("Runs", cols, _data(report, "flowmeter")),
            Table("Repetition statistics per speed", stats,
                  list(report.summary.get("speeds") or []))]


def _constant(report: Report) -> list[Table]:
    cols = [Column("speed_kmh", "speed [km/h]", "g"), Column("target_g_min", "target [g/min]", "g"),
            Column("repetition", "rep.", "d"), Column("rate_kg_ha", "rate [kg/ha]", ".1f"),
            Column("catch_s", "catch [s]", ".1f"), Column("target_g", "theoretical [g]", ".2f"),
            Column("weighed_g", "weighed [g]", ".2f"), Column("theta_pct", "θ [%]", ".2f"),
            Column("weight_source", "weight")]
    stats = [Column("speed_kmh", "speed [km/h]", "g"),
             Column("target_g_min", "target [g/min]", "g"),
             Column("n", "n", "d"), Column("mean_g_min", "mean [g/min]", ".2f"),
             Column("sd_g_min", "SD [g/min]", ".3f"), Column("cv_pct", "CV [%]", ".3f"),
             Column("theta_mean_pct", "mean θ [%]", ".2f")]
    return [Table("Runs", cols, _data(report, "constant_speed")),
            Table("Repetition statistics per setting", stats,
                  list(report.summary.get("settings") or []))]


def _commission(report: Report) -> list[Table]:
    rows = [{"title": s["title"], "passed": s["passed"],
             "measured": ", ".join(f"{k} {cell(v)}" for k, v in (s["measured"] or {}).items()),
             "message": s["message"]} for s in report.summary.get("steps") or []]
    return [Table("Steps", [Column("title", "step"), Column("passed", "passed"),
                            Column("measured", "measured"), Column("message", "result")],
                  rows)]


#: Sequence tables: (title, step filter, metric columns); each metric once as measured
#: and once on the simulator's truth (``truth.<key>``).
_SEQUENCE_GROUPS = (
    ("Step responses (shaft speed toward the target speed)",
     lambda s: s["kind"] in ("speed_rpm", "rate_kg_h", "rate_kg_ha") and "lag_s" not in s["m"],
     [Column("rise_time_s", "rise [s]", ".2f"), Column("settling_time_s", "settling [s]", ".2f"),
      Column("overshoot_pct", "overshoot [%]", ".2f"),
      Column("steady_state_error", "steady error [r/min]", "+.3f"),
      Column("iae", "IAE [r/min·s]", ".3g"), Column("j", "J", ".4g")]),
    ("Flow steps (line flow toward the target, liquid rig)",
     lambda s: s["kind"] == "flow_m3_h",
     [Column("rise_time_s", "rise [s]", ".2f"), Column("settling_time_s", "settling [s]", ".2f"),
      Column("overshoot_pct", "overshoot [%]", ".2f"),
      Column("steady_state_error", "steady error [m³/h]", "+.4f"),
      Column("j", "ITAE (L31)", ".4g")]),
    ("Voltage holds (speed over the hold's second half)",
     lambda s: s["kind"] == "voltage_v",
     [Column("speed_mean_rpm", "mean [r/min]", ".3f"),
      Column("speed_std_rpm", "SD [r/min]", ".3f")]),
    ("Speed-trace tracking (rate error in % of the target)",
     lambda s: "lag_s" in s["m"],
     [Column("lag_s", "lag [s]", ".2f"), Column("mean_error_pct", "mean [%]", "+.2f"),
      Column("mean_abs_error_pct", "mean |e| [%]", ".2f"),
      Column("max_abs_error_pct", "max |e| [%]", ".2f"),
      Column("stopped_s", "stopped [s]", ".1f")]),
)


def _sequence(report: Report) -> list[Table]:
    steps = [{**s, "m": s.get("metrics") or {}} for s in report.summary.get("steps") or []]
    base = [Column("index", "step", "d"), Column("label", "label"),
            Column("target", "target", "g"), Column("unit", "unit")]
    extra = [c for c in (Column("initial_rpm", "start [r/min]", ".2f"),
                         Column("target_speed_rpm", "target speed [r/min]", ".2f"),
                         Column("initial_m3_h", "start [m³/h]", ".3f"))
             if any(s.get(c.key) is not None for s in steps)]  # one rig's columns
    out = [Table("Steps", [*base, Column("kind", "kind"), Column("hold_s", "hold [s]", "g"),
                           *extra], steps)]
    for title, keep, cols in _SEQUENCE_GROUPS:
        rows = []
        for s in (s for s in steps if keep(s)):
            truth = s["m"].get("truth") or {}
            rows.append({**s, **{c.key: s["m"].get(c.key) for c in cols},
                         **{f"truth.{c.key}": truth.get(c.key) for c in cols}})
        if rows:
            true_cols = [Column(f"truth.{c.key}", f"true {c.label}", c.format) for c in cols]
            out.append(Table(title, [*base, *cols, *true_cols], rows))
    return out


def tables(report: Report) -> list[Table]:
    """The procedure's tables, in display order."""
    if report.kind == "compare-bench":
        from app.reports.compare import compare_tables  # it builds on this module

        return compare_tables(report)
    return {"calibrate-speed": _speed, "calibrate-discharge": _discharge,
            "flowmeter-accuracy": _flowmeter, "constant-speed": _constant,
            "commission": _commission, "identify": _identify.tables,
            "sequence": _sequence}[report.kind](report)


def _saved(s: dict[str, Any]) -> list[tuple[str, Any, str, str]]:
    return [("Saved as calibration version", s.get("calibration_version"), "", "d"),
            ("Activated", s.get("activated"), "", ""),
            ("Override reason", s.get("override_reason"), "", "")]


def summary_items(report: Report) -> list[tuple[str, Any, str, str]]:
    """(label, raw value, unit, format) lines of the summary."""
    s, o, kind = report.summary, report.options, report.kind
    if kind == "compare-bench":
        from app.reports.compare import compare_summary_items

        return compare_summary_items(report)
    if kind == "calibrate-speed":
        return [("Slope", s.get("slope"), "r/min/V", ".4f"),
                ("Intercept", s.get("intercept"), "r/min", ".3f"), ("R²", s.get("r2"), "", ".6f"),
                ("R² required", s.get("r2_min", o.r2_min), "", "g"),
                ("Stop voltage", s.get("stop_voltage_v"), "V", ".2f"), *_saved(s)]
    if kind == "calibrate-discharge":
        se = s.get("std_errors") or {}
        return [("Intercept c0", s.get("intercept"), "g/min", ".3f"),
                ("  standard error", se.get("intercept"), "g/min", ".3f"),
                ("Coefficient of n", s.get("coef_n"), "g/min per r/min", ".4f"),
                ("  standard error", se.get("coef_n"), "g/min per r/min", ".4f"),
                ("Coefficient of L", s.get("coef_l"), "g/min per mm", ".4f"),
                ("  standard error", se.get("coef_l"), "g/min per mm", ".4f"),
                ("R²", s.get("r2"), "", ".6f"),
                ("R² required", s.get("r2_min", o.r2_min), "", "g"),
                *_saved(s)]
    if kind == "flowmeter-accuracy":
        return [("Maximum error", s.get("error_max_pct"), "%", ".2f"),
                ("Minimum error", s.get("error_min_pct"), "%", ".2f"),
                ("Mean error", s.get("error_mean_pct"), "%", ".2f"),
                ("Error limit (our default, paper max 1.57 %)",
                 s.get("error_limit_pct", o.error_limit_pct), "%", "g")]
    if kind == "identify":
        return _identify.summary_items(report)
    if kind == "sequence":
        return [("Sequence file", s.get("source"), "", ""),
                ("Steps done", s.get("steps_done"), "", "d"),
                ("Steps planned", s.get("steps_planned"), "", "d")]
    if kind == "commission":
        return [("Program version", s.get("program_version"), "", ""),
                ("Watchdog trip (PLC clock)", s.get("watchdog_trip_ms"), "ms", "g"),
                ("Watchdog configured", s.get("configured_watchdog_ms"), "ms", "g"),
                ("Steps passed", sum(1 for x in s.get("steps") or [] if x["passed"]), "", "d"),
                ("Steps planned", s.get("steps_planned"), "", "d"),
                ("Devices hash", s.get("devices_hash"), "", ""),
                ("Simulated bench", s.get("simulated"), "", "")]
    limits = s.get("limits") or {}
    return [("Mean θ", s.get("theta_mean_pct"), "%", ".2f"),
            ("Minimum θ", s.get("theta_min_pct"), "%", ".2f"),
            ("Maximum θ", s.get("theta_max_pct"), "%", ".2f"),
            ("Worst CV (per setting)", s.get("cv_pct"), "%", ".3f"),
            ("θ limit (every run)", limits.get("theta_min_pct", o.theta_min_pct), "%", "g"),
            ("CV limit (NY/T 1003 default, editable)", limits.get("cv_max_pct", o.cv_max_pct),
             "%", "g")]
