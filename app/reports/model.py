"""The report's input, normalised: run header, points, summary, verdict, cycle-log rows.

:func:`build` accepts what the store returns (``Run``, ``Point``, ``Result`` records) or
plain dicts with the same fields (what :mod:`app.reports.fromlog` reconstructs from a
cycle log), plus the ``read_cycle_log`` tuple or ``None``. Without a stored result (a run
in progress or aborted) the summary is recomputed from the points with the procedure's
own ``summarize_*`` function and the report says it is partial.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from app.engine.procedures import PROCEDURES, options_for
from app.engine.procedures.commission import summarize_commission
from app.engine.procedures.compare_summary import summarize_compare
from app.engine.procedures.constant_speed import summarize_constant_speed
from app.engine.procedures.discharge_calibration import summarize_discharge
from app.engine.procedures.flowmeter import summarize_flowmeter
from app.engine.procedures.sequence import SequenceOptions, summarize_sequence
from app.engine.procedures.speed_calibration import summarize_speed
from app.i18n import N_, _
from app.reports.words import date_text, text_field, texts, word
from control.text import Msg

__all__ = ["Report", "build", "TITLES"]

TITLES = {
    "calibrate-speed": N_("Speed calibration n(Vc) (G3) and stop threshold"),
    "calibrate-discharge": N_("Discharge calibration q(n, L) (G4)"),
    "flowmeter-accuracy": N_("Flowmeter accuracy test (G Table 3)"),
    "constant-speed": N_("Constant-speed bench test (G §5.2, precision θ G17)"),
    "commission": N_("Commissioning: PLC program, watchdog, DA, sensors, motor, scale"),
    "identify": N_("Plant identification: the rig's model from its own records"),
    "sequence": N_("Scripted sequence: targets, holds, speed traces, per-step metrics"),
    "compare-bench": N_("Controllers compared on the bench: steps from rest"),
}

_RUN_FIELDS = ("id", "kind", "rig", "started_at", "ended_at", "status", "config_hash",
               "calibration_version", "seed", "operator", "material", "meta", "log_path")


@dataclass(frozen=True)
class Report:
    """Everything a renderer needs. ``header`` is an ordered list of (label, text);
    ``points`` the raw points ``{point_key, repetition, data}`` in stored order;
    ``summary`` the procedure summary; ``passed``/``reasons`` the verdict; ``partial``
    True when the summary was recomputed (no stored result); ``log_rows`` the cycle log."""

    kind: str
    title: str
    run: dict[str, Any]
    header: list[tuple[str, str]]
    points: list[dict[str, Any]]
    summary: dict[str, Any]
    passed: bool
    reasons: list[str]
    partial: bool
    options: Any
    log_rows: list[dict[str, Any]] | None


def _get(obj: Any, name: str, default: Any = None) -> Any:
    if isinstance(obj, dict):
        return obj.get(name, default)
    return getattr(obj, name, default)


def _text(value: Any) -> str:
    if value is None or value == "":
        return _("not recorded")
    return str(value)


def _gate_text(kind: str, meta: dict[str, Any], options: Any) -> str:
    if kind == "calibrate-discharge":
        return _("{gates} mm (grid)").format(
            gates=", ".join(f"{g:g}" for g in options.gates_mm))
    gate = getattr(options, "gate_mm", None)
    if gate is None:
        gate = meta.get("gate_mm")
    return _("not recorded") if gate is None else f"{float(gate):g} mm"


def _summarize(kind: str, points: list[dict[str, Any]], options: Any,
               rig: str = "granular") -> dict[str, Any]:
    if kind == "compare-bench":
        rig = rig if rig in ("granular", "liquid") else "granular"
        controllers, cases = options.plan(rig)
        return summarize_compare(points, controllers, cases, rig, options.band_pct / 100.0)
    if kind == "calibrate-speed":
        return summarize_speed(points, options)[0]
    if kind == "calibrate-discharge":
        return summarize_discharge(points, options)[0]
    if kind == "flowmeter-accuracy":
        return summarize_flowmeter(points, options)
    if kind == "commission":
        return summarize_commission(points)
    if kind == "identify":
        from app.reports import identify

        return identify.summarize_identify(points, options)
    if kind == "sequence" and isinstance(options, SequenceOptions):
        return summarize_sequence(points, options)
    return summarize_constant_speed(points, options)


def _reasons(kind: str, summary: dict[str, Any], options: Any) -> list[str]:
    if kind == "identify":
        from app.reports import identify

        return identify.reasons(summary, options)
    if kind in ("calibrate-speed", "calibrate-discharge"):
        return texts(summary, "problems")
    if kind == "constant-speed":
        return texts(summary, "reasons")
    if kind == "compare-bench":
        missing = summary.get("rows_missing") or 0
        return [_("{missing} row(s) not run").format(missing=missing)] if missing > 0 else []
    if kind == "commission":
        out = [_("{title}: {message}").format(title=text_field(st, "title"),
                                               message=text_field(st, "message"))
               for st in summary.get("steps", []) if not st.get("passed")]
        missing = summary.get("steps_planned", 0) - len(summary.get("steps", []))
        return out + ([_("{missing} step(s) not done").format(missing=missing)]
                      if missing > 0 else [])
    if kind == "sequence":
        missing = summary.get("steps_planned", 0) - summary.get("steps_done", 0)
        return [_("{missing} step(s) not done").format(missing=missing)] if missing > 0 else []
    limit = summary.get("error_limit_pct", options.error_limit_pct)
    out = [_("error {error_pct:.2f} % > {limit:g} % at {speed_rpm:g} r/min (repetition "
             "{repetition})").format(error_pct=p["error_pct"], limit=limit,
                                     speed_rpm=p["speed"], repetition=p["repetition"])
           for p in summary.get("points", [])
           if p.get("error_pct") is not None and p["error_pct"] > limit]
    missing = len(options.speeds_rpm) * options.repetitions - len(summary.get("points", []))
    if missing > 0:
        out.append(_("{missing} run(s) missing").format(missing=missing))
    return out


def clean(value: Any) -> Any:
    """``value`` with NaN/inf replaced by None (strict JSON, stable text)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    return value


def build(run: Any, points: list[Any], result: Any,
          cycle_log: tuple[dict[str, Any], list[Any], list[dict[str, Any]]] | None) -> Report:
    """Normalise the inputs of :func:`app.reports.render` (see the module doc)."""
    info = {f: _get(run, f) for f in _RUN_FIELDS}
    kind = info["kind"]
    if kind not in PROCEDURES:
        raise ValueError(Msg("run {run_id!r} is a {kind!r} run; reports exist for {procedures}",
                             run_id=info['id'], kind=kind, procedures=', '.join(PROCEDURES)))
    meta = info["meta"] if isinstance(info["meta"], dict) else {}
    try:
        options = options_for(kind, meta.get("procedure_options"))
    except ValueError:
        options = options_for(kind, None)  # a report must render even with odd meta
    pts = [{"point_key": _get(p, "point_key"), "repetition": _get(p, "repetition"),
            "data": clean(_get(p, "data"))} for p in points]
    data = [p["data"] for p in pts if isinstance(p["data"], dict)]
    if result is not None:
        summary, passed = clean(_get(result, "summary")), bool(_get(result, "passed"))
        partial = False
    else:
        summary = clean(_summarize(kind, data, options, str(info["rig"])))
        passed, partial = False, True
    software = meta.get("software_version")
    if cycle_log is not None and software is None:
        software = cycle_log[0].get("software_version")
    title = _(TITLES[kind])
    header = [(_("Procedure"), title), (_("Run"), _text(info["id"])),
              (_("Bench"), _text(meta.get("bench"))),
              (_("Status"), _text(word(info["status"]))), (_("Rig"), _text(word(info["rig"]))),
              (_("Date (UTC)"), _text(date_text(info["started_at"]))),
              (_("Ended (UTC)"), _text(date_text(info["ended_at"]))),
              (_("Operator"), _text(info["operator"])), (_("Material"), _text(info["material"])),
              (_("Gate width"), _gate_text(kind, meta, options)),
              (_("Calibration version"), _text(info["calibration_version"])),
              (_("Config hash"), _text(info["config_hash"])), (_("Seed"), _text(info["seed"])),
              (_("Software version"), _text(software))]
    return Report(kind=kind, title=title, run=clean(info), header=header, points=pts,
                  summary=summary, passed=passed, reasons=_reasons(kind, summary, options),
                  partial=partial, options=options,
                  log_rows=None if cycle_log is None else cycle_log[2])
