"""Controllers through the engine on the simulated bench: ``python bench/control.py``.

For each plant and controller the engine runs at ``--time-scale max`` with ``[simulator]``
set to the plant, and every case is one manual run; step metrics are computed on the
simulator's truth column (``true_shaft_speed_rpm``) and, beside them, on the measured
edge-period speed (``shaft_speed_rpm``).

* plants: ``nominal`` (the default simulated bench with the calibration that the
  calibrate-speed procedure measured on it made active), the ``narrow`` grid (gain ±5 %,
  dead zone ±0.05 V, lag ±20 % against the config's calibration: 8 corners) and the
  ``wide`` grid (±20 %, ±0.2 V, ±20 %);
* controllers: ``predictive`` (the built-in Hall-predictive schedule, what runs by
  default), ``pid-phase1`` (phase 1's default, kp 0.05 / ki 0.1 on the edge period),
  ``paper-table2`` (G Table 2 as printed) and ``ideal-tuned`` (what ``tune --method
  segmented`` gives on an ideal sensor, seed 1);
* cases: from rest to 50 / 35 / 19 / 6.5 r/min and to 150 / 100 / 50 kg/h, and between
  the presets both ways (15 s at the first, then the step).

Pass criteria (the issue's, on the truth): nominal -- settling (2 % of the step) <=
bound + 0.3 s, overshoot <= 2 %, steady error <= 0.5 %; narrow -- settling <= bound +
4 edge periods + 1 s, overshoot <= 2 % + what the plant forces open loop before the first
edge period (control.robust_tuning.overshoot_allowance_pct), tail peak-to-peak <= 1 %
over the last 30 % of a window of bound + 20 edge periods, steady error <= 0.5 %; wide --
tail <= 1 % and steady error <= 0.5 % after 10 edge periods + 2 s, where the target is
reachable on the plant within the calibration's voltage range.

Also: ``prediction_itae_err_pct_max`` -- the sensor-faithful kernel (control.hall_sim)
replays each predictive session's target sequence on the same plant and predicts the
truth ITAE of each step from rest; ``robust_tuning_s`` -- wall time of the robust
segmented tuning (both cores). ``--json`` prints everything; ``--grid`` and
``--controllers`` narrow the run. Medians of nothing: each figure is one deterministic run
(seeded simulator, stepped clock).

Simulator noise (``--noise off|on``, default ``off``; docs/simulator.md): the grids judge
the control law on the simulator's plant without its random terms (speed ripple and
drift, Hall edge jitter, flute pulsation), as the criteria above were set: a 2 % band of
a 100 -> 150 kg/h step is 0.7 % of the speed, about the size of the bench's own 0.5 % rms
ripple, which no controller removes. ``--noise on`` runs the same grids on the default,
noisy bench (the figures a technician sees); ``simulator_noise`` in the output says which.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# The repository first: run as a script, sys.path[0] is bench/, whose control.py would
# shadow the control package (and a PYTHONPATH holding the root would come after it).
sys.path[:] = [p for p in sys.path if p and Path(p).resolve() != ROOT / "bench"]
sys.path.insert(0, str(ROOT))

import tomli_w  # noqa: E402

from app.config import Config, ControllerSection, SimulatorSection  # noqa: E402
from app.engine.ipc import IpcClient  # noqa: E402
from app.engine.recorder import read_cycle_log  # noqa: E402
from app.engine.service import EngineService  # noqa: E402
from control import hall_sim as hs  # noqa: E402
from control.calibration import PAPER_DISCHARGE_FIT, Calibration, SpeedFit  # noqa: E402
from control.hall_control import HALL_DEFAULT, model_vector, segment_params  # noqa: E402
from control.metrics import step_metrics  # noqa: E402
from control.rates import per_motor_flow_from_kg_h  # noqa: E402
from control.robust_tuning import (  # noqa: E402
    overshoot_allowance_pct,
    step_bound_s,
    tune_robust_segmented,
)
from control.tuning import tune_segmented  # noqa: E402
from devices.sim import noise as sim_noise  # noqa: E402

CONTROLLERS = ("predictive", "pid-phase1", "paper-table2", "ideal-tuned")
SPEEDS_RPM = (50.0, 35.0, 19.0, 6.5)
PRESETS_KG_H = (150.0, 100.0, 50.0)
REST_S = 6.0
HOLD_FIRST_S = 15.0


@dataclasses.dataclass(frozen=True)
class Plant:
    name: str
    grid: str  # nominal | narrow | wide
    gain: float = 1.0
    dead_zone_v: float = 0.0
    lag_factor: float = 1.0


def plants(grids: list[str]) -> list[Plant]:
    out = []
    if "nominal" in grids:
        out.append(Plant("nominal", "nominal"))
    for grid, (g, d, lag) in (("narrow", (0.05, 0.05, 0.2)), ("wide", (0.2, 0.2, 0.2))):
        if grid in grids:
            for sg in (-1, 1):
                for sd in (-1, 1):
                    for sl in (-1, 1):
                        out.append(Plant(f"{grid} g{1 + sg * g:g} dz{sd * d:+g} "
                                         f"lag{1 + sl * lag:g}", grid, 1 + sg * g, sd * d,
                                         1 + sl * lag))
    return out


def cases() -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = [{"case": f"rest->{n:g} r/min", "from": None,
                                  "to": ("speed_rpm", n)} for n in SPEEDS_RPM]
    out += [{"case": f"rest->{q:g} kg/h", "from": None, "to": ("rate_kg_h", q)}
            for q in PRESETS_KG_H]
    for a in PRESETS_KG_H:
        for b in PRESETS_KG_H:
            if a != b:
                out.append({"case": f"{a:g}->{b:g} kg/h", "from": ("rate_kg_h", a),
                            "to": ("rate_kg_h", b)})
    return out


def target_rpm(cal: Calibration, cfg: Config, target: tuple[str, float]) -> float:
    kind, value = target
    if kind == "speed_rpm":
        return value
    flow = per_motor_flow_from_kg_h(value, cfg.machine.motors)
    return cal.speed_for_flow_rpm(flow, cfg.machine.gate_mm)


def edge_period_s(n: float) -> float:
    return 60.0 / (4.0 * n)


# ------------------------------------------------------------------------ one session
def _config(plant: Plant, controller: str, schedule_file: str, noise: bool = False) -> Config:
    sim = SimulatorSection(speed_gain_factor=0.985 if plant.grid == "nominal" else plant.gain,
                           dead_zone_v=plant.dead_zone_v, lag_s=plant.lag_factor,
                           **({} if noise else sim_noise.OFF))
    ctl = {"predictive": lambda: ControllerSection(kind="predictive"),
           "pid-phase1": lambda: ControllerSection(kind="pid", kp=0.05, ki_per_s=0.1),
           "paper-table2": lambda: ControllerSection(kind="segmented",
                                                     schedule_preset="paper-table2"),
           "ideal-tuned": lambda: ControllerSection(kind="segmented",
                                                    schedule_file=schedule_file),
           }[controller]()
    return dataclasses.replace(Config(), simulator=sim, controller=ctl)


def _wait_until(client: IpcClient, t_s: float) -> None:
    while client.call("status")["t_s"] < t_s:
        time.sleep(0.005)


def run_session(job: dict[str, Any]) -> dict[str, Any]:
    """One engine session: every case for one (plant, controller); returns raw rows."""
    plant, controller = Plant(**job["plant"]), job["controller"]
    work = Path(job["work"])
    os.environ["FERTIBENCH_RUNTIME_DIR"] = str(work / "run")  # one engine lock per job
    cfg = _config(plant, controller, job["schedule_file"], job.get("noise", False))
    data = Path(job["data"]) if job.get("data") else work / "data"
    svc = EngineService(cfg, time_scale="max", socket=work / "e.sock", data=data)
    svc.start_background()
    out = []
    try:
        cal = svc.engine.rig.calibration
        sim = svc.devices.sim
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            for case in cases():
                n1 = target_rpm(cal, cfg, case["to"])
                n0 = target_rpm(cal, cfg, case["from"]) if case["from"] else 0.0
                window = step_bound_s(n0, n1, cal) + 20 * edge_period_s(n1)
                if plant.grid == "wide":
                    window = max(window, 10 * edge_period_s(n1) + 7.0)
                window = min(window, 60.0)
                c.call("set_mode", mode="stop")
                _wait_until(c, c.call("status")["t_s"] + REST_S)
                phase = float(sim.physics.shaft.angle % 1.0)
                first = case["from"] or case["to"]
                try:
                    run_id = c.call("set_mode", mode="manual", **{first[0]: first[1]})["run_id"]
                except Exception as exc:  # noqa: BLE001 - an unreachable target is a result
                    out.append({"case": case["case"], "refused": str(exc)})
                    continue
                t_start = c.call("status")["t_s"]
                if case["from"]:
                    _wait_until(c, t_start + HOLD_FIRST_S)
                    c.call("set_mode", mode="manual", **{case["to"][0]: case["to"][1]})
                t_step = c.call("status")["t_s"]
                _wait_until(c, t_step + window + 0.2)
                c.call("set_mode", mode="stop")
                out.append({"case": case["case"], "run_id": run_id, "n0": n0, "n1": n1,
                            "window_s": window, "phase": phase})
        svc.stop()
        logs = {}
        for row in out:
            if "run_id" in row:
                _, _, rows = read_cycle_log(data / "runs" / f"{row['run_id']}.csv")
                logs[row["run_id"]] = rows
        session_rows = _session_rows(data)
        return {"plant": job["plant"], "controller": controller, "cases": out, "logs": logs,
                "session": session_rows,
                "calibration": {"slope": cal.speed.slope_rpm_per_v,
                                "intercept": cal.speed.intercept_rpm,
                                "stop": cal.stop_voltage_v},
                "magnet_offsets": list(sim.physics.settings.magnet_offsets)}
    finally:
        svc.stop()


def _session_rows(data: Path) -> list[dict[str, Any]]:
    sessions = sorted((data / "runs").glob("session-*.csv.gz"), key=lambda p: p.stat().st_mtime)
    _, _, rows = read_cycle_log(sessions[-1])
    return [{"t_s": r["t_s"], "target": r["target_speed_rpm"], "mode": r["control_mode"],
             "true": r["true_shaft_speed_rpm"], "segment": r["segment"]} for r in rows]


# ----------------------------------------------------------------------------- metrics
def case_metrics(rows: list[dict[str, Any]], case: dict[str, Any], plant: Plant,
                 cal: Calibration) -> dict[str, Any]:
    n0, n1 = case["n0"], case["n1"]
    step_rows = [r for r in rows if r["target_speed_rpm"] is not None
                 and abs(r["target_speed_rpm"] - n1) < 1e-9]
    t0 = step_rows[0]["t_s"]
    win = [r for r in step_rows if r["t_s"] <= t0 + case["window_s"] + 1e-9]
    t = np.array([r["t_s"] - t0 for r in win])
    truth = np.array([r["true_shaft_speed_rpm"] for r in win])
    measured = np.array([r["shaft_speed_rpm"] for r in win])
    out: dict[str, Any] = {}
    for name, y in (("truth", truth), ("measured", measured)):
        m = step_metrics(t, y, n1, initial=n0)
        tail = y[int(len(y) * 0.7):]
        out[name] = {"settling_s": m.settling_time_s, "overshoot_pct": m.overshoot_pct,
                     "steady_error_pct": float((tail.mean() - n1) / n1 * 100.0),
                     "tail_pp_pct": float((tail.max() - tail.min()) / n1 * 100.0)}
    e = np.abs(n1 - truth)
    out["itae"] = float(np.trapezoid(t * e, t))
    late = truth[t >= 10 * edge_period_s(n1) + 2.0]
    out["late_error_pct"] = (float((late.mean() - n1) / n1 * 100.0) if late.size else None)
    return out


def judge(m: dict[str, Any], plant: Plant, cal: Calibration, n0: float, n1: float
          ) -> tuple[bool | None, float]:
    """(pass or None when not applicable, bound)."""
    b = step_bound_s(n0, n1, cal)
    pe = edge_period_s(n1)
    tr = m["truth"]
    ts = tr["settling_s"]
    steady = abs(tr["steady_error_pct"]) <= 0.5
    no_cycle = tr["tail_pp_pct"] <= 1.0
    if plant.grid == "nominal":
        return (ts is not None and ts <= b + 0.3 and tr["overshoot_pct"] <= 2.0 and steady), b
    hall = hs.HallPlant(plant.gain, plant.dead_zone_v, plant.lag_factor)
    if plant.grid == "narrow":
        allow = overshoot_allowance_pct(hall, n1, cal, speed0_rpm=n0)
        return (ts is not None and ts <= b + 4 * pe + 1.0 and tr["overshoot_pct"] <= allow
                and no_cycle and steady), b
    if not reachable(plant, cal, n1):
        return None, b
    late = m["late_error_pct"]
    return (late is not None and abs(late) <= 0.5 and no_cycle), b


def reachable(plant: Plant, cal: Calibration, n: float) -> bool:
    a, b = cal.speed.slope_rpm_per_v, cal.speed.intercept_rpm
    u0 = -b / a

    def true_n(u: float) -> float:
        if u < cal.stop_voltage_v + plant.dead_zone_v:
            return 0.0
        return max(0.0, plant.gain * a * (u - u0 - plant.dead_zone_v))

    return true_n(cal.stop_voltage_v) <= n <= true_n(cal.max_voltage_v)


def session_calibration(result: dict[str, Any]) -> Calibration:
    """The calibration the session's controller ran with (n(Vc) as recorded; the
    discharge fit does not enter the speed loop)."""
    c = result["calibration"]
    return Calibration(speed=SpeedFit(c["slope"], c["intercept"], 1.0),
                       discharge=PAPER_DISCHARGE_FIT, stop_voltage_v=c["stop"])


def predicted_itae(result: dict[str, Any], plant: Plant) -> list[dict[str, Any]]:
    """Replay the session's targets in the kernel; compare the truth ITAE of each step
    from rest with the engine's."""
    c = result["calibration"]
    cal = session_calibration(result)
    # The true plant relative to this calibration (nominal: the procedure's fit); the
    # simulator's is set against the config's calibration (config.SimulatorSection).
    cfg = Config().calibration
    sim = _config(plant, "predictive", "").simulator
    a_true = cfg.slope_rpm_per_v * sim.speed_gain_factor
    u0_true = -cfg.intercept_rpm / cfg.slope_rpm_per_v + sim.dead_zone_v
    g = a_true / c["slope"]
    dz = u0_true - (-c["intercept"] / c["slope"])
    stop_shift = (cfg.stop_voltage_v + sim.dead_zone_v) - c["stop"]
    hall = hs.HallPlant(g, dz, plant.lag_factor, tuple(result["magnet_offsets"]), phase=0.0,
                        stop_shift_v=stop_shift)
    rows = result["session"]
    targets = np.array([r["target"] if (r["mode"] == 2 and r["target"]) else 0.0
                        for r in rows])
    # Per cycle the segment of the target; while stopped the last one (its correction
    # still weighs a spin-down's edges; before any target the top segment).
    current = segment_params(HALL_DEFAULT.segments[-1])
    gains = []
    for r in rows:
        if r["mode"] == 2 and r["segment"] is not None:
            current = segment_params(HALL_DEFAULT.segments[r["segment"]])
        gains.append(current)
    gains_seq = np.array(gains)
    t_axis = np.array([r["t_s"] for r in rows])
    model = model_vector(cal, 1.0)
    out = []
    n_kernel, _ = hs.simulate_sequence(model, hall, gains_seq, targets)
    for case in result["cases"]:
        if "run_id" not in case or case["n0"] != 0.0:
            continue
        run_rows = result["logs"][case["run_id"]]
        t_first = next(r["t_s"] for r in run_rows
                       if r["target_speed_rpm"] is not None
                       and abs(r["target_speed_rpm"] - case["n1"]) < 1e-9)
        first = int(np.argmin(np.abs(t_axis - t_first)))
        k = int(round(case["window_s"] / 0.1))
        sl = slice(first, first + k + 1)
        tt = t_axis[sl] - t_axis[first]
        e_engine = np.abs(case["n1"] - np.array([r["true"] for r in rows[sl]]))
        e_kernel = np.abs(case["n1"] - n_kernel[sl])
        i_engine = float(np.trapezoid(tt * e_engine, tt))
        i_kernel = float(np.trapezoid(tt * e_kernel, tt))
        out.append({"case": case["case"], "itae_engine": i_engine, "itae_kernel": i_kernel,
                    "err_pct": abs(i_kernel - i_engine) / i_engine * 100.0})
    return out


# ------------------------------------------------------------------------------- main
def calibrate_nominal(work: Path, noise: bool) -> Path:
    """Run calibrate-speed on the default simulated bench (its random terms off unless
    ``noise``) and make it active."""
    data = work / "nominal-data"
    env = {**os.environ, "FERTIBENCH_DATA_DIR": str(data),
           "FERTIBENCH_RUNTIME_DIR": str(work / "nominal-run")}
    args = [sys.executable, "-m", "app.cli", "procedure", "calibrate-speed", "--yes",
            "--activate", "--json"]
    if not noise:
        quiet = work / "noise-off.toml"
        quiet.write_text("[simulator]\n" + "".join(f"{k} = {v!r}\n"
                                                   for k, v in sim_noise.OFF.items()))
        args += ["--config", str(quiet)]
    subprocess.run(args, env=env, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return data


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true")
    p.add_argument("--grid", default="nominal,narrow,wide",
                   help="comma list of nominal, narrow, wide")
    p.add_argument("--controllers", default=",".join(CONTROLLERS))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--noise", choices=("off", "on"), default="off",
                   help="the simulator's random terms in every session (default off: the "
                        "control law on its plant; see the module doc)")
    args = p.parse_args()
    noise = args.noise == "on"
    grids = [g.strip() for g in args.grid.split(",") if g.strip()]
    ctls = [c.strip() for c in args.controllers.split(",") if c.strip()]
    bad = [g for g in grids if g not in ("nominal", "narrow", "wide")] + \
        [c for c in ctls if c not in CONTROLLERS]
    if bad:
        p.error(f"unknown grid/controller {bad}; grids nominal,narrow,wide; controllers "
                f"{','.join(CONTROLLERS)}")
    if not 0 <= args.workers <= 8:
        p.error("--workers must be within [0, 8] (0: in this process)")
    work = Path(tempfile.mkdtemp(prefix="fb-control-", dir="/tmp"))
    t0 = time.perf_counter()
    robust = tune_robust_segmented(1)
    robust_s = time.perf_counter() - t0
    ideal = tune_segmented(1)
    schedule_file = work / "ideal-tuned.toml"
    schedule_file.write_text(tomli_w.dumps(ideal.schedule.to_dict()))
    nominal_data = calibrate_nominal(work, noise) if "nominal" in grids else None
    jobs = []
    for i, plant in enumerate(plants(grids)):
        for controller in ctls:
            job_dir = work / f"s{i}-{controller}"
            job_dir.mkdir()
            data = None
            if plant.grid == "nominal":
                data = job_dir / "data"
                subprocess.run(["cp", "-r", str(nominal_data), str(data)], check=True)
            jobs.append({"plant": dataclasses.asdict(plant), "controller": controller,
                         "work": str(job_dir), "data": str(data) if data else None,
                         "schedule_file": str(schedule_file), "noise": noise})
    if args.workers == 0:
        results = [run_session(job) for job in jobs]
    else:
        # spawn, not fork: the parent has numba's thread pool (robust tuning) running.
        with ProcessPoolExecutor(max_workers=args.workers,
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            results = list(pool.map(run_session, jobs))
    rows, predictions = [], []
    for res in results:
        plant = Plant(**res["plant"])
        cal = session_calibration(res)
        for case in res["cases"]:
            base = {"controller": res["controller"], "plant": plant.name, "grid": plant.grid,
                    "case": case["case"]}
            if "refused" in case:
                rows.append({**base, "pass": None, "refused": case["refused"]})
                continue
            m = case_metrics(res["logs"][case["run_id"]], case, plant, cal)
            ok, b = judge(m, plant, cal, case["n0"], case["n1"])
            rows.append({**base, "n0_rpm": case["n0"], "n1_rpm": case["n1"],
                         "settling_s": m["truth"]["settling_s"],
                         "overshoot_pct": m["truth"]["overshoot_pct"],
                         "steady_error_pct": m["truth"]["steady_error_pct"],
                         "tail_pp_pct": m["truth"]["tail_pp_pct"], "bound_s": b,
                         "edge_period_s": edge_period_s(case["n1"]), "pass": ok,
                         "measured": m["measured"], "itae": m["itae"]})
        if res["controller"] == "predictive" and plant.grid in ("nominal", "narrow"):
            predictions += [{**x, "plant": plant.name} for x in predicted_itae(res, plant)]
    summary = summarise(rows)
    report = {"cases": rows, **summary,
              "prediction_itae_err_pct_max": max((x["err_pct"] for x in predictions),
                                                 default=None),
              "predictions": predictions, "robust_tuning_s": robust_s,
              "simulator_noise": args.noise,
              "robust_schedule": robust.schedule.to_dict(),
              "wall_s": time.perf_counter() - t0}
    if args.json:
        print(json.dumps(report, indent=1, default=float))
    else:
        print_table(report)
    return 0


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for grid in ("nominal", "narrow", "wide"):
        judged = [r for r in rows if r["grid"] == grid and r["controller"] == "predictive"
                  and r["pass"] is not None]
        out[f"{grid}_pass"] = bool(judged) and all(r["pass"] for r in judged) if judged \
            else None
    # "no worse than the other three in every case": passes wherever another passes.
    worse = []
    for r in rows:
        if r["controller"] != "predictive" or r["pass"] is None:
            continue
        others = [o for o in rows if o["plant"] == r["plant"] and o["case"] == r["case"]
                  and o["controller"] != "predictive" and o.get("pass")]
        if others and not r["pass"]:
            worse.append(f"{r['plant']} / {r['case']}")
    out["predictive_no_worse"] = not worse
    out["predictive_worse_cases"] = worse
    return out


def print_table(report: dict[str, Any]) -> None:
    print(f"{'controller':13} {'plant':27} {'case':20} {'settle':>7} {'bound':>6} "
          f"{'over%':>6} {'ss%':>6} {'pp%':>5} pass")
    for r in report["cases"]:
        if "refused" in r:
            print(f"{r['controller']:13} {r['plant']:27} {r['case']:20} refused")
            continue
        ts = "never" if r["settling_s"] is None else f"{r['settling_s']:.1f}"
        print(f"{r['controller']:13} {r['plant']:27} {r['case']:20} {ts:>7} "
              f"{r['bound_s']:6.1f} {r['overshoot_pct']:6.1f} {r['steady_error_pct']:6.2f} "
              f"{r['tail_pp_pct']:5.2f} {r['pass']}")
    for k in ("nominal_pass", "narrow_pass", "wide_pass", "predictive_no_worse",
              "prediction_itae_err_pct_max", "robust_tuning_s", "wall_s"):
        print(f"{k}: {report[k]}")


if __name__ == "__main__":
    sys.exit(main())
