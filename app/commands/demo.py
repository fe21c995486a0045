"""``fertibench demo``: the embedded simulated granular bench, headless.

Runs the four segment targets of G Table 2 (50, 35, 19, 6.5 r/min) under the controller
the engine runs by default -- the Hall-predictive segmented PID with the built-in
schedule -- on the sensor-faithful loop (simulated Hall edges and PLC registers, the
paper's plant) and prints the step metrics of the true speed beside the minimum-time
bound.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from rich.console import Console
from rich.table import Table

from app.commands._args import plain_help
from control import hall_sim as hs
from control.calibration import PAPER_CALIBRATION
from control.granular import minimum_time_bound_s
from control.hall_control import HALL_DEFAULT, model_vector, segment_params
from control.metrics import step_metrics
from control.schedule import SEGMENT_REFERENCE_RPM

CONTROLLER_NAME = ("predictive segmented PID, built-in schedule (what the engine runs), "
                   "Hall sensor model")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="simulate the granular bench headless (the default off a terminal)",
                       description=plain_help(__doc__.split("\n\n")[1]))
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run_demo)


def demo_rows() -> list[dict]:
    rows = []
    model = model_vector(PAPER_CALIBRATION)
    for target in SEGMENT_REFERENCE_RPM:
        volts = PAPER_CALIBRATION.check_reachable_speed(target).voltage_v
        seg = HALL_DEFAULT.segments[HALL_DEFAULT.index_for(volts)]
        t, n, _, _ = hs.simulate_hall(model, hs.HallPlant(), np.array(segment_params(seg)),
                                      hs.HallCase(target, horizon_s=12.0))
        m = step_metrics(t, n, target)
        rows.append({"target_rpm": target, "target_voltage_v": volts,
                     "bound_s": minimum_time_bound_s(target), "metrics": m.to_dict(),
                     "controller": CONTROLLER_NAME})
    return rows


def _fmt(x: float | None, spec: str) -> str:
    return "never" if x is None else format(x, spec)


def run_demo(args: argparse.Namespace) -> int:
    rows = demo_rows()
    if getattr(args, "json", False):
        print(json.dumps({"rows": rows}, indent=2))
        return 0
    table = Table(title=f"Simulated granular bench: {CONTROLLER_NAME}, Ts = 100 ms")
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
