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
from app.i18n import N_, _, pgettext
from app.reports.model import Report
from app.reports.svg import PALETTE, Series, chart
from app.reports.tables import Column, Table
from app.reports.words import text_field, word

__all__ = ["compare_tables", "compare_plots", "compare_summary_items"]

_PAPER_TABLE = {0.3: N_("L Table 2"), 0.6: N_("L Table 3"), 0.8: N_("L Table 4")}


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
            flat.append({**base, "signal": "–", "note": _("unreachable: {reason}").format(
                reason=text_field(r, "unreachable"))})
            continue
        for signal, m in (("measured", r.get("metrics")), ("truth", r.get("truth_metrics"))):
            if m:
                flat.append({**base, "signal": signal, **m, "note": ""})
    metric_cols = [Column("rise_time_s", _("rise [s]"), ".2f"),
                   Column("peak_time_s", _("peak [s]"), ".2f"),
                   Column("settling_time_s", _("settling [s]"), ".2f"),
                   Column("overshoot_pct", _("overshoot [%]"), ".2f"),
                   Column("steady_state_error", _("steady error [{unit}]").format(unit=unit),
                          ".4f")]
    cols = [Column("controller", _("controller")), Column("case", _("case")),
            Column("signal", _("signal"), words=True), *metric_cols, Column("iae", "IAE", ".4g"),
            Column("itae", "ITAE", ".4g"), Column("j", "J", ".4g"), Column("note", _("note"))]
    v = report.summary.get("verdict") or {}
    verdict = [{"case": c["case"], "best": c["best"] or _("none (not run)"),
                "basis": word(c["basis"]) or "–", "ranking": ", ".join(c["ranking"]) or "–"}
               for c in v.get("per_case") or []]
    out = [Table(_("Step metrics of every row (measured signal and simulator truth)"), cols,
                 flat),
           Table(_("Verdict per case"), [Column("case", _("case")), Column("best", _("best")),
                                         Column("basis", pgettext("signal basis", "on")),
                                         Column("ranking", _("ranking"))], verdict),
           Table(_("Controllers run"), [Column("controller", _("controller")),
                                        Column("kind", _("kind")), Column("what", _("what")),
                                        Column("source", _("schedule / gains"))],
                 _controllers(report))]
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
        title = _("Step 0 → {target:g} {unit}").format(target=target, unit=unit)
        if rig == "liquid" and target in _PAPER_TABLE:
            title = _("Step 0 → {target:g} {unit} ({table} layout)").format(
                target=target, unit=unit, table=_(_PAPER_TABLE[target]))
        out.append(Table(title, [Column("controller", _("controller")), *metric_cols,
                                 Column("signal", pgettext("signal basis", "on"), words=True)], rows))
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
                                 "what": _(what[p["controller"]]) if p["controller"] in what
                                 else "–",
                                 "source": source or "–"}
    return list(seen.values())


def compare_summary_items(report: Report) -> list[tuple[str, Any, str, str]]:
    """(label, value, unit, format) lines of the summary."""
    s, o = report.summary, report.options
    rig = s.get("rig") or "granular"
    v = s.get("verdict") or {}
    unreachable = [f"{r['controller']} {r['case']}" for r in _rows(report) if r.get("unreachable")]
    criterion = v.get("criterion")
    items = [(_("Overall best"), v.get("overall"), "", ""),
             (_("Criterion"), _(criterion) if criterion else criterion, "", ""),
             (_("Controllers"), ", ".join(s.get("controllers") or []), "", ""),
             (_("Cases (steps from rest)"), ", ".join(f"{c:g}" for c in s.get("cases") or []),
              _unit(report), ""),
             (_("Hold per step"), o.hold_s(rig), "s", "g"),
             (_("Settling band"), None if s.get("band") is None else 100.0 * s["band"], "%",
              "g"),
             (_("Rest before each step (no motion for)"), o.rest_s, "s", "g"),
             (_("Unreachable rows"), ", ".join(unreachable) or _("none"), "", "")]
    if s.get("plant"):
        items.append((_("Plant"), _(s["plant"]), "", ""))
    return items


def compare_plots(report: Report) -> list[str]:
    """One overlay chart per case (see the module doc)."""
    unit, out = _unit(report), []
    controllers = list(report.summary.get("controllers") or [])
    pts = _points(report)
    quantity = _("shaft speed") if report.summary.get("rig") != "liquid" else _("flow")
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
                series.append(Series(_("{controller} (truth)").format(
                                         controller=p["controller"]),
                                     list(zip(t, trace["truth"], strict=False)), color=color))
            series.append(Series(_("{controller} (measured)").format(
                                     controller=p["controller"]),
                                 list(zip(t, trace["measured"], strict=False)), dashed=True,
                                 color=color))
        if series:
            out.append(chart(_("Step 0 → {target:g} {unit}: responses overlaid").format(
                                 target=target, unit=unit),
                             _("time from the step [s]"), f"{quantity} [{unit}]", series,
                             hlines=[(target, _("target {target:g}").format(target=target))],
                             y_zero=True))
    return out
