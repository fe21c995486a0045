"""Per-procedure tables and summary lines shared by every report format.

A :class:`Table` has columns (key, label with unit, number format) and rows of raw
values; renderers format them with :func:`cell`. Summary items are (label, value, unit,
format) so JSON gets the raw value and the text formats the same rounded text.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from app.i18n import N_, _, pgettext
from app.reports import identify as _identify
from app.reports.model import Report
from app.reports.words import text_field, word

__all__ = ["Column", "Table", "tables", "summary_items", "cell", "show"]


@dataclass(frozen=True)
class Column:
    """``key`` in the row dicts, ``label`` (unit included) and a ``format`` spec."""

    key: str
    label: str
    format: str = ""
    #: The values are machine words (a status, a weight's source) shown translated.
    words: bool = False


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
        return _("yes") if value else _("no")
    if isinstance(value, (int, float)) and spec:
        try:
            return format(value, spec)
        except ValueError:  # e.g. "d" for a float read back from JSON as 3.0
            return f"{value:.6g}"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def show(row: dict[str, Any], column: Column) -> str:
    """The display text of ``row``'s value in ``column`` (:func:`cell`; a machine word
    translated when the column holds words)."""
    value = row.get(column.key)
    return cell(word(value) if column.words else value, column.format)


def _data(report: Report, kind: str) -> list[dict[str, Any]]:
    return [p["data"] for p in report.points
            if isinstance(p["data"], dict) and p["data"].get("type") == kind]


def _speed(report: Report) -> list[Table]:
    s = report.summary
    cols = [Column("voltage_v", "Vc [V]", ".2f"), Column("speed_rpm", _("speed [r/min]"), ".3f"),
            Column("source", _("source"), words=True),
            Column("fitted_rpm", _("fitted [r/min]"), ".3f"),
            Column("residual_rpm", _("residual [r/min]"), "+.3f"), Column("settled", _("settled")),
            Column("outlier", _("outlier"))]
    stop = [Column("voltage_v", "Vc [V]", ".2f"), Column("turned", _("motor turned"))]
    return [Table(_("n(Vc) points"), cols, list(s.get("points") or [])),
            Table(_("Stop-threshold search"), stop, list(s.get("stop_search") or []))]


def _discharge(report: Report) -> list[Table]:
    fits = report.summary.get("points") or []
    rows = []
    for i, d in enumerate(_data(report, "discharge")):
        f = fits[i] if i < len(fits) else {}
        rows.append({**d, "fitted_g_min": f.get("fitted_g_min"),
                     "residual_g_min": f.get("residual_g_min"), "outlier": f.get("outlier")})
    cols = [Column("gate_mm", _("gate [mm]"), "g"),
            Column("speed_target_rpm", _("target [r/min]"), "g"),
            Column("speed_rpm", _("speed (G5) [r/min]"), ".3f"),
            Column("catch_s", _("catch [s]"), ".1f"),
            Column("weighed_g", _("weighed [g]"), ".2f"),
            Column("flow_g_min", _("flow [g/min]"), ".2f"),
            Column("fitted_g_min", _("fitted [g/min]"), ".2f"),
            Column("residual_g_min", _("residual [g/min]"), "+.2f"),
            Column("outlier", _("outlier")),
            Column("weight_source", pgettext("report column: how the catch was weighed", "weight"), words=True)]
    return [Table(_("Catches"), cols, rows)]


def _flowmeter(report: Report) -> list[Table]:
    cols = [Column("speed", _("speed [r/min]"), "g"), Column("repetition", _("rep."), "d"),
            Column("speed_rpm", _("speed (G5) [r/min]"), ".3f"),
            Column("catch_s", _("catch [s]"), ".1f"),
            Column("pulses", _("pulses"), "d"), Column("measured_g", _("measured [g]"), ".2f"),
            Column("weighed_g", _("weighed [g]"), ".2f"),
            Column("error_pct", _("error [%]"), ".2f"),
            Column("weight_source", pgettext("report column: how the catch was weighed", "weight"), words=True), Column("note", _("note"))]
    stats = [Column("speed", _("speed [r/min]"), "g"), Column("n", "n", "d"),
             Column("flow_mean_g_min", _("mean q [g/min]"), ".2f"),
             Column("flow_sd_g_min", _("SD [g/min]"), ".3f"),
             Column("flow_cv_pct", _("CV [%]"), ".3f"),
             Column("error_mean_pct", _("mean error [%]"), ".2f")]
    runs = [{**d, "note": text_field(d, "note") or None} for d in _data(report, "flowmeter")]
    return [Table(_("Runs"), cols, runs),
            Table(_("Repetition statistics per speed"), stats,
                  list(report.summary.get("speeds") or []))]


def _constant(report: Report) -> list[Table]:
    cols = [Column("speed_kmh", _("speed [km/h]"), "g"),
            Column("target_g_min", _("target [g/min]"), "g"),
            Column("repetition", _("rep."), "d"), Column("rate_kg_ha", _("rate [kg/ha]"), ".1f"),
            Column("catch_s", _("catch [s]"), ".1f"),
            Column("target_g", _("theoretical [g]"), ".2f"),
            Column("weighed_g", _("weighed [g]"), ".2f"), Column("theta_pct", _("θ [%]"), ".2f"),
            Column("weight_source", pgettext("report column: how the catch was weighed", "weight"), words=True)]
    stats = [Column("speed_kmh", _("speed [km/h]"), "g"),
             Column("target_g_min", _("target [g/min]"), "g"),
             Column("n", "n", "d"), Column("mean_g_min", _("mean [g/min]"), ".2f"),
             Column("sd_g_min", _("SD [g/min]"), ".3f"), Column("cv_pct", _("CV [%]"), ".3f"),
             Column("theta_mean_pct", _("mean θ [%]"), ".2f")]
    return [Table(_("Runs"), cols, _data(report, "constant_speed")),
            Table(_("Repetition statistics per setting"), stats,
                  list(report.summary.get("settings") or []))]


def _commission(report: Report) -> list[Table]:
    rows = [{"title": text_field(s, "title"), "passed": s["passed"],
             "measured": ", ".join(f"{k} {cell(v)}" for k, v in (s["measured"] or {}).items()),
             "message": text_field(s, "message")} for s in report.summary.get("steps") or []]
    return [Table(_("Steps"), [Column("title", _("step")), Column("passed", _("passed")),
                            Column("measured", _("measured")), Column("message", _("result"))],
                  rows)]


#: Sequence tables: (title, step filter, metric columns); each metric once as measured
#: and once on the simulator's truth (``truth.<key>``).
_SEQUENCE_GROUPS = (
    (N_("Step responses (shaft speed toward the target speed)"),
     lambda s: s["kind"] in ("speed_rpm", "rate_kg_h", "rate_kg_ha") and "lag_s" not in s["m"],
     [Column("rise_time_s", N_("rise [s]"), ".2f"),
      Column("settling_time_s", N_("settling [s]"), ".2f"),
      Column("overshoot_pct", N_("overshoot [%]"), ".2f"),
      Column("steady_state_error", N_("steady error [r/min]"), "+.3f"),
      Column("iae", "IAE [r/min·s]", ".3g"), Column("j", "J", ".4g")]),
    (N_("Flow steps (line flow toward the target, liquid rig)"),
     lambda s: s["kind"] == "flow_m3_h",
     [Column("rise_time_s", N_("rise [s]"), ".2f"),
      Column("settling_time_s", N_("settling [s]"), ".2f"),
      Column("overshoot_pct", N_("overshoot [%]"), ".2f"),
      Column("steady_state_error", N_("steady error [m³/h]"), "+.4f"),
      Column("j", N_("ITAE (L31)"), ".4g")]),
    (N_("Voltage holds (speed over the hold's second half)"),
     lambda s: s["kind"] == "voltage_v",
     [Column("speed_mean_rpm", N_("mean [r/min]"), ".3f"),
      Column("speed_std_rpm", N_("SD [r/min]"), ".3f")]),
    (N_("Speed-trace tracking (rate error in % of the target)"),
     lambda s: "lag_s" in s["m"],
     [Column("lag_s", N_("lag [s]"), ".2f"), Column("mean_error_pct", N_("mean [%]"), "+.2f"),
      Column("mean_abs_error_pct", N_("mean |e| [%]"), ".2f"),
      Column("max_abs_error_pct", N_("max |e| [%]"), ".2f"),
      Column("stopped_s", N_("stopped [s]"), ".1f")]),
)


def _sequence(report: Report) -> list[Table]:
    steps = [{**s, "m": s.get("metrics") or {}} for s in report.summary.get("steps") or []]
    base = [Column("index", _("step"), "d"), Column("label", _("label")),
            Column("target", _("target"), "g"), Column("unit", _("unit"))]
    extra = [c for c in (Column("initial_rpm", _("start [r/min]"), ".2f"),
                         Column("target_speed_rpm", _("target speed [r/min]"), ".2f"),
                         Column("initial_m3_h", _("start [m³/h]"), ".3f"))
             if any(s.get(c.key) is not None for s in steps)]  # one rig's columns
    out = [Table(_("Steps"), [*base, Column("kind", _("kind"), words=True),
                                     Column("hold_s", _("hold [s]"), "g"),
                           *extra], steps)]
    for title, keep, marked in _SEQUENCE_GROUPS:
        cols = [Column(c.key, _(c.label), c.format) for c in marked]
        rows = []
        for s in (s for s in steps if keep(s)):
            truth = s["m"].get("truth") or {}
            rows.append({**s, **{c.key: s["m"].get(c.key) for c in cols},
                         **{f"truth.{c.key}": truth.get(c.key) for c in cols}})
        if rows:
            true_cols = [Column(f"truth.{c.key}", _("true {label}").format(label=c.label),
                                c.format) for c in cols]
            out.append(Table(_(title), [*base, *cols, *true_cols], rows))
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
    return [(_("Saved as calibration version"), s.get("calibration_version"), "", "d"),
            (_("Activated"), s.get("activated"), "", ""),
            (_("Override reason"), s.get("override_reason"), "", "")]


def summary_items(report: Report) -> list[tuple[str, Any, str, str]]:
    """(label, raw value, unit, format) lines of the summary."""
    s, o, kind = report.summary, report.options, report.kind
    if kind == "compare-bench":
        from app.reports.compare import compare_summary_items

        return compare_summary_items(report)
    if kind == "calibrate-speed":
        return [(_("Slope"), s.get("slope"), "r/min/V", ".4f"),
                (_("Intercept"), s.get("intercept"), "r/min", ".3f"),
                ("R²", s.get("r2"), "", ".6f"),
                (_("R² required"), s.get("r2_min", o.r2_min), "", "g"),
                (_("Stop voltage"), s.get("stop_voltage_v"), "V", ".2f"), *_saved(s)]
    if kind == "calibrate-discharge":
        se = s.get("std_errors") or {}
        return [(_("Intercept c0"), s.get("intercept"), "g/min", ".3f"),
                ("  " + _("standard error"), se.get("intercept"), "g/min", ".3f"),
                (_("Coefficient of n"), s.get("coef_n"), _("g/min per r/min"), ".4f"),
                ("  " + _("standard error"), se.get("coef_n"), _("g/min per r/min"), ".4f"),
                (_("Coefficient of L"), s.get("coef_l"), _("g/min per mm"), ".4f"),
                ("  " + _("standard error"), se.get("coef_l"), _("g/min per mm"), ".4f"),
                ("R²", s.get("r2"), "", ".6f"),
                (_("R² required"), s.get("r2_min", o.r2_min), "", "g"),
                *_saved(s)]
    if kind == "flowmeter-accuracy":
        return [(_("Maximum error"), s.get("error_max_pct"), "%", ".2f"),
                (_("Minimum error"), s.get("error_min_pct"), "%", ".2f"),
                (_("Mean error"), s.get("error_mean_pct"), "%", ".2f"),
                (_("Error limit (our default, paper max 1.57 %)"),
                 s.get("error_limit_pct", o.error_limit_pct), "%", "g")]
    if kind == "identify":
        return _identify.summary_items(report)
    if kind == "sequence":
        return [(_("Sequence file"), s.get("source"), "", ""),
                (_("Steps done"), s.get("steps_done"), "", "d"),
                (_("Steps planned"), s.get("steps_planned"), "", "d")]
    if kind == "commission":
        return [(_("Program version"), s.get("program_version"), "", ""),
                (_("Watchdog trip (PLC clock)"), s.get("watchdog_trip_ms"), "ms", "g"),
                (_("Watchdog configured"), s.get("configured_watchdog_ms"), "ms", "g"),
                (_("Steps passed"), sum(1 for x in s.get("steps") or [] if x["passed"]), "", "d"),
                (_("Steps planned"), s.get("steps_planned"), "", "d"),
                (_("Devices hash"), s.get("devices_hash"), "", ""),
                (_("Simulated bench"), s.get("simulated"), "", "")]
    limits = s.get("limits") or {}
    return [(_("Mean θ"), s.get("theta_mean_pct"), "%", ".2f"),
            (_("Minimum θ"), s.get("theta_min_pct"), "%", ".2f"),
            (_("Maximum θ"), s.get("theta_max_pct"), "%", ".2f"),
            (_("Worst CV (per setting)"), s.get("cv_pct"), "%", ".3f"),
            (_("θ limit (every run)"), limits.get("theta_min_pct", o.theta_min_pct), "%", "g"),
            (_("CV limit (NY/T 1003 default, editable)"), limits.get("cv_max_pct", o.cv_max_pct),
             "%", "g")]
