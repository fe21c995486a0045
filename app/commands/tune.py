"""``fertibench tune``: seeded tuning of the rigs' controllers (same seed, same result).

Granular rig (``--rig granular``, the default), at the PLC's 100 ms on the paper's plant:

* ``--method ga|pso|pso-ga`` tunes one PID gain set at ``--target`` (default 50 r/min)
  with the paper's settings: GA 50 x 200, crossover 0.7, mutation 0.1; PSO 10 x 50,
  c1 = c2 = 0.5, inertia 0.9 -> 0.6; PSO-GA seeds the PSO with the GA's 10 best. Defaults
  are the paper's loop: fitness J, no feed-forward.
* ``--method segmented`` tunes the four-segment schedule (G 3.4; 5, 4, 3, 2, 1.5 V)
  with PSO-GA at 50, 35, 19, 6.5 r/min, 5 runs per segment, keeping the best, with
  feed-forward on (the runtime controller) and the paper's fitness J by default: with
  feed-forward J already settles every segment at the minimum-time bound.
  ``--fitness time-optimal`` ranks settling time first (ITAE breaks ties, overshoot
  above 2 % penalised) and reaches the same bound. ``--out FILE`` writes the schedule as
  TOML for ``simulate --schedule`` and the parameters screen.
* ``--method robust`` tunes the schedule the engine runs (the Hall-predictive segmented
  PID, control.robust_tuning): PSO-GA per segment on the sensor-faithful kernel (Hall
  edges, PLC registers, the compiled controller) over the narrow plant grid (gain
  +-5 %, dead zone +-0.05 V, lag +-20 %), from rest and from the neighbouring segments;
  the paper's J is reported beside the robust fitness. ``--save`` stores it as a
  schedule version of the bench's store and prints the diff against the one that runs;
  ``--activate`` makes it live (a running engine switches at once). ``--plant
  identified`` tunes on the bench's identified plant model (``procedure identify``: the
  store's active plant-model version, or ``--plant N`` for version N): the controller's
  model is then that plant -- its n(Vc), dead zone and lag, as the engine runs it once
  the model is live -- and the plant grid is centred on it (identify -> tune -> verify).
* ``--rastrigin``: GA vs PSO vs PSO-GA on the 2-D Rastrigin function (G16), population
  50, 100 iterations: final error and first iteration below 1e-6.

Liquid rig: ``--rig liquid --method cohen-coon|ba-bp`` (dispatched to the liquid side).
Fitness names: j (paper's G8, default), time-optimal, itae.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import tomli_w

from app import config as config_mod
from app.commands._args import number, plain_help, whole
from app.commands.simulate import (
    MAX_HORIZON_S,
    RIGS,
    SAMPLE_TIME_RANGE_S,
    TARGET_MAX,
    call_liquid,
    check_choice,
    fmt,
    granular_metrics,
    positive_option,
)
from control.calibration import PAPER_CALIBRATION
from control.granular import GranularController, minimum_time_bound_s
from control.popsim import FITNESS_NAMES
from control.robust_tuning import ROBUST_SEARCH, tune_robust_segmented
from control.schedule import GainSchedule
from control.text import Msg
from control.tuning import (
    METHODS,
    TUNING_HORIZON_S,
    SearchSettings,
    rastrigin_check,
    tune_pid,
    tune_segmented,
)

GRANULAR_METHODS = (*METHODS, "segmented", "robust")
LIQUID_METHODS = ("cohen-coon", "ba-bp")
EVAL_HORIZON_S = 10.0
PAPER = SearchSettings()
SEED_MAX = 2**32 - 1  # as simulator.seed in the bench config
SEARCH_MAX = 100_000  # population, generations, particles, iterations


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tune", help="tune PID gains / the segmented schedule (seeded)",
                       description=plain_help(__doc__.split("\n\n", 1)[1]),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rig", default="granular", help="granular (default) or liquid")
    p.add_argument("--method", help="granular: ga, pso, pso-ga, segmented; "
                                    "liquid: cohen-coon, ba-bp")
    p.add_argument("--seed", type=whole(0, SEED_MAX), default=None,
                   help="seed of every random draw (0 to 2**32-1); needed by every method "
                        "but cohen-coon, a formula")
    p.add_argument("--fitness", default=None,
                   help=f"fitness to minimise: {', '.join(FITNESS_NAMES)} (default j)")
    p.add_argument("--target", type=number(0.0, TARGET_MAX, lo_open=True), default=None,
                   help="tuning target r/min for ga/pso/pso-ga (default 50)")
    p.add_argument("--feedforward", action=argparse.BooleanOptionalAction, default=None,
                   help="feed-forward while tuning (default: off for ga/pso/pso-ga, "
                        "on for segmented)")
    p.add_argument("--out", metavar="FILE", help="write the tuned schedule/gains as TOML")
    p.add_argument("--save", action="store_true",
                   help="robust: store the schedule as a new version of the bench's store")
    p.add_argument("--activate", action="store_true",
                   help="robust: with --save, make the new version live")
    p.add_argument("--config", help="bench config TOML (for --save: which bench)")
    p.add_argument("--plant", default="nominal",
                   help="robust: nominal (the paper's calibration, 1 s lag; default), "
                        "identified (the bench's active identified plant model) or a "
                        "plant-model version number")
    p.add_argument("--rastrigin", action="store_true",
                   help="run the Rastrigin check of GA, PSO and PSO-GA instead")
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    adv = p.add_argument_group("advanced (defaults are the paper's settings)")
    adv.add_argument("--population", type=whole(2, SEARCH_MAX), default=None,
                     help=f"GA population (default {PAPER.population}); liquid: bats (50)")
    adv.add_argument("--generations", type=whole(0, SEARCH_MAX), default=None,
                     help=f"GA generations (default {PAPER.generations})")
    adv.add_argument("--particles", type=whole(1, SEARCH_MAX), default=None,
                     help=f"PSO particles / PSO-GA seeds (default {PAPER.particles})")
    adv.add_argument("--iterations", type=whole(0, SEARCH_MAX), default=None,
                     help=f"PSO iterations (default {PAPER.iterations}); liquid: BA (1000)")
    adv.add_argument("--runs", type=whole(1, 100), default=None,
                     help="seeded runs per segment (default 5)")
    adv.add_argument("--horizon-s", type=number(0.0, MAX_HORIZON_S, "s", lo_open=True),
                     default=None,
                     help=f"tuning step horizon [s] (default {TUNING_HORIZON_S:g})")
    adv.add_argument("--sample-time-s", type=number(*SAMPLE_TIME_RANGE_S, "s"), default=None,
                     help="controller sample time [s] (granular default 0.1)")
    p.set_defaults(func=run)


@contextmanager
def progress_bar(enabled: bool, label: str):
    """A rich progress bar on a terminal; yields a (done, total) callback or None."""
    if not (enabled and sys.stdout.isatty()):
        yield None
        return
    from rich.progress import Progress

    with Progress(transient=True) as bar:
        task = bar.add_task(label, total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield update


def _settings(args: argparse.Namespace) -> SearchSettings:
    def pick(value: int | None, default: int) -> int:
        return default if value is None else value

    return SearchSettings(population=pick(args.population, PAPER.population),
                          generations=pick(args.generations, PAPER.generations),
                          particles=pick(args.particles, PAPER.particles),
                          iterations=pick(args.iterations, PAPER.iterations))


def _metrics(gains_or_schedule, target: float, ff: bool, ts: float) -> dict:
    ctl = GranularController(gains_or_schedule, feedforward=ff)
    return granular_metrics(ctl, target, sample_time_s=ts, horizon_s=EVAL_HORIZON_S)[1]


def tune_granular(args: argparse.Namespace,
                  progress: Callable[[int, int], None] | None = None) -> dict:
    """Run a granular tuning method; the JSON-ready result."""
    method = check_choice("--method", args.method, GRANULAR_METHODS)
    fitness = check_choice("--fitness", args.fitness or "j", FITNESS_NAMES)
    horizon = positive_option("--horizon-s", args.horizon_s, TUNING_HORIZON_S)
    ts = positive_option("--sample-time-s", args.sample_time_s, 0.1)
    if method == "robust":
        return tune_robust(args, progress)
    settings = _settings(args)
    if method == "segmented":
        if args.target is not None:
            raise ValueError(Msg("--target does not apply to --method segmented (each segment "
                                 "is tuned at its reference speed)"))
        ff = True if args.feedforward is None else bool(args.feedforward)
        runs = 5 if args.runs is None else args.runs
        st = tune_segmented(args.seed, fitness=fitness, feedforward=ff, runs=runs,
                            sample_time_s=ts, horizon_s=horizon, settings=settings,
                            progress=progress)
        cal = PAPER_CALIBRATION
        segments = []
        for sg in st.segments:
            segments.append({
                "low_v": sg.low_v, "high_v": sg.high_v,
                "speed_low_rpm": cal.speed_for_voltage_rpm(sg.low_v),
                "speed_high_rpm": cal.speed_for_voltage_rpm(sg.high_v),
                "reference_rpm": sg.reference_rpm, **sg.gains.as_dict(),
                "fitness_value": sg.fitness_value, "run_values": list(sg.run_values),
                "metrics": _metrics(st.schedule, sg.reference_rpm, ff, ts),
                "bound_s": minimum_time_bound_s(sg.reference_rpm, sample_time_s=ts)})
        return {"rig": "granular", "method": method, "seed": st.seed, "fitness": fitness,
                "feedforward": ff, "runs": st.runs, "sample_time_s": ts, "horizon_s": horizon,
                "evaluations": st.evaluations, "schedule": st.schedule.to_dict(),
                "segments": segments}
    target = 50.0 if args.target is None else float(args.target)
    ff = False if args.feedforward is None else bool(args.feedforward)
    t = tune_pid(target, seed=args.seed, method=method, fitness=fitness, feedforward=ff,
                 sample_time_s=ts, horizon_s=horizon, settings=settings, progress=progress)
    return {"rig": "granular", "method": method, "seed": t.seed, "fitness": fitness,
            "feedforward": ff, "target": target, "sample_time_s": ts, "horizon_s": horizon,
            "evaluations": t.evaluations, "gains": t.gains.as_dict(),
            "fitness_value": t.fitness_value, "metrics": _metrics(t.gains, target, ff, ts),
            "bound_s": minimum_time_bound_s(target, sample_time_s=ts)}


def plant_for_tuning(args: argparse.Namespace) -> tuple[Any, float, dict]:
    """(calibration of the controller's model, model lag [s], what was tuned on) for
    ``--plant``: the paper's nominal plant, or a stored identified model (on the
    segments' 0-5 V DA range, control.tuning.SEGMENT_EDGES_V)."""
    if args.plant == "nominal":
        return PAPER_CALIBRATION, 1.0, {"source": "nominal"}
    from app.engine.paths import data_dir
    from app.engine.plant_models import granular_model_for, model_calibration, plant_choice
    from app.engine.service import store_path
    from app.engine.store import Store

    choice = plant_choice(args.plant)  # a bad value is refused before the store opens
    with Store(store_path(data_dir())) as store:
        version, model = granular_model_for(store, choice)
    return (model_calibration(PAPER_CALIBRATION, model), float(model["lag_s"]),
            {"source": "identified", "version": version, **model})


def tune_robust(args: argparse.Namespace,
                progress: Callable[[int, int], None] | None = None) -> dict:
    """The robust segmented tuning of the predictive controller (module docstring)."""
    for flag, given in (("--fitness", args.fitness), ("--target", args.target),
                        ("--feedforward", args.feedforward), ("--runs", args.runs),
                        ("--horizon-s", args.horizon_s),
                        ("--sample-time-s", args.sample_time_s)):
        if given is not None:
            raise ValueError(Msg("{flag} does not apply to --method robust (the robust fitness "
                                 "and its windows are fixed: control.robust_tuning)",
                                 flag=flag))
    d = ROBUST_SEARCH
    settings = SearchSettings(
        population=d.population if args.population is None else args.population,
        generations=d.generations if args.generations is None else args.generations,
        particles=d.particles if args.particles is None else args.particles,
        iterations=d.iterations if args.iterations is None else args.iterations)
    cal, lag, plant = plant_for_tuning(args)
    t0 = time.perf_counter()
    r = tune_robust_segmented(args.seed, settings=settings, calibration=cal,
                              model_lag_s=lag, progress=progress)
    wall = time.perf_counter() - t0
    segments = [{"low_v": sg.low_v, "high_v": sg.high_v,
                 "speed_low_rpm": cal.speed_for_voltage_rpm(sg.low_v),
                 "speed_high_rpm": cal.speed_for_voltage_rpm(sg.high_v),
                 "reference_rpm": sg.reference_rpm, **sg.gains.as_dict(),
                 "correction": sg.correction, "fitness_value": sg.fitness_value,
                 "paper_j": sg.paper_j,
                 # NaN (never settled) as null: JSON and the store take no NaN.
                 "worst": {k: (x if math.isfinite(x) else None) for k, x in sg.worst.items()}}
                for sg in r.segments]
    return {"rig": "granular", "method": "robust", "seed": r.seed, "fitness": "robust",
            "feedforward": True, "sample_time_s": 0.1, "evaluations": r.evaluations,
            "robust_tuning_s": wall, "grid": dataclasses.asdict(r.spec), "plant": plant,
            "schedule": r.schedule.to_dict(), "segments": segments}


def save_robust(args: argparse.Namespace, result: dict) -> None:
    """--save (and --activate): a new schedule version, the diff, live if asked."""
    from app.engine.ipc import EngineUnavailable, IpcClient
    from app.engine.paths import data_dir, read_running
    from app.engine.schedules import active_schedule, save_schedule, schedule_diff
    from app.engine.service import store_path
    from app.engine.store import Store

    cfg = config_mod.load(args.config)
    new = GainSchedule.from_dict(result["schedule"])
    with Store(store_path(data_dir())) as store:
        live_version, live = active_schedule(store)
        version = save_schedule(store, new, {
            "method": "robust", "seed": result["seed"], "grid": result["grid"],
            "segments": result["segments"], "plant": result.get("plant")},
            note=f"tune --method robust --seed {result['seed']} --plant "
            f"{args.plant}")
    result["saved_version"] = version
    result["diff"] = schedule_diff(live, new)
    result["diff_against"] = live_version if live_version is not None else "built-in"
    result["active"] = False
    if not args.activate:
        result["activate_with"] = f"fertibench schedule activate {version}"
        return
    running = read_running(cfg.bench.name)
    if running is not None:
        try:
            with IpcClient(running.socket, timeout_s=15.0) as client:
                client.call("take_control")
                client.call("schedule_activate", version=version)
            result["active"] = True
            return
        except EngineUnavailable:
            pass
    with Store(store_path(data_dir())) as store:
        store.activate_calibration(version)
    result["active"] = True


def rastrigin_summary(seed: int) -> dict:
    curves = rastrigin_check(seed)
    return {"seed": seed, "population": 50, "iterations": 100, "threshold": 1e-6,
            "methods": {name: {"final_error": c.final_error,
                               "iterations_to_threshold": c.iterations_to_threshold,
                               "curve": [float(x) for x in c.history]}
                        for name, c in curves.items()}}


def toml_with_header(data: dict, header: str) -> str:
    """``data`` as TOML (tomli-w) under ``header`` as comment lines."""
    comments = "".join(f"# {line}\n" for line in header.splitlines())
    return comments + tomli_w.dumps(data)


def _write_out(path: str, result: dict) -> None:
    if "schedule" in result:
        data = result["schedule"]
    elif "gains" in result:
        # A single gain set as a one-segment schedule over the whole voltage range.
        cal = PAPER_CALIBRATION
        data = {"key": "voltage_v", "segments": [
            {"low": cal.stop_voltage_v, "high": cal.max_voltage_v, **result["gains"],
             "reference_rpm": result["target"]}]}
    else:
        raise ValueError(Msg("--out needs a granular tuning result (gains or a schedule)"))
    header = (f"fertibench tune --method {result['method']} --seed {result['seed']} "
              f"--fitness {result['fitness']}; feed-forward "
              f"{'on' if result['feedforward'] else 'off'}; Ts {result['sample_time_s']} s")
    try:
        Path(path).write_text(toml_with_header(data, header), encoding="utf-8")
    except OSError as exc:
        raise ValueError(Msg("--out {path}: {error}", path=path, error=exc.strerror or str(exc))) from None


def run(args: argparse.Namespace) -> int:
    formula = (not args.rastrigin and args.rig == "liquid"
               and args.method == "cohen-coon")
    if args.seed is None:
        if not formula:
            raise ValueError(Msg("--seed is required (0 to 2**32-1): the search draws random "
                                 "numbers; only --rig liquid --method cohen-coon, a formula, "
                                 "takes none"))
        args.seed = 0  # unused by the formula
    if args.seed < 0:
        raise ValueError(Msg("--seed must be >= 0, got {seed}", seed=args.seed))
    if args.plant != "nominal" and args.method != "robust":
        raise ValueError(Msg("--plant applies to --method robust (the schedule the engine runs)"))
    if args.rastrigin:
        if args.out:
            raise ValueError(Msg("--out applies to granular PID tuning, not --rastrigin"))
        result = rastrigin_summary(args.seed)
    else:
        rig = check_choice("--rig", args.rig, RIGS)
        if args.method is None:
            raise ValueError(Msg("--method is required (or --rastrigin)"))
        if rig == "liquid":
            check_choice("--method", args.method, LIQUID_METHODS)
            for flag, given in (("--fitness", args.fitness), ("--target", args.target),
                                ("--feedforward", args.feedforward), ("--out", args.out),
                                ("--horizon-s", args.horizon_s),
                                ("--generations", args.generations),
                                ("--particles", args.particles), ("--runs", args.runs)):
                if given is not None:
                    raise ValueError(Msg("{flag} applies to the granular rig only", flag=flag))
            result = call_liquid("tune", args, args.method, seed=args.seed,
                                 iterations=args.iterations, population=args.population,
                                 sample_time_s=args.sample_time_s)
        else:
            if (args.save or args.activate) and args.method != "robust":
                raise ValueError(Msg("--save/--activate apply to --method robust (the schedule "
                                     "the engine runs); other methods write --out files"))
            if args.activate and not args.save:
                raise ValueError(Msg("--activate needs --save (or: fertibench schedule "
                                     "activate VERSION)"))
            with progress_bar(not args.json, f"tuning ({args.method})") as tick:
                result = tune_granular(args, tick)
            if args.out:
                _write_out(args.out, result)
            if args.save:
                save_robust(args, result)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        _print(result)
    return 0


def _print(result: dict) -> None:
    from rich import box
    from rich.console import Console
    from rich.table import Table

    console = Console()
    if "methods" in result:
        table = Table(box=box.SIMPLE_HEAD, title=f"Rastrigin check (seed {result['seed']}, population 50, "
                            "100 iterations)")
        for col in ("method", "final error", "first iteration < 1e-6"):
            table.add_column(col, justify="right")
        for name, m in result["methods"].items():
            it = m["iterations_to_threshold"]
            table.add_row(name, f"{m['final_error']:.3g}", "never" if it is None else str(it))
        console.print(table)
        return
    if result.get("method") == "robust":
        table = Table(box=box.SIMPLE_HEAD, title=f"Robust Hall-predictive schedule (seed "
                      f"{result['seed']}, {result['robust_tuning_s']:.1f} s; fitness 1 = at "
                      "the allowance on the worst plant)")
        for col in ("V", "ref", "kp", "ki /s", "kd s", "corr", "fitness", "J"):
            table.add_column(col, justify="right", no_wrap=True)
        for sg in result["segments"]:
            table.add_row(f"{sg['low_v']:g}-{sg['high_v']:g}", f"{sg['reference_rpm']:g}",
                          f"{sg['kp']:.4f}", f"{sg['ki_per_s']:.4f}", f"{sg['kd_s']:.4f}",
                          f"{sg['correction']:.4f}", f"{sg['fitness_value']:.3f}",
                          f"{sg['paper_j']:.2f}")
        console.print(table)
        if "saved_version" in result:
            console.print(f"saved as schedule version {result['saved_version']}; against "
                          f"{result['diff_against']}:", markup=False)
            for row in result["diff"]:
                console.print(f"  {row['segment']:>9} {row['field']:<10} {row['old']} -> "
                              f"{row['new']}", markup=False)
            console.print("live now" if result["active"] else
                          f"not live yet: {result['activate_with']}", markup=False)
        return
    if "segments" in result:
        table = Table(box=box.SIMPLE_HEAD, title=f"Segmented schedule (seed {result['seed']}, fitness "
                            f"{result['fitness']}, feed-forward "
                            f"{'on' if result['feedforward'] else 'off'}; times in s)")
        for col in ("V", "r/min", "ref", "kp", "ki /s", "kd s", "settle", "bound", "OS %"):
            table.add_column(col, justify="right", no_wrap=True, min_width=4)
        for s in result["segments"]:
            m = s["metrics"]
            table.add_row(f"{s['low_v']:g}-{s['high_v']:g}",
                          f"{s['speed_low_rpm']:.1f}-{s['speed_high_rpm']:.1f}",
                          f"{s['reference_rpm']:g}", f"{s['kp']:.4f}", f"{s['ki_per_s']:.4f}",
                          f"{s['kd_s']:.4f}", fmt(m["settling_time_s"], ".1f"),
                          f"{s['bound_s']:.1f}", f"{m['overshoot_pct']:.2f}")
        console.print(table)
        return
    if "gains" in result:
        g, m = result["gains"], result["metrics"]
        console.print(f"{result['method']} (seed {result['seed']}, fitness {result['fitness']}, "
                      f"target {result['target']:g} r/min): kp = {g['kp']:.4f} V/(r/min), "
                      f"ki = {g['ki_per_s']:.4f} /s, kd = {g['kd_s']:.4f} s; fitness "
                      f"{result['fitness_value']:.4f}; settling {fmt(m['settling_time_s'], '.1f')}"
                      f" s (bound {result['bound_s']:.1f} s), overshoot "
                      f"{m['overshoot_pct']:.2f} %")
        return
    console.print_json(json.dumps(result))
