"""``fertibench simulate``: one closed-loop step test on the simulated rig.

Granular rig (target in r/min), from rest, at the controller's sample time (100 ms):

* ``--controller predictive`` (the default, what the engine runs): the Hall-predictive
  segmented PID with the built-in schedule (or ``--schedule`` FILE with correction gains)
  on the *sensor-faithful* loop -- simulated Hall edges and PLC registers
  (control.hall_sim) -- on the paper's plant scaled by ``--plant-gain``,
  ``--plant-dead-zone-v``, ``--plant-lag`` (relative to the calibration); the metrics are
  on the true speed. This predicts what the engine does on the simulated bench.
* ``--controller pid`` / ``segmented``: a plain PID (``--kp/--ki/--kd``, per-second gains;
  defaults: the ideal-sensor deadbeat gains ``control.granular.DEFAULT_GAINS``) or the
  paper's Table 2 (or ``--schedule``) on an *ideal* sensor (the exact speed every
  100 ms) -- the papers' setting, not what the engine can run on Hall edges. Feed-forward
  is on by default (``--no-feedforward`` for the paper's plain PID loop).

Liquid rig (target in m3/h): dispatched to the liquid simulator (pid = the paper's
incremental PID, pid-positional = positional PID with derivative on measurement and
conditional integration, the fair baseline; bp-pid, ba-bp-pid).

JSON (``--json``): {"metrics": {rise_time_s, peak_time_s, settling_time_s, overshoot_pct,
steady_state_error, iae, itae, itse, j}, "bound_s", "rig", "controller",
"controller_name", "sensor" (hall | ideal), "target", "sample_time_s", "horizon_s"}. Settling uses the 2 % band, rise time is 10-90 %, J is the
granular paper's G8 on this run's horizon; bound_s is the minimum-time bound (granular).
``--csv FILE`` writes the trajectory: t_s, target, measured, output (V or m3/h command).
"""

from __future__ import annotations

import argparse
import csv
import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from app.commands._args import number, plain_help
from app.config import read_input_file
from control import _validate as v
from control import hall_sim as hs
from control.calibration import PAPER_CALIBRATION
from control.granular import (
    DEFAULT_GAINS,
    GranularController,
    minimum_time_bound_s,
    simulate_granular,
)
from control.hall_control import HALL_DEFAULT, model_vector, segment_params
from control.metrics import granular_fitness_j, step_metrics
from control.pid import PIDGains
from control.schedule import PAPER_TABLE2, GainSchedule
from control.text import Msg

RIGS = ("granular", "liquid")
CONTROLLERS = ("predictive", "pid", "segmented", "pid-positional", "bp-pid", "ba-bp-pid")
GRANULAR_CONTROLLERS = ("predictive", "pid", "segmented")
GRANULAR_HORIZON_S = 10.0
MAX_HORIZON_S = 3600.0
SAMPLE_TIME_S = 0.1
#: Ranges of the numeric options (argparse types; the predictive plant's are checked
#: again where the plant is built).
TARGET_MAX = 1e4  # r/min or m3/h: the rig's own check then says what is reachable
GAIN_RANGE = (0.0, 100.0)  # kp, ki, kd (as [controller] in the bench config)
SAMPLE_TIME_RANGE_S = (0.01, 1.0)
PLANT_GAIN_RANGE = (0.5, 1.5)
PLANT_DEAD_ZONE_RANGE_V = (-1.0, 1.0)
PLANT_LAG_RANGE = (0.2, 5.0)
METRIC_KEYS = ("rise_time_s", "peak_time_s", "settling_time_s", "overshoot_pct",
               "steady_state_error", "iae", "itae", "itse", "j")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="simulate one closed-loop step test",
                       description=plain_help(__doc__.split("\n\n", 1)[1]),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rig", default="granular", help="granular (default) or liquid")
    p.add_argument("--controller", default=None,
                   help="granular: predictive (default, what the engine runs), pid, "
                        "segmented (ideal sensor); liquid: pid (default, incremental), "
                        "pid-positional, bp-pid, ba-bp-pid")
    p.add_argument("--target", type=number(0.0, TARGET_MAX, lo_open=True), required=True,
                   help="setpoint: shaft speed r/min (granular) or flow m3/h (liquid)")
    p.add_argument("--kp", type=number(*GAIN_RANGE),
                   help="proportional gain (granular: V per r/min), 0-100")
    p.add_argument("--ki", type=number(*GAIN_RANGE, "1/s"),
                   help="integral gain per second (ki_per_s), 0-100")
    p.add_argument("--kd", type=number(*GAIN_RANGE, "s"),
                   help="derivative gain in seconds (kd_s), 0-100")
    p.add_argument("--feedforward", action=argparse.BooleanOptionalAction, default=None,
                   help="add the calibration's target voltage (granular default: on)")
    p.add_argument("--sample-time-s", type=number(*SAMPLE_TIME_RANGE_S, "s"), default=None,
                   help=f"controller sample time [s], 0.01-1 (granular default "
                        f"{SAMPLE_TIME_S:g})")
    p.add_argument("--horizon-s", type=number(0.0, MAX_HORIZON_S, "s", lo_open=True),
                   default=None, help=f"simulated time [s], up to {MAX_HORIZON_S:g} "
                                      f"(granular default {GRANULAR_HORIZON_S:g})")
    p.add_argument("--schedule", metavar="FILE",
                   help="TOML gain schedule from `fertibench tune --out` (segmented)")
    p.add_argument("--plant-gain", type=number(*PLANT_GAIN_RANGE), default=None,
                   help="predictive: true n(Vc) gain / the calibration's, 0.5-1.5 (default 1)")
    p.add_argument("--plant-dead-zone-v", type=number(*PLANT_DEAD_ZONE_RANGE_V, "V"),
                   default=None, help="predictive: true dead-zone shift [V], -1-1 (default 0)")
    p.add_argument("--plant-lag", type=number(*PLANT_LAG_RANGE), default=None,
                   help="predictive: true lag / the model's, 0.2-5 (default 1)")
    p.add_argument("--csv", metavar="FILE", help="write the trajectory as CSV")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run)


# ----------------------------------------------------------------------------- helpers
def check_choice(flag: str, value: str, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ValueError(Msg("{flag} must be one of {choices}, got {value!r}",
                             flag=flag, choices=', '.join(choices), value=value))
    return value


def positive_option(flag: str, value: float | None, default: float) -> float:
    if value is None:
        return default
    if not value > 0.0:  # NaN fails too
        raise ValueError(Msg("{flag} must be > 0, got {value:g}", flag=flag, value=value))
    return float(value)


def load_schedule(path: str) -> GainSchedule:
    """A schedule from a TOML file in the GainSchedule.to_dict layout."""
    try:
        data = tomllib.loads(read_input_file(path, "--schedule"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(Msg("--schedule {path}: not valid TOML ({exc})", path=path, exc=exc)) from None
    try:
        return GainSchedule.from_dict(data)
    except (ValueError, TypeError) as exc:
        raise ValueError(Msg("--schedule {path}: {exc}", path=path, exc=exc)) from None


def granular_metrics(controller: GranularController, target_rpm: float, *,
                     sample_time_s: float, horizon_s: float) -> tuple[Any, dict]:
    """Run the loop; return the trajectory and the contract's metrics dict."""
    res = simulate_granular(controller, target_rpm, sample_time_s=sample_time_s,
                            horizon_s=horizon_s)
    m = step_metrics(res.t_s, res.speed_rpm, target_rpm).to_dict()
    m["j"] = granular_fitness_j(res.t_s, res.speed_rpm, target_rpm)
    return res, {k: m[k] for k in METRIC_KEYS}


def bound_or_none(target_rpm: float, sample_time_s: float) -> float | None:
    try:
        return minimum_time_bound_s(target_rpm, sample_time_s=sample_time_s)
    except ValueError:
        return None


def write_csv(path: str, header: list[str], rows) -> None:
    try:
        with Path(path).open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            w.writerows(rows)
    except OSError as exc:
        raise ValueError(Msg("--csv {path}: {error}", path=path, error=exc.strerror or str(exc))) from None


def fmt(x: float | None, spec: str = ".3f") -> str:
    return "never" if x is None else format(x, spec)


# ----------------------------------------------------------------------------- command
def _granular_controller(args: argparse.Namespace, feedforward: bool) -> GranularController:
    gains_given = [x is not None for x in (args.kp, args.ki, args.kd)]
    if args.controller == "pid":
        if args.schedule:
            raise ValueError(Msg("--schedule applies to --controller segmented only"))
        d = DEFAULT_GAINS
        gains = PIDGains(d.kp if args.kp is None else args.kp,
                         d.ki_per_s if args.ki is None else args.ki,
                         d.kd_s if args.kd is None else args.kd)
        return GranularController(gains, feedforward=feedforward)
    if any(gains_given):
        raise ValueError(Msg("--kp/--ki/--kd apply to --controller pid only (segmented takes "
                             "its gains from the schedule)"))
    schedule = load_schedule(args.schedule) if args.schedule else PAPER_TABLE2
    return GranularController(schedule, feedforward=feedforward)


def _predictive(args: argparse.Namespace, ts: float,
                horizon: float) -> tuple[dict, list[list[float]]]:
    """The engine's controller on the sensor-faithful loop (module docstring)."""
    if any(x is not None for x in (args.kp, args.ki, args.kd)):
        raise ValueError(Msg("--kp/--ki/--kd apply to --controller pid; the predictive "
                             "controller takes its gains from the schedule (--schedule)"))
    if args.feedforward is False:
        raise ValueError(Msg("--no-feedforward does not apply to --controller predictive (its "
                             "feed-forward is the model it predicts with)"))
    if ts != SAMPLE_TIME_S:
        raise ValueError(Msg("--sample-time-s: the predictive controller runs at the PLC's "
                             "{sample_time_s:g} s",
                             sample_time_s=SAMPLE_TIME_S))
    schedule = load_schedule(args.schedule) if args.schedule else HALL_DEFAULT
    if not schedule.predictive:
        raise ValueError(Msg("--schedule: every segment needs a correction gain for the "
                             "predictive controller (a schedule from tune --method robust)"))
    plant = hs.HallPlant(
        v.in_range("--plant-gain", 1.0 if args.plant_gain is None else args.plant_gain,
                   *PLANT_GAIN_RANGE),
        v.in_range("--plant-dead-zone-v", args.plant_dead_zone_v or 0.0,
                   *PLANT_DEAD_ZONE_RANGE_V, "V"),
        v.in_range("--plant-lag", 1.0 if args.plant_lag is None else args.plant_lag,
                   *PLANT_LAG_RANGE))
    cal = PAPER_CALIBRATION
    reach = cal.check_reachable_speed(args.target)
    seg = schedule.segments[schedule.index_for(reach.voltage_v)]
    case = hs.HallCase(reach.speed_rpm, horizon_s=horizon)
    t, n, u, _ = hs.simulate_hall(model_vector(cal), plant, np.array(segment_params(seg)),
                                  case)
    m = step_metrics(t, n, args.target).to_dict()
    m["j"] = granular_fitness_j(t, n, args.target)
    source = args.schedule or "built-in HALL_DEFAULT"
    out = {"metrics": {k: m[k] for k in METRIC_KEYS},
           "bound_s": bound_or_none(args.target, ts), "rig": "granular",
           "controller": "predictive", "sensor": "hall",
           "controller_name": f"predictive segmented PID ({source}, segment "
                              f"{seg.low:g}-{seg.high:g} V: kp {seg.gains.kp:g}, ki "
                              f"{seg.gains.ki_per_s:g}/s, kd {seg.gains.kd_s:g} s, "
                              f"correction {seg.correction:g}), Hall sensor model",
           "target": float(args.target), "sample_time_s": ts, "horizon_s": horizon}
    rows = [[float(a), float(args.target), float(b), float(c)]
            for a, b, c in zip(t, n, u, strict=True)]
    return out, rows


def simulate_granular_args(args: argparse.Namespace) -> tuple[dict, list[list[float]]]:
    """The JSON contract and the CSV rows for a granular run."""
    args.controller = args.controller or "predictive"
    check_choice("--controller", args.controller, CONTROLLERS)
    if args.controller not in GRANULAR_CONTROLLERS:
        raise ValueError(Msg("--controller {controller} is a liquid-rig controller; the "
                             "granular rig takes {choices}",
                             controller=args.controller,
                             choices=' or '.join(GRANULAR_CONTROLLERS)))
    ts = positive_option("--sample-time-s", args.sample_time_s, SAMPLE_TIME_S)
    horizon = positive_option("--horizon-s", args.horizon_s, GRANULAR_HORIZON_S)
    if horizon > MAX_HORIZON_S:
        raise ValueError(Msg("--horizon-s must be within (0, {hi:g}] s, got "
                             "{horizon:g}",
                             hi=MAX_HORIZON_S, horizon=horizon))
    if not SAMPLE_TIME_RANGE_S[0] <= ts <= SAMPLE_TIME_RANGE_S[1]:
        raise ValueError(Msg("--sample-time-s must be within [{lo:g}, {hi:g}] s, got {value:g}",
                             lo=SAMPLE_TIME_RANGE_S[0], hi=SAMPLE_TIME_RANGE_S[1], value=ts))
    if args.controller == "predictive":
        return _predictive(args, ts, horizon)
    for flag, given in (("--plant-gain", args.plant_gain),
                        ("--plant-dead-zone-v", args.plant_dead_zone_v),
                        ("--plant-lag", args.plant_lag)):
        if given is not None:
            raise ValueError(Msg("{flag} applies to --controller predictive (the Hall loop)",
                                 flag=flag))
    feedforward = True if args.feedforward is None else bool(args.feedforward)
    controller = _granular_controller(args, feedforward)
    res, metrics = granular_metrics(controller, args.target, sample_time_s=ts,
                                    horizon_s=horizon)
    if args.controller == "pid":
        g = controller.pid.gains
        name = f"pid kp {g.kp:g}, ki {g.ki_per_s:g}/s, kd {g.kd_s:g} s"
    else:
        name = f"segmented ({args.schedule or 'paper Table 2'})"
    name += f"{', feed-forward' if feedforward else ''}, ideal sensor"
    out = {"metrics": metrics, "bound_s": bound_or_none(args.target, ts), "rig": "granular",
           "controller": args.controller, "controller_name": name, "sensor": "ideal",
           "target": float(args.target), "sample_time_s": ts, "horizon_s": horizon}
    rows = [[float(t), float(args.target), float(y), float(u)]
            for t, y, u in zip(res.t_s, res.speed_rpm, res.voltage_v, strict=True)]
    return out, rows


def call_liquid(name: str, args: argparse.Namespace, *positional, **options) -> dict:
    """Call ``app.commands._liquid.<name>``, imported lazily (the liquid side is separate).

    The liquid back end takes keyword arguments; options left at None are not passed,
    so its own defaults apply. (Should it take the parsed namespace instead -- its first
    parameter named ``args`` -- the namespace is passed.)
    """
    import inspect

    from app.commands import _liquid

    fn = getattr(_liquid, name)
    params = list(inspect.signature(fn).parameters)
    if params and params[0] == "args":
        return dict(fn(args))
    return dict(fn(*positional, **{k: x for k, x in options.items() if x is not None}))


def _liquid(args: argparse.Namespace) -> tuple[dict, list[list[float]] | None]:
    args.controller = args.controller or "pid"
    if args.controller == "predictive":
        raise ValueError(Msg("--controller predictive is the granular rig's; the liquid rig "
                             "takes pid, pid-positional, bp-pid, ba-bp-pid"))
    for flag, given in (("--plant-gain", args.plant_gain),
                        ("--plant-dead-zone-v", args.plant_dead_zone_v),
                        ("--plant-lag", args.plant_lag)):
        if given is not None:
            raise ValueError(Msg("{flag} applies to the granular rig only", flag=flag))
    if args.feedforward is not None:
        raise ValueError(Msg("--feedforward/--no-feedforward apply to the granular rig only"))
    if args.schedule:
        raise ValueError(Msg("--schedule applies to the granular rig only"))
    result = call_liquid("simulate", args, args.controller, args.target, kp=args.kp,
                         ki=args.ki, kd=args.kd, sample_time_s=args.sample_time_s,
                         horizon_s=args.horizon_s)
    traj = result.pop("trajectory", None)
    result.setdefault("controller_name", {"pid": "incremental PID, Cohen-Coon gains (L9)",
                                          "pid-positional": "positional PID (derivative on "
                                          "measurement, conditional integration), "
                                          "Cohen-Coon gains (L9)",
                                          "bp-pid": "BP-neural-network PID",
                                          "ba-bp-pid": "BA-optimised BP-neural-network PID"}
                      .get(str(result.get("controller")), str(result.get("controller"))))
    result.setdefault("sensor", "ideal")
    rows: list[list[float]] | None = None  # (t_s, target, measured, output) per sample
    if traj is not None:
        target = traj.get("target", [result.get("target")] * len(traj["t_s"]))
        rows = [list(r) for r in zip(traj["t_s"], target, traj["measured"], traj["output"],
                                     strict=True)]
    return result, rows


def run(args: argparse.Namespace) -> int:
    check_choice("--rig", args.rig, RIGS)
    if args.horizon_s is not None:
        positive_option("--horizon-s", args.horizon_s, 0.0)
    if args.sample_time_s is not None:
        positive_option("--sample-time-s", args.sample_time_s, 0.0)
    rows: list[list[float]] | None  # the CSV rows; None when there is no trajectory
    if args.rig == "granular":
        out, rows = simulate_granular_args(args)
    else:
        out, rows = _liquid(args)
    if args.csv and rows is not None:
        write_csv(args.csv, ["t_s", "target", "measured", "output"], rows)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    _print_table(out)
    return 0


def _print_table(out: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    unit = "r/min" if out.get("rig") == "granular" else "m3/h"
    table = Table(title=f"{out.get('rig')} rig, "
                        f"{out.get('controller_name') or out.get('controller')}, target "
                        f"{out.get('target'):g} {unit}, Ts = {out.get('sample_time_s')} s")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for k, val in out["metrics"].items():
        table.add_row(k, fmt(val, ".4g") if isinstance(val, (float, int)) or val is None
                      else str(val))
    table.add_row("minimum-time bound s", fmt(out.get("bound_s"), ".1f"))
    Console().print(table)
