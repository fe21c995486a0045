"""Faults on the simulated bench, measured: ``python bench/faults.py [--json] [--quick]``.

Each figure comes from the real engine (in this process, real drivers, the simulated
devices behind Modbus TCP / RTU) and is measured where it matters:

* ``safe_output_ms_max`` -- a cut link (both directions) while driving: time until the
  simulated PLC applies 0 V (granular) and until the simulated VFD stops (liquid); real
  time, ``--trials`` each;
* ``alarm_visible_ms_max`` -- from the cut until a subscribed client has the alarm;
* ``reconnect_ms_max`` -- from the link's return until telemetry says ``comms_ok``;
* ``periods_missing`` -- grid periods without a row in the runs' logs (all scenarios);
* ``watchdog_trips`` / ``failed_runs`` -- 2 min in real time at 10 % dropped replies;
* ``implausible_values_accepted`` -- 2 min at 5 % corrupted replies: rows whose ground or
  shaft speed is beyond the bench's physics, or whose pulse count jumps;
* ``client_death_stop_ms_max`` -- a client holding a run's lease (``stop_on_disconnect``)
  dies; time until the run has ended and the PLC applies 0 V;
* ``bad_inputs`` -- the CLI inputs of issue 11 run as subprocesses (numbers, a weights
  file with a decimal comma, a 0777 runtime dir, ...): ``clean`` (exit 2, one line, no
  traceback), ``tracebacks``, ``hangs`` (no answer in 60 s), ``wrong_data`` (accepted:
  exit 0); and bad arguments over the engine's socket (``clean``: refused naming the
  argument, the engine stopped and its simulator still ticking).

Targets: safe output <= 300 ms, alarm <= 400 ms, reconnect <= 1000 ms, periods missing
0, watchdog trips 0, failed runs 0, implausible values 0, client death <= 1000 ms, and
no tracebacks, hangs or wrong data. Figures are one run's (medians beside the maxima);
the machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
# The repository first: run as a script, sys.path[0] is bench/, whose control.py would
# shadow the control package (and a PYTHONPATH holding the root would come after it).
sys.path[:] = [p for p in sys.path if p and Path(p).resolve() != ROOT / "bench"]
sys.path.insert(0, str(ROOT))

from app.config import Config, loads  # noqa: E402
from app.engine.ipc import IpcClient  # noqa: E402
from app.engine.recorder import read_cycle_log  # noqa: E402
from app.engine.service import EngineService  # noqa: E402


def _engine(work: Path, name: str, cfg: Config, time_scale: Any) -> EngineService:
    d = work / name
    d.mkdir()
    os.environ["FERTIBENCH_RUNTIME_DIR"] = str(d / "run")
    return EngineService(cfg, time_scale=time_scale, socket=d / "e.sock",
                         data=d / "data").start_background()


def _wait_event(c: IpcClient, name: str, timeout_s: float) -> dict[str, Any] | None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        msg = c.poll(0.05)
        if msg is not None and msg.type == "event" and msg.event == name:
            return msg.data
    return None


def _wait_bench(c: IpcClient, t_s: float) -> None:
    while c.call("status")["t_s"] < t_s:
        time.sleep(0.01)


def _missing_periods(log: Path, period_s: float = 0.1) -> int:
    _, _, rows = read_cycle_log(log)
    t = [r["t_s"] for r in rows]
    return sum(max(0, round((b - a) / period_s) - 1) for a, b in zip(t, t[1:], strict=False))


# ------------------------------------------------------------------------- scenarios
def cut_link(work: Path, rig: str, trials: int) -> dict[str, list[float]]:
    """Real time: drive, cut the link both ways for 1.5 s, measure."""
    cfg = loads(f'[bench]\nrig = "{rig}"\n')
    svc = _engine(work, f"cut-{rig}", cfg, 1.0)
    out: dict[str, list[float]] = {"safe_ms": [], "alarm_ms": [], "reconnect_ms": [],
                                   "missing": []}
    try:
        sim = svc.devices.sim
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            c.subscribe()
            for _ in range(trials):
                target = {"rate_kg_h": 100.0} if rig == "granular" else {"flow_m3_h": 0.6}
                run_id = c.call("set_mode", mode="manual", **target)["run_id"]
                time.sleep(2.0)
                driven = ((lambda: sim.plc.applied_raw != 0) if rig == "granular"
                          else (lambda: sim.physics.running))
                t_cut = time.monotonic()
                sim.modbus_faults.start_outage(1.5)
                while driven() and time.monotonic() - t_cut < 5.0:
                    time.sleep(0.001)
                out["safe_ms"].append((time.monotonic() - t_cut) * 1e3)
                alarm = _wait_event(c, "alarm", 5.0)
                out["alarm_ms"].append((time.monotonic() - t_cut) * 1e3 if alarm else 1e9)
                while sim.modbus_faults.outage_active:
                    time.sleep(0.001)
                t_back = time.monotonic()
                while time.monotonic() - t_back < 10.0:
                    msg = c.poll(0.05)
                    if msg is not None and msg.type == "telemetry" and msg.data["comms_ok"]:
                        break
                out["reconnect_ms"].append((time.monotonic() - t_back) * 1e3)
                c.call("ack_alarm", all=True)
                log = svc.data_dir / "runs" / f"{run_id}.csv"
                out["missing"].append(_missing_periods(log))
    finally:
        svc.stop()
    return out


def noisy_link(work: Path, fault: str, probability: float, bench_s: float,
               time_scale: Any) -> dict[str, Any]:
    """``bench_s`` of manual 100 kg/h with the fault on (dropped replies in real time:
    their timeouts are what could starve the heartbeat; corrupted values on the stepped
    clock: what matters is what is accepted)."""
    svc = _engine(work, f"noisy-{fault}", Config(), time_scale)
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            c.subscribe()
            t0 = c.call("status")["t_s"]
            run_id = c.call("set_mode", mode="manual", rate_kg_h=100.0)["run_id"]
            c.call("sim_faults", **{fault: probability})
            _wait_bench(c, t0 + bench_s)
            c.call("sim_faults", clear=True)
            status = c.call("status")
            c.call("set_mode", mode="stop")
        alarms = svc.store.alarms()
        runs = svc.store.runs() if hasattr(svc.store, "runs") else []
    finally:
        svc.stop()
    log = svc.data_dir / "runs" / f"{run_id}.csv"
    _, _, rows = read_cycle_log(log)
    implausible = 0
    last = None
    for r in rows:
        bad = max(r["speed_1_kmh"] or 0, r["speed_2_kmh"] or 0) > 40.0 \
            or (r["shaft_speed_rpm"] or 0) > 150.0
        p = r["shaft_pulses"]
        if p is not None and last is not None and not 0 <= p - last <= 8:
            bad = True
        last = p if p is not None else last
        implausible += bad
    failed = [x for x in runs if getattr(x, "status", None) == "failed"]
    return {"watchdog_trips": sum(1 for a in alarms if "watchdog" in a.message),
            "comms_lost": sum(1 for a in alarms if a.code == "COMMS_LOST"),
            "failed_runs": len(failed) + (status["mode"] != "manual"),
            "implausible_values_accepted": implausible,
            "rejected_reads": sum(1 for r in rows if r["rejected"]),
            "missing": _missing_periods(log), "rows": len(rows)}


def client_death(work: Path, trials: int) -> list[float]:
    svc = _engine(work, "client-death", Config(), 1.0)
    out = []
    try:
        plc = svc.devices.sim.plc
        with IpcClient(svc.socket_path) as w:
            w.subscribe()
            for _ in range(trials):
                c = IpcClient(svc.socket_path).__enter__()
                c.call("take_control")
                c.call("set_mode", mode="manual", rate_kg_h=100.0, duration_s=600.0,
                       stop_on_disconnect=True)
                time.sleep(1.5)
                t_kill = time.monotonic()
                c._sock.shutdown(socket.SHUT_RDWR)  # as a killed process: FIN at once
                _wait_event(w, "run_ended", 5.0)
                while plc.applied_raw != 0 and time.monotonic() - t_kill < 5.0:
                    time.sleep(0.001)
                out.append((time.monotonic() - t_kill) * 1e3)
                c._sock.close()
    finally:
        svc.stop()
    return out


BAD_INPUTS = [
    ["probe", "--config", "/dev/zero"],
    ["simulate", "--horizon-s", "1e12"],
    ["run", "--mode", "manual", "--rate-kg-h", "100", "--duration-s", "5",
     "--time-scale", "1e9"],
    ["run", "--mode", "manual", "--rate-kg-h", "100", "--duration-s", "inf"],
    ["run", "--mode", "manual", "--rate-kg-h", "nan", "--duration-s", "5"],
    ["run", "--mode", "manual", "--voltage-v", "1e308", "--duration-s", "5"],
    ["procedure", "constant-speed", "--resume", "no-such-run", "--yes"],
    ["engine", "--time-scale", "0"],
    ["procedure", "constant-speed", "--options", '{"catch_s": NaN}', "--yes"],
    ["history", "--limit", "99999999999999999999999"],
    ["tune", "--method", "robust", "--seed", "-1"],
]


#: Bad arguments over the engine's socket: (command, arguments, the name the refusal
#: must give).
BAD_IPC = [
    ("sim_faults", {"wheel_1_slip": "abc"}, "wheel_1_slip"),
    ("sim_faults", {"outage_s": -1}, "outage_s"),
    ("sim_faults", {"delay_s": 1e308}, "delay_s"),
    ("set_mode", {"mode": "manual", "rate_kg_h": 1e308}, "rate_kg_h"),
    ("set_mode", {"mode": "manual", "voltage_v": 7.0}, "voltage_v"),
    ("set_mode", {"mode": "manual", "rate_kg_h": 100.0, "duration_s": 1e308}, "duration_s"),
    ("procedure_start", {"procedure": "constant-speed", "resume_run_id": "no-such-run"},
     "resume_run_id"),
]


def ipc_bad_inputs(work: Path) -> dict[str, Any]:
    """Each must be refused naming the argument, leave the engine in stop, and the
    simulator ticking."""
    from app.engine.ipc import EngineError

    svc = _engine(work, "bad-ipc", Config(), 1.0)
    counts = {"tried": 0, "clean": 0, "tracebacks": 0, "hangs": 0, "wrong_data": 0,
              "unclear": 0}
    details = []
    try:
        with IpcClient(svc.socket_path, timeout_s=10.0) as c:
            c.call("take_control")
            for cmd, args, name in BAD_IPC:
                counts["tried"] += 1
                try:
                    c.call(cmd, **args)
                    verdict = "wrong_data"
                except EngineError as exc:
                    verdict = "clean" if name in str(exc) and "internal error" not in \
                        str(exc) else ("tracebacks" if "internal error" in str(exc)
                                       else "unclear")
                except TimeoutError:
                    verdict = "hangs"
                status = c.call("status")
                if status["mode"] != "stop":
                    verdict = "wrong_data"
                    c.call("set_mode", mode="stop")
                counts[verdict] += 1
                details.append({"cmd": cmd, "args": repr(args), "verdict": verdict})
            t0 = c.call("status")["t_s"]
            time.sleep(0.5)
            if c.call("status")["t_s"] <= t0 or svc.devices.sim.failure:
                counts["wrong_data"] += 1
                details.append({"cmd": "-", "args": "", "verdict": "simulator stopped"})
    finally:
        svc.stop()
    return {**counts, "details": details}


def bad_inputs(work: Path) -> dict[str, Any]:
    env = {**os.environ, "FERTIBENCH_DATA_DIR": str(work / "bad-data"),
           "FERTIBENCH_RUNTIME_DIR": str(work / "bad-run")}
    weights = work / "weights.csv"
    weights.write_text("point_key,repetition,weighed_g\ncs:v2:q251,1,60,5\n")
    open_dir = work / "open-run"
    open_dir.mkdir(mode=0o777)
    open_dir.chmod(0o777)
    counts = {"tried": 0, "clean": 0, "tracebacks": 0, "hangs": 0, "wrong_data": 0,
              "unclear": 0}
    details = []
    cases = [(argv, env) for argv in BAD_INPUTS] + [
        (["procedure", "constant-speed", "--weights", str(weights), "--yes"], env),
        (["status"], {**env, "FERTIBENCH_RUNTIME_DIR": str(open_dir)}),
    ]
    for argv, case_env in cases:
        counts["tried"] += 1
        try:
            p = subprocess.run([sys.executable, "-m", "app.cli", *argv], env=case_env,
                               cwd=ROOT,
                               capture_output=True, text=True, timeout=60)
        except subprocess.TimeoutExpired:
            counts["hangs"] += 1
            details.append({"argv": argv, "verdict": "hang"})
            continue
        err = p.stderr.strip()
        if "Traceback" in p.stderr:
            verdict = "traceback"
        elif p.returncode == 0:
            verdict = "wrong_data"
        elif p.returncode == 2 and err.count("\n") == 0 and err:
            verdict = "clean"
        else:
            verdict = "unclear"
        key = {"traceback": "tracebacks", "wrong_data": "wrong_data", "clean": "clean",
               "unclear": "unclear"}[verdict]
        counts[key] += 1
        details.append({"argv": argv, "verdict": verdict, "exit": p.returncode,
                        "stderr": err[-200:]})
    return {**counts, "details": details}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true")
    p.add_argument("--quick", action="store_true", help="1 trial, 30 s of noisy link")
    p.add_argument("--trials", type=int, default=3)
    args = p.parse_args()
    if not 1 <= args.trials <= 20:
        p.error("--trials must be within [1, 20]")
    trials = 1 if args.quick else args.trials
    noisy_s = 30.0 if args.quick else 120.0
    work = Path(tempfile.mkdtemp(prefix="fb-faults-", dir="/tmp"))
    t0 = time.perf_counter()
    granular = cut_link(work, "granular", trials)
    liquid = cut_link(work, "liquid", trials)
    drop = noisy_link(work, "drop_probability", 0.10, noisy_s, 1.0)
    corrupt = noisy_link(work, "corrupt_probability", 0.05, noisy_s, "max")
    death = client_death(work, trials)
    bad = bad_inputs(work)
    ipc = ipc_bad_inputs(work)
    for k in ("tried", "clean", "tracebacks", "hangs", "wrong_data", "unclear"):
        bad[k] += ipc[k]
    bad["details"] += ipc["details"]
    safe = granular["safe_ms"] + liquid["safe_ms"]
    alarm = granular["alarm_ms"] + liquid["alarm_ms"]
    reconnect = granular["reconnect_ms"] + liquid["reconnect_ms"]
    report = {
        "safe_output_ms_max": max(safe), "safe_output_ms_median": statistics.median(safe),
        "safe_output_ms": {"granular_da": granular["safe_ms"], "liquid_vfd": liquid["safe_ms"]},
        "alarm_visible_ms_max": max(alarm), "alarm_visible_ms_median": statistics.median(alarm),
        "reconnect_ms_max": max(reconnect),
        "periods_missing": sum(granular["missing"]) + sum(liquid["missing"])
        + drop["missing"] + corrupt["missing"],
        "watchdog_trips": drop["watchdog_trips"], "failed_runs": drop["failed_runs"],
        "drop_10pct": drop, "corrupt_5pct": corrupt,
        "implausible_values_accepted": corrupt["implausible_values_accepted"],
        "client_death_stop_ms_max": max(death), "client_death_stop_ms": death,
        "bad_inputs": bad, "noisy_bench_s": noisy_s, "trials": trials,
        "wall_s": time.perf_counter() - t0,
    }
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        for k, v in report.items():
            if k not in ("bad_inputs", "drop_10pct", "corrupt_5pct"):
                print(f"{k}: {v}")
        print(f"drop 10 %: {drop}")
        print(f"corrupt 5 %: {corrupt}")
        print("bad inputs:", {k: v for k, v in bad.items() if k != "details"})
        for d in bad["details"]:
            if d["verdict"] != "clean":
                print("  ", d)
    return 0


if __name__ == "__main__":
    sys.exit(main())
