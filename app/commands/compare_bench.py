"""``fertibench compare-bench``: controllers compared on the bench, through the engine.

Runs the engine procedure ``compare-bench`` (app.engine.procedures.compare_bench): the
same steps from rest with each controller in turn, the motor stopped and at rest between
them. With no arguments, on the configured rig:

* granular -- ``pid`` (one PID with the runtime gains [controller] kp, ki_per_s, kd_s),
  ``paper-table2`` (G Table 2 as printed), ``predictive`` (the tuned schedule: the
  store's active version, else schedule_file, else the built-in one), each stepped from
  rest to the four segment speeds 50, 35, 19, 6.5 r/min, 20 s each;
* liquid -- ``pid`` (Cohen-Coon), ``bp-pid``, ``ba-bp-pid``, each to 0.3, 0.6, 0.8 m³/h
  (the liquid paper's Tables 2-4), 90 s each; the plant is control.plants.LiquidLine
  (τ = 6 s, the identified plant L1, not the 11 s of the paper's simulation section).

A case the calibration cannot reach (below the stop voltage) is a row saying so. On the
simulated bench the engine this command starts runs as fast as possible (``--time-scale
max`` unless given); an engine it started is stopped at the end. The run is stored like
any procedure: ``fertibench report RUN_ID`` renders the overlaid responses and the
verdict table.

JSON (``--json``): ``{"run_id", "status", "rig", "unit", "rows": [{"controller", "case",
"target", "metrics", "truth_metrics", "unreachable"}], "verdict"}``; ``metrics`` are the
step metrics of ``simulate`` (rise_time_s, peak_time_s, settling_time_s, overshoot_pct,
steady_state_error, iae, itae, itse, j) on the **measured** signal, ``truth_metrics`` the
same on the simulator's truth (null on a real bench), ``unreachable`` the reason a case
was not run (else null).
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path
from typing import Any

from app import config as config_mod
from app.bounds import bound_of
from app.commands._args import plain_help, time_scale
from app.engine.procedures.compare_bench import CompareBenchOptions
from app.engine.procedures.compare_summary import CONTROLLERS, UNITS
from control.text import Msg

RIGS = ("granular", "liquid")
#: Per rig: the option holding the step targets and the one holding the hold time.
_FIELDS = {"granular": ("speeds_rpm", "speed_hold_s"), "liquid": ("flows_m3_h", "flow_hold_s")}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare-bench", help="compare controllers on the bench (engine)",
                       description=plain_help(__doc__.split("\n\n", 1)[1]),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", help="bench config TOML (default: embedded simulated bench)")
    p.add_argument("--rig", choices=RIGS, help="the rig (default: the config's bench.rig; "
                   "without --config, liquid runs the embedded simulated liquid bench)")
    p.add_argument("--controllers", metavar="A,B,...", help="granular: "
                   f"{', '.join(CONTROLLERS['granular'])}; liquid: "
                   f"{', '.join(CONTROLLERS['liquid'])} (default: all of the rig's)")
    p.add_argument("--targets", metavar="X,Y,...", help="step targets from rest, in r/min "
                   "(granular) or m³/h (liquid); default 50,35,19,6.5 or 0.3,0.6,0.8")
    p.add_argument("--hold-s", metavar="S", help="hold of each step [s]: granular [2, 600] "
                   "(default 20), liquid [10, 1200] (default 90)")
    p.add_argument("--time-scale", default=None, type=time_scale,
                   help="when this command starts the engine on the simulated bench: X "
                        "(0.1-10) or 'max' (default there: max)")
    p.add_argument("--json", action="store_true", help="print run_id and the rows as JSON")
    p.set_defaults(func=run)


def _list(option: str, text: str) -> list[str]:
    items = [x.strip() for x in text.split(",")]
    if not text.strip() or any(not x for x in items):
        raise ValueError(Msg("{option} must be a comma-separated list, got {text!r}",
                             option=option, text=text))
    return items


def build_options(rig: str, controllers: str | None, targets: str | None,
                  hold_s: str | None) -> dict[str, Any]:
    """The procedure's options from the command line (``ValueError`` naming the option
    and its range on ``rig``)."""
    options: dict[str, Any] = {}
    if controllers is not None:
        names = _list("--controllers", controllers)
        allowed = CONTROLLERS[rig]
        for name in names:
            if name not in allowed:
                raise ValueError(Msg("--controllers must name {choices} on the {rig} rig, got "
                                     "{name!r}",
                                     choices=', '.join(allowed), rig=rig, name=name))
        if len(set(names)) != len(names):
            raise ValueError(Msg("--controllers must not repeat a name, got {controllers!r}",
                                 controllers=controllers))
        options["controllers"] = names
    field, hold_field = _FIELDS[rig]
    if targets is not None:
        b = bound_of(CompareBenchOptions, field)
        assert b is not None
        values = []
        for x in _list("--targets", targets):
            try:
                v = float(x)
            except ValueError:
                v = math.nan
            if not b.contains(v) or (rig == "liquid" and not v < 1.0):
                if rig == "liquid":
                    raise ValueError(Msg("--targets values must be within [{lo:g}, 1) m³/h "
                                         "(below the pump limit) on the liquid rig, got {value!r}",
                                         lo=b.lo, value=x))
                raise ValueError(Msg("--targets values must be within [{lo:g}, {hi:g}] {unit} "
                                     "on the granular rig, got {value!r}",
                                     lo=b.lo, hi=b.hi, unit=b.unit, value=x))
            values.append(v)
        if len(values) > 12 or len(set(values)) != len(values):
            raise ValueError(Msg("--targets must list 1 to 12 distinct values, got {targets!r}",
                                 targets=targets))
        options[field] = values
    if hold_s is not None:
        b = bound_of(CompareBenchOptions, hold_field)
        assert b is not None
        try:
            v = float(hold_s)
        except ValueError:
            v = math.nan
        if not b.contains(v):
            raise ValueError(Msg("--hold-s must be within {range} on the {rig} rig, got "
                                 "{value!r}",
                                 range=b.text, rig=rig, value=hold_s))
        options[hold_field] = v
    CompareBenchOptions.from_dict(options)  # the procedure's own checks, before any engine
    return options


def _config(args: argparse.Namespace, tmp: Path) -> tuple[config_mod.Config, str | None]:
    """The config and the path the engine is started with (``--rig`` without
    ``--config``: an embedded simulated bench of that rig, written to ``tmp``)."""
    cfg = config_mod.load(args.config)
    if args.rig is None or args.rig == cfg.bench.rig:
        return cfg, args.config
    if args.config is not None:
        raise ValueError(Msg("--rig {rig}: the config {config} is for the {rig2} rig "
                             "(bench.rig); drop --rig or give a config of the {rig} rig",
                             rig=args.rig, config=args.config, rig2=cfg.bench.rig))
    path = tmp / f"{args.rig}.toml"
    path.write_text(f'[bench]\nrig = "{args.rig}"\n', encoding="utf-8")
    return config_mod.load(path), str(path)


def run(args: argparse.Namespace) -> int:
    from app.commands._headless import Responder, run_headless
    from app.engine.store import Store
    from app.reports import default_store_path

    with tempfile.TemporaryDirectory(prefix="fb-compare-") as tmp:
        cfg, config_path = _config(args, Path(tmp))
        rig = cfg.bench.rig
        options = build_options(rig, args.controllers, args.targets, args.hold_s)
        responder = Responder(argparse.Namespace(yes=False, override_reason=None,
                                                 activate=False, allow_implausible=False),
                              None)

        def start(status: dict[str, Any]) -> dict[str, Any]:
            if status.get("rig") != rig:
                raise ValueError(Msg("--rig {rig}: the running engine of bench {name!r} runs "
                                     "the {running} rig; stop it first (fertibench stop)",
                                     rig=rig, name=cfg.bench.name, running=status.get('rig')))
            return {"procedure": "compare-bench", "options": options,
                    "operator": status.get("operator_default", ""),
                    "material": status.get("material_default", "")}

        run_id = run_headless(cfg, config_path, args.time_scale, start, responder,
                              quiet=args.json, timeout_s=60.0)
    with Store(default_store_path()) as store:
        result = store.result(run_id)
        status_text = store.run(run_id).status
    summary = result.summary if result is not None else {}
    out = {"run_id": run_id, "status": status_text, "rig": rig, "unit": UNITS[rig],
           "rows": summary.get("rows", []), "verdict": summary.get("verdict")}
    if summary.get("plant"):
        out["plant"] = summary["plant"]
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        _print(out)
    return 0 if status_text == "completed" and summary.get("passed") else 1


def _fmt(x: Any, spec: str) -> str:
    return "–" if x is None else format(x, spec)


def _print(out: dict[str, Any]) -> None:
    from rich import box
    from rich.console import Console
    from rich.table import Table

    console = Console()
    table = Table(box=box.SIMPLE_HEAD, title=f"{out['run_id']} ({out['status']}): "
                  f"{out['rig']} rig, steps from rest to the target ({out['unit']}); times "
                  "in s, 2 % band; meas = measured signal, true = simulator truth")
    for col in ("controller", "target", "", "rise", "peak", "settle", "OS %", "ss err",
                "ITAE"):
        table.add_column(col, justify="left" if col in ("controller", "") else "right",
                         no_wrap=True)
    keys = (("rise_time_s", ".2f"), ("peak_time_s", ".1f"), ("settling_time_s", ".1f"),
            ("overshoot_pct", ".1f"), ("steady_state_error", ".3f"), ("itae", ".0f"))
    for r in out["rows"]:
        target = f"{r['target']:g}"
        if r.get("unreachable"):
            table.add_row(r["controller"], target, "", f"unreachable: {r['unreachable']}")
            continue
        for label, m in (("meas", r.get("metrics")), ("true", r.get("truth_metrics"))):
            if m:
                table.add_row(r["controller"], target, label,
                              *(_fmt(m.get(k), s) for k, s in keys))
    console.print(table)
    v = out.get("verdict") or {}
    for c in v.get("per_case", []):
        console.print(f"{c['case']}: best {c['best'] or '– (not run)'} ({c['basis'] or ''})")
    console.print(f"overall: {v.get('overall')}; criterion: {v.get('criterion')}")
    if out.get("plant"):
        console.print(out["plant"])
