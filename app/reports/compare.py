"""The ``compare-bench`` report's tables, summary lines and overlay plots.

Tables: every row's metrics (measured and truth, the CSV table); the verdict per case
with the criterion; the controllers run (kind, schedule source); then one table per
case in the liquid paper's Tables 2-4 layout (rows = controllers, columns = rise, peak,
settling, overshoot, steady-state error), on the simulator's truth when there is one,
else on the measured signal. Plots: per case, every controller's response overlaid
(truth solid, measured dashed, one colour per controller) with the target.
"""

from __future__ import annotations

from typing import Any

from app.engine.procedures.compare_summary import DESCRIPTIONS
from app.reports.model import Report
from app.reports.svg import PALETTE, Series, chart
from app.reports.tables import Column, Table

__all__ = ["compare_tables", "compare_plots", "compare_summary_items"]

_PAPER_TABLE = {0.3: "L Table 2", 0.6: "L Table 3", 0.8: "L Table 4"}


def _rows(report: Report) -> list[dict[str, Any]]:
    return list(report.summary.get("rows") or [])


def _points(report: Report) -> list[dict[str, Any]]:
    return [p["data"] for p in report.points
            if isinstance(p["data"], dict) and p["data"].get("type") == "compare_step"]


def _unit(report: Report) -> str:
    return str(report.summary.get("unit") or "")


def compare_tables(report: Report) -> list[Table]:
    """See the module doc."""
    unit = _unit(report)
    flat = []
    for r in _rows(report):
        base = {"controller": r["controller"], "case": r["case"]}
        if r.get("unreachable"):
            flat.append({**base, "signal": "–", "note": f"unreachable: {r['unreachable']}"})
            continue
        for signal, m in (("measured", r.get("metrics")), ("truth", r.get("truth_metrics"))):
            if m:
                flat.append({**base, "signal": signal, **m, "note": ""})
    metric_cols = [Column("rise_time_s", "rise [s]", ".2f"), Column("peak_time_s", "peak [s]", ".2f"),
                   Column("settling_time_s", "settling [s]", ".2f"),
                   Column("overshoot_pct", "overshoot [%]", ".2f"),
                   Column("steady_state_error", f"steady error [{unit}]", ".4f")]
    cols = [Column("controller", "controller"), Column("case", "case"),
            Column("signal", "signal"), *metric_cols, Column("iae", "IAE", ".4g"),
            Column("itae", "ITAE", ".4g"), Column("j", "J", ".4g"), Column("note", "note")]
    v = report.summary.get("verdict") or {}
    verdict = [{"case": c["case"], "best": c["best"] or "none (not run)",
                "basis": c["basis"] or "–", "ranking": ", ".join(c["ranking"]) or "–"}
               for c in v.get("per_case") or []]
    out = [Table("Step metrics of every row (measured signal and simulator truth)", cols, flat),
           Table("Verdict per case", [Column("case", "case"), Column("best", "best"),
                                      Column("basis", "on"), Column("ranking", "ranking")],
                 verdict),
           Table("Controllers run", [Column("controller", "controller"), Column("kind", "kind"),
                                     Column("what", "what"),
                                     Column("source", "schedule / gains")], _controllers(report))]
    rig = report.summary.get("rig")
    for target in report.summary.get("cases") or []:
        rows = []
        for r in _rows(report):
            if r["target"] != target:
                continue
            m = r.get("truth_metrics") or r.get("metrics") or {}
            rows.append({"controller": r["controller"], **m,
                         "signal": "unreachable" if r.get("unreachable") else
                         ("truth" if r.get("truth_metrics") else "measured")})
        layout = f" ({_PAPER_TABLE[target]} layout)" if rig == "liquid" and \
            target in _PAPER_TABLE else ""
        out.append(Table(f"Step 0 → {target:g} {unit}{layout}",
                         [Column("controller", "controller"), *metric_cols,
                          Column("signal", "on")], rows))
    return out


def _controllers(report: Report) -> list[dict[str, Any]]:
    seen: dict[str, dict[str, Any]] = {}
    rig = report.summary.get("rig") or "granular"
    what = DESCRIPTIONS.get(rig, {})
    for p in _points(report):
        rec = p.get("controller_record") or {}
        if p["controller"] in seen or not rec:
            continue
        source = rec.get("schedule_source")
        if source is None and rec.get("gains") and rig == "granular":
            g = rec["gains"]
            source = f"Kp {g['kp']:g}, Ki {g['ki_per_s']:g} 1/s, Kd {g['kd_s']:g} s"
        seen[p["controller"]] = {"controller": p["controller"], "kind": rec.get("kind"),
                                 "what": what.get(p["controller"], "–"),
                                 "source": source or "–"}
    return list(seen.values())


def compare_summary_items(report: Report) -> list[tuple[str, Any, str, str]]:
    """(label, value, unit, format) lines of the summary."""
    s, o = report.summary, report.options
    rig = s.get("rig") or "granular"
    v = s.get("verdict") or {}
    unreachable = [f"{r['controller']} {r['case']}" for r in _rows(report) if r.get("unreachable")]
    items = [("Overall best", v.get("overall"), "", ""),
             ("Criterion", v.get("criterion"), "", ""),
             ("Controllers", ", ".join(s.get("controllers") or []), "", ""),
             ("Cases (steps from rest)", ", ".join(f"{c:g}" for c in s.get("cases") or []),
              _unit(report), ""),
             ("Hold per step", o.hold_s(rig), "s", "g"),
             ("Settling band", None if s.get("band") is None else 100.0 * s["band"], "%", "g"),
             ("Rest before each step (no motion for)", o.rest_s, "s", "g"),
             ("Unreachable rows", ", ".join(unreachable) or "none", "", "")]
    if s.get("plant"):
        items.append(("Plant", s["plant"], "", ""))
    return items


def compare_plots(report: Report) -> list[str]:
    """One overlay chart per case (see the module doc)."""
    unit, out = _unit(report), []
    controllers = list(report.summary.get("controllers") or [])
    pts = _points(report)
    quantity = "shaft speed" if report.summary.get("rig") != "liquid" else "flow"
    for target in report.summary.get("cases") or []:
        series = []
        for p in pts:
            trace = p.get("trace")
            if p["target"] != target or not trace:
                continue
            i = controllers.index(p["controller"]) if p["controller"] in controllers else 0
            color = PALETTE[i % len(PALETTE)]
            t = trace["t_s"]
            if any(x is not None for x in trace.get("truth") or []):
                series.append(Series(f"{p['controller']} (truth)",
                                     list(zip(t, trace["truth"], strict=False)), color=color))
            series.append(Series(f"{p['controller']} (measured)",
                                 list(zip(t, trace["measured"], strict=False)), dashed=True,
                                 color=color))
        if series:
            out.append(chart(f"Step 0 → {target:g} {unit}: responses overlaid",
                             "time from the step [s]", f"{quantity} [{unit}]", series,
                             hlines=[(target, f"target {target:g}")], y_zero=True))
    return out
