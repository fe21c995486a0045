"""``fertibench demo``: the embedded simulated granular bench, headless.

Runs the four segment targets of G Table 2 (50, 35, 19, 6.5 r/min) under the default
controller (feed-forward + PI at the PLC's 100 ms) on the paper's plant and prints the
step metrics beside the minimum-time bound.
"""

from __future__ import annotations

import argparse
import json

from rich.console import Console
from rich.table import Table

from control.granular import GranularController, minimum_time_bound_s, simulate_granular
from control.metrics import step_metrics
from control.schedule import SEGMENT_REFERENCE_RPM


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="simulate the granular bench headless (the default off a terminal)",
                       description=__doc__.split("\n\n")[1])
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run_demo)


def demo_rows() -> list[dict]:
    rows = []
    for target in SEGMENT_REFERENCE_RPM:
        ctl = GranularController()
        res = simulate_granular(ctl, target, horizon_s=6.0)
        m = step_metrics(res.t_s, res.speed_rpm, target)
        rows.append({"target_rpm": target, "target_voltage_v": ctl.target_voltage_v,
                     "bound_s": minimum_time_bound_s(target), "metrics": m.to_dict()})
    return rows


def _fmt(x: float | None, spec: str) -> str:
    return "never" if x is None else format(x, spec)


def run_demo(args: argparse.Namespace) -> int:
    rows = demo_rows()
    if getattr(args, "json", False):
        print(json.dumps({"rows": rows}, indent=2))
        return 0
    table = Table(title="Simulated granular bench: default controller (FF + PI, Ts = 100 ms)")
    for col in ("target r/min", "target V", "bound s", "rise 10-90 % s", "settling 2 % s",
                "overshoot %", "ss error r/min", "IAE"):
        table.add_column(col, justify="right")
    for r in rows:
        m = r["metrics"]
        table.add_row(f"{r['target_rpm']:g}", f"{r['target_voltage_v']:.3f}",
                      f"{r['bound_s']:.1f}", _fmt(m["rise_time_s"], ".2f"),
                      _fmt(m["settling_time_s"], ".1f"), f"{m['overshoot_pct']:.2f}",
                      f"{m['steady_state_error']:.3f}", f"{m['iae']:.2f}")
    Console().print(table)
    return 0
