"""The ``identify`` run's report pieces: the model table with its 95 % intervals, the
summary lines, and per record the measured quarter-turn speeds against the fitted
model's (the residuals a reader checks the fit by).

Measured speed of an edge interval: ``15 pulses / dt`` [r/min] (4 magnets), drawn at
the interval's middle; the model's is the fitted lag's mean speed over the same interval
(:func:`control.identify.lag_positions`), so the two are the same quantity.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from app.i18n import N_, _
from app.reports.svg import Series, chart
from app.reports.words import word
from control import identify as ident
from control.identify_line import fopdt_response

if TYPE_CHECKING:
    from app.reports.model import Report
    from app.reports.tables import Table

#: The record types of an identify run, shown in the plot titles.
RECORD_TYPES = (N_("steps"), N_("ramp-down"), N_("ramp-up"), N_("flow-steps"))
#: Model rows: (summary key, label, unit, format).
GRANULAR_ROWS = (("gain", N_("gain of n(Vc)"), "r/min/V", ".4f"),
                 ("offset_rpm", N_("offset of n(Vc)"), "r/min", ".3f"),
                 ("lag_s", N_("motor lag T"), "s", ".4f"),
                 ("dead_zone_v", N_("dead zone (stop voltage)"), "V", ".3f"),
                 ("start_voltage_v", N_("start voltage"), "V", ".3f"),
                 ("delay_s", N_("output latency"), "s", ".4f"))
LIQUID_ROWS = (("gain", N_("gain K"), "1", ".4f"), ("lag_s", N_("lag T"), "s", ".3f"),
               ("delay_s", N_("dead time τ"), "s", ".3f"))


def summarize_identify(points: list[dict[str, Any]], options: Any) -> dict[str, Any]:
    """A partial run's summary (no stored result): the records done, no model."""
    return {"rig": None, "records": len(points), "r2": None, "ci": {}}


def reasons(summary: dict[str, Any], options: Any) -> list[str]:
    r2 = summary.get("r2")
    if r2 is None:
        return [_("no model fitted (the run did not finish its records)")]
    return ([_("R² {r2:.5f} is below the required {r2_min:g}").format(r2=r2,
                                                                      r2_min=options.r2_min)]
            if r2 < options.r2_min else [])


def tables(report: Report) -> list[Table]:
    from app.reports.tables import Column, Table

    s = report.summary
    rows = LIQUID_ROWS if s.get("rig") == "liquid" else GRANULAR_ROWS
    ci = s.get("ci") or {}
    body = [{"parameter": _(label), "value": s.get(key), "ci": ci.get(key), "unit": unit}
            for key, label, unit, _spec in rows]
    cols = [Column("parameter", _("parameter")), Column("value", _("identified"), ".4g"),
            Column("ci", "± 95 %", ".2g"), Column("unit", _("unit"))]
    return [Table(_("Identified plant model"), cols, body)]


def summary_items(report: Report) -> list[tuple[str, Any, str, str]]:
    s = report.summary
    return [(_("Rig"), word(s.get("rig")), "", ""),
            (_("R² (interval speeds / flow samples)"), s.get("r2"), "", ".6f"),
            (_("R² required"), s.get("r2_min", report.options.r2_min), "", "g"),
            (_("Records"), s.get("records"), "", "d"),
            (_("Saved as plant-model version"), s.get("plant_model_version"), "", "d"),
            (_("Made live"), s.get("activated"), "", ""),
            (_("Override reason"), s.get("override_reason"), "", "")]


def plots(report: Report) -> list[str]:
    s = report.summary
    if s.get("rig") != "granular" or s.get("r2") is None:
        return _liquid_plots(report) if s.get("rig") == "liquid" else []
    fit = ident.MotorFit(gain_rpm_per_v=s["gain"], offset_rpm=s["offset_rpm"],
                         lag_s=s["lag_s"], delay_s=s["delay_s"], r2=s["r2"], ci={},
                         residual_rms_rpm=0.0, intervals=0)
    out = []
    for p in report.points:
        d = p["data"]
        if not isinstance(d, dict) or d.get("type") not in ("steps", "ramp-down", "ramp-up"):
            continue
        et = np.asarray(d["edge_t_s"], dtype=float)
        if et.size < 2:
            continue
        seg_t = np.asarray(d["command_t_s"], dtype=float) + fit.delay_s
        volts = np.asarray(d["command_v"], dtype=float)
        stop = s.get("dead_zone_v") or 0.0
        u = np.where(volts >= stop, np.maximum(0.0, fit.gain_rpm_per_v * volts
                                               + fit.offset_rpm), 0.0)
        th, _vel = ident.lag_positions(seg_t, u, et, fit.lag_s)
        dt = np.diff(et)
        mid = 0.5 * (et[1:] + et[:-1])
        meas = 60.0 * np.diff(np.asarray(d["edge_count"], dtype=float)) / 4.0 / dt
        model = 60.0 * np.diff(th) / dt
        title = _("{record} #{repetition}: quarter-turn speeds, measured and model").format(
            record=_(d["type"]), repetition=p["repetition"])
        out.append(chart(title, _("time in record [s]"), _("shaft speed [r/min]"), [
            Series(_("measured (Hall edges)"), list(zip(mid.tolist(), meas.tolist(),
                                                         strict=True)), kind="scatter"),
            Series(_("identified model"), list(zip(mid.tolist(), model.tolist(), strict=True)),
                   dashed=True)], y_zero=True))
    return out


def _liquid_plots(report: Report) -> list[str]:
    s = report.summary
    out = []
    for p in report.points:
        d = p["data"]
        if not isinstance(d, dict) or d.get("type") != "flow-steps" or s.get("r2") is None:
            continue
        t = np.asarray(d["t_s"], dtype=float)
        y = fopdt_response(np.asarray(d["command_t_s"], dtype=float),
                                 np.asarray(d["command_m3_h"], dtype=float), t,
                                 s["lag_s"], s["delay_s"]) * s["gain"]
        step = max(1, t.size // 600)
        out.append(chart(_("Flow against time: flowmeter and identified model"),
                         _("time [s]"), _("flow [m³/h]"), [
                             Series(_("flowmeter"), list(zip(t[::step].tolist(),
                                                          d["flow_m3_h"][::step],
                                                          strict=True))),
                             Series(_("identified model"), list(zip(t[::step].tolist(),
                                                                 y[::step].tolist(),
                                                                 strict=True)), dashed=True)],
                         y_zero=True))
    return out
