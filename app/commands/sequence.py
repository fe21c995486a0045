"""``fertibench sequence run|check FILE``: a scripted bench sequence (TOML).

FILE holds [[step]] tables, run in order; each has exactly one target key and hold_s
[s], or wait = "operator": rate_kg_h (manual total kg/h), speed_rpm (shaft r/min),
voltage_v (open loop V), rate_kg_ha (kg/ha in auto mode) with speed_kmh (a fixed ground
speed) or speed_trace (a CSV t_s,speed_kmh relative to FILE, replayed: interpolated and
fed to auto mode each cycle), flow_m3_h (the liquid rig's line flow m^3/h: a liquid
bench runs flow steps and waits only); a label is optional. Examples: docs/sequences/.

``run`` starts the engine's ``sequence`` procedure (on the simulated bench an engine this
command starts runs at --time-scale max) and follows it; the engine runs it, so it goes
on if this client goes away. Operator waits need --yes headless. It prints the per-step
metrics (--json: {run_id, status, steps: [{index, kind, label, target, unit, metrics}]}).
Every step is stored when it ends: ``--resume RUN_ID`` continues an aborted run at its
first unfinished step. ``check`` validates FILE only (whether the calibration reaches
each target is checked by the engine when the run starts, before anything moves).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from rich.console import Console
from rich.table import Table

from app import config as config_mod
from app.commands._args import plain_help, time_scale
from app.i18n import render
from control.text import Msg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sequence", help="run or check a scripted sequence (TOML steps)",
                       description=plain_help(__doc__.split("\n\n", 1)[1]),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("action", choices=("run", "check"))
    p.add_argument("file", nargs="?", help="the sequence TOML (run: optional with --resume)")
    p.add_argument("--config", help="bench config TOML (default: embedded simulated bench)")
    p.add_argument("--resume", metavar="RUN_ID", help="continue an aborted sequence run")
    p.add_argument("--time-scale", default=None, type=time_scale,
                   help="when this command starts the engine on the simulated bench: X "
                        "(0.1-10) or 'max' (default there: max)")
    p.add_argument("--yes", action="store_true", help="confirm the operator waits")
    p.add_argument("--json", action="store_true", help="print the run and its steps as JSON")
    p.set_defaults(func=run)


def _load(path: str) -> dict[str, Any]:
    from app.engine.procedures.sequence_files import load_sequence_file

    return load_sequence_file(path)


def run(args: argparse.Namespace) -> int:
    if args.action == "check":
        if not args.file:
            raise ValueError(Msg("sequence check needs FILE"))
        return _check(args)
    if not args.file and not args.resume:
        raise ValueError(Msg("sequence run needs FILE (or --resume RUN_ID)"))
    return _run(args)


def _check(args: argparse.Namespace) -> int:
    from app.engine.procedures.sequence_steps import parse_steps

    options = _load(args.file)
    steps = parse_steps(options["steps"])
    if args.json:
        print(json.dumps({"source": options["source"], "steps": [
            {"index": s.index, "kind": s.kind, "label": s.label, "target": s.value,
             "unit": s.unit, "hold_s": s.hold_s} for s in steps]}, indent=2))
    else:
        for s in steps:
            print(s.describe() + (f" ({s.label})" if s.label else ""))
        print(f"{args.file}: {len(steps)} step(s), valid")
    return 0


def _check_resume(run_id: str, file_options: dict[str, Any] | None) -> None:
    """``--resume RUN_ID`` names a sequence run of this bench; with FILE too, the file
    must still hold the steps the run started with."""
    from app.engine.procedures import options_for
    from app.engine.store import NotFound, Store
    from app.reports import default_store_path

    with Store(default_store_path()) as store:
        try:
            found = store.run(run_id)
        except NotFound:
            raise ValueError(Msg("--resume: unknown run id {run_id!r} (fertibench history "
                                 "lists the runs)",
                                 run_id=run_id)) from None
    if found.kind != "sequence":
        raise ValueError(Msg("--resume: run {run_id!r} is a {kind} run, not a sequence",
                             run_id=run_id, kind=found.kind))
    stored = (found.meta or {}).get("procedure_options")
    if file_options is not None and options_for("sequence", file_options) != \
            options_for("sequence", stored):
        raise ValueError(Msg("--resume: the file's steps differ from those run {run_id} "
                             "started with (give --resume without FILE to continue the stored "
                             "steps)",
                             run_id=run_id))


def _run(args: argparse.Namespace) -> int:
    from app.commands._headless import Responder, run_headless
    from app.engine.procedures import options_for
    from app.engine.store import Store
    from app.reports import default_store_path

    cfg = config_mod.load(args.config)
    options = _load(args.file) if args.file else None
    # Bad files or run ids are refused here, before an engine is started for nothing.
    if args.resume:
        _check_resume(args.resume, options)
    else:
        options_for("sequence", options)
    answers = argparse.Namespace(yes=args.yes, override_reason=None, activate=False,
                                 allow_implausible=False)
    responder = Responder(answers, None)

    def start(offered: dict[str, Any]) -> dict[str, Any]:
        if args.resume:
            return {"resume_run_id": args.resume}
        return {"procedure": "sequence", "options": options,
                "operator": offered.get("operator_default", ""),
                "material": offered.get("material_default", "")}

    run_id = run_headless(cfg, args.config, args.time_scale, start, responder,
                          quiet=args.json)
    with Store(default_store_path()) as store:
        result = store.result(run_id)
        found = store.run(run_id)
        points = [p.data for p in store.points(run_id, "sequence")]
        opts = options_for("sequence", (found.meta or {}).get("procedure_options"))
    if result is not None:
        summary = result.summary
    else:  # aborted: the steps stored so far
        from app.engine.procedures.sequence import SequenceOptions, summarize_sequence

        assert isinstance(opts, SequenceOptions)
        summary = summarize_sequence(points, opts)
    out = {"run_id": run_id, "status": found.status, **summary}
    if responder.problem:
        out["problem"] = responder.problem
    if args.json:
        print(json.dumps(out, indent=2, default=str))
    else:
        _print(out)
    return 0 if found.status == "completed" else 1


#: Metrics shown in the table by step kind: (key, label, unit); all of them are in --json.
_SHOWN = {
    "step": (("rise_time_s", "rise", "s"), ("settling_time_s", "settling", "s"),
             ("overshoot_pct", "overshoot", "%"), ("steady_state_error", "error", "r/min")),
    "flow": (("rise_time_s", "rise", "s"), ("settling_time_s", "settling", "s"),
             ("overshoot_pct", "overshoot", "%"), ("steady_state_error", "error", "m^3/h")),
    "voltage_v": (("speed_mean_rpm", "mean", "r/min"), ("speed_std_rpm", "SD", "r/min")),
    "trace": (("lag_s", "lag", "s"), ("mean_abs_error_pct", "mean |error|", "%"),
              ("max_abs_error_pct", "max |error|", "%")),
}


def _metrics_text(step: dict[str, Any]) -> tuple[str, str]:
    """(measured, truth) one-line texts of a step's main metrics."""
    m = step.get("metrics") or {}
    kind = step["kind"]
    group = kind if kind == "voltage_v" else "flow" if kind == "flow_m3_h" and m else \
        "trace" if "lag_s" in m else "step" if m else None
    if group is None:
        return "", ""

    def text(d: dict[str, Any]) -> str:
        return ", ".join(f"{label} {'–' if d.get(k) is None else format(d[k], '.3g')} {unit}"
                         for k, label, unit in _SHOWN[group])
    return text(m), text(m["truth"]) if isinstance(m.get("truth"), dict) else ""


def _print(out: dict[str, Any]) -> None:
    table = Table(title=f"{out['run_id']} ({out['status']}): {out.get('source', '')}")
    for col in ("step", "kind", "target", "label", "measured", "truth (simulator)"):
        table.add_column(col, justify="right" if col in ("step", "target") else "left")
    for s in out.get("steps", []):
        target = "" if s.get("target") is None else f"{s['target']:g} {s['unit']}"
        table.add_row(str(s["index"]), s["kind"], target, s.get("label") or "",
                      *_metrics_text(s))
    Console(width=160).print(table)
    if out.get("problem"):
        Console(stderr=True).print(render(Msg("problem: {problem}", problem=out["problem"])),
                                   markup=False)
