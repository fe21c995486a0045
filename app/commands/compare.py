"""``fertibench compare``: the papers' controllers side by side on the simulated rig.

Granular rig, at the four segment targets (50, 35, 19, 6.5 r/min), Ts = 100 ms, 0-5 V
clamp, 10 s step from rest. Rows:

* ``pid`` -- the paper's trial-and-error start gains Kp = 1, Ki = 0.1, Kd = 0.1, no
  feed-forward (the paper's plain loop);
* ``ga-pid``, ``pso-pid``, ``pso-ga-pid`` -- one gain set each, tuned once at 50 r/min
  (the top segment's reference) with the paper's settings and fitness J, no
  feed-forward, and applied at every target (the paper's unsegmented controllers);
* ``segmented`` -- the schedule of ``tune --method segmented`` (PSO-GA per segment,
  fitness J, feed-forward on, the runtime controller);
* ``paper-table2`` -- G Table 2's schedule as printed, no feed-forward.

``--seed`` seeds the tuned rows (default 0). Liquid rig: the rows of the liquid
simulator (pid = the paper's incremental PID, pid-positional = the fair positional
baseline, bp-pid, ba-bp-pid; all at 0.3, 0.6, 0.8 m3/h).
JSON: {"rows": [{"controller", "target", "metrics", "bound_s"}, ...]} with the metrics
of ``simulate``; ``--csv FILE`` writes one line per row.
"""

from __future__ import annotations

import argparse
import json

from app.commands._args import plain_help, whole
from app.commands.simulate import (
    METRIC_KEYS,
    RIGS,
    bound_or_none,
    call_liquid,
    check_choice,
    fmt,
    granular_metrics,
    write_csv,
)
from app.commands.tune import progress_bar
from control.granular import GranularController
from control.pid import PAPER_START_GAINS, PIDGains
from control.schedule import PAPER_TABLE2, SEGMENT_REFERENCE_RPM, GainSchedule
from control.text import Msg
from control.tuning import tune_pid, tune_segmented

CONTROLLERS = ("pid", "ga-pid", "pso-pid", "pso-ga-pid", "segmented", "paper-table2")
SAMPLE_TIME_S = 0.1
HORIZON_S = 10.0
SINGLE_SET_TARGET_RPM = 50.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="compare the papers' controllers on the simulated rig",
                       description=plain_help(__doc__.split("\n\n", 1)[1]),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rig", default="granular", help="granular (default) or liquid")
    p.add_argument("--seed", type=whole(0, 2**32 - 1), default=0,
                   help="seed of the tuned rows (default 0)")
    p.add_argument("--csv", metavar="FILE", help="write the rows as CSV")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run)


def granular_rows(seed: int, progress=None) -> list[dict]:
    """The granular comparison rows (see the module docstring)."""
    # name -> (gains or gain schedule, feed-forward on)
    controllers: dict[str, tuple[PIDGains | GainSchedule, bool]] = {
        "pid": (PAPER_START_GAINS, False)}
    steps = 4
    for i, (name, method) in enumerate((("ga-pid", "ga"), ("pso-pid", "pso"),
                                        ("pso-ga-pid", "pso-ga"))):
        t = tune_pid(SINGLE_SET_TARGET_RPM, seed=seed, method=method, fitness="j",
                     feedforward=False, sample_time_s=SAMPLE_TIME_S)
        controllers[name] = (t.gains, False)
        if progress is not None:
            progress(i + 1, steps)
    seg = tune_segmented(seed, fitness="j", feedforward=True, sample_time_s=SAMPLE_TIME_S)
    if progress is not None:
        progress(steps, steps)
    controllers["segmented"] = (seg.schedule, True)
    controllers["paper-table2"] = (PAPER_TABLE2, False)
    rows = []
    for name in CONTROLLERS:
        gains, ff = controllers[name]
        for target in SEGMENT_REFERENCE_RPM:
            _, metrics = granular_metrics(GranularController(gains, feedforward=ff), target,
                                          sample_time_s=SAMPLE_TIME_S, horizon_s=HORIZON_S)
            rows.append({"controller": name, "target": target, "metrics": metrics,
                         "bound_s": bound_or_none(target, SAMPLE_TIME_S)})
    return rows


def run(args: argparse.Namespace) -> int:
    rig = check_choice("--rig", args.rig, RIGS)
    if args.seed < 0:
        raise ValueError(Msg("--seed must be >= 0, got {seed}", seed=args.seed))
    if rig == "granular":
        with progress_bar(not args.json, "tuning the compared controllers") as tick:
            result = {"rows": granular_rows(args.seed, tick)}
    else:
        result = call_liquid("compare", args, seed=args.seed)
    rows = result.get("rows", [])
    if args.csv:
        keys = list(METRIC_KEYS)
        for r in rows:  # the liquid rows may carry other metric names
            keys += [k for k in r.get("metrics", {}) if k not in keys]
        write_csv(args.csv, ["controller", "target", *keys, "bound_s"],
                  [[r["controller"], r["target"], *(r["metrics"].get(k) for k in keys),
                    r.get("bound_s")] for r in rows])
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    _print(rig, rows)
    return 0


def _print(rig: str, rows: list[dict]) -> None:
    from rich import box
    from rich.console import Console
    from rich.table import Table

    unit = "r/min" if rig == "granular" else "m3/h"
    title = f"{rig} rig: controllers compared (times in s, 2 % band"
    title += ", Ts = 100 ms)" if rig == "granular" else ")"
    table = Table(box=box.SIMPLE_HEAD, title=title)
    table.add_column("controller", no_wrap=True, min_width=14)
    for col in (unit, "rise", "peak", "settle", "bound", "OS %", "ss err", "J"):
        table.add_column(col, justify="right", no_wrap=True, min_width=5)
    for r in rows:
        m = r["metrics"]
        table.add_row(r["controller"], f"{r['target']:g}", fmt(m.get("rise_time_s"), ".2f"),
                      fmt(m.get("peak_time_s"), ".1f"), fmt(m.get("settling_time_s"), ".1f"),
                      fmt(r.get("bound_s"), ".1f"), fmt(m.get("overshoot_pct"), ".2f"),
                      fmt(m.get("steady_state_error"), ".3f"), fmt(m.get("j"), ".3g"))
    Console().print(table)
