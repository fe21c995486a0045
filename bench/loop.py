"""Engine loop benchmark: ``python bench/loop.py [--json] [--duration-s 60] [--hogs N]``.

Runs the real engine process (``fertibench engine``) at 100 ms in real time for
``--duration-s`` (default 60 s) against the simulated PLC over Modbus TCP, in manual
mode at 100 kg/h, while (a) a client subscribes to telemetry and reads it, and (b)
``--hogs`` CPU-heavy processes (default 1) spin -- started by this script, never
real-time. Prints the engine's own lateness figures (p50 / p99 / max over the run, from
its per-cycle log), overruns and the scheduling its loop was granted (``status``).

``--lab-backlog N``: the engine replicates to a lab (a PostgreSQL this script starts,
tests/lab/pg_local.py) and N points are queued in its store as the run starts, so its
shipper thread ships them during the measured run (``lab_shipped`` says how many it did):
the loop's figures beside a run without a lab show what the replication costs the loop.

``--json`` prints ``{"lateness_p50_ms", "lateness_p99_ms", "lateness_max_ms",
"overruns", "cycles", "scheduling", "hogs", "lab_backlog", "lab_shipped"}`` (+
``machine``). Targets: p99 <= 1 ms
where real-time scheduling is granted (<= 5 ms where not), 0 overruns. The machine is
shared and noisy: the figures are one run's; repeat for a spread.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The repository first: run as a script, sys.path[0] is bench/, whose control.py would
# shadow the control package (and a PYTHONPATH holding the root would come after it).
sys.path[:] = [p for p in sys.path if p and Path(p).resolve() != ROOT / "bench"]
sys.path.insert(0, str(ROOT))

from app.engine.ipc import IpcClient  # noqa: E402
from app.engine.launcher import wait_for_socket  # noqa: E402
from app.engine.recorder import read_cycle_log  # noqa: E402


def burn(stop_at: float) -> None:
    """CPU-heavy task: pure-Python arithmetic until ``stop_at`` (monotonic)."""
    x = 0
    while time.monotonic() < stop_at:
        for i in range(10_000):
            x = (x * 31 + i) % 1_000_003


def _queue_points(store: Path, n: int) -> None:
    """``n`` points of a run of their own, queued in the outbox in one transaction."""
    import sqlite3

    db = sqlite3.connect(store, timeout=10, isolation_level=None)
    db.execute("BEGIN IMMEDIATE")
    db.execute("INSERT INTO runs (id, kind, rig, started_at, status, config_hash, meta_json) "
               "VALUES ('BACKLOG', 'free', 'granular', '2026-12-18T00:00:00.000+00:00', "
               "'completed', 'bench', '{}')")
    db.executemany("INSERT INTO procedure_points (run_id, procedure, point_key, repetition, "
                   "data_json, created_at) VALUES ('BACKLOG', 'free', ?, 0, ?, "
                   "'2026-12-18T00:00:01.000+00:00')",
                   [(f"k{i}", f'{{"weighed_g": {1000 + i}}}') for i in range(n)])
    db.execute("COMMIT")
    db.close()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--duration-s", type=float, default=60.0)
    p.add_argument("--json", action="store_true")
    p.add_argument("--hogs", type=int, default=1, help="CPU hog processes beside the loop")
    p.add_argument("--lab-backlog", type=int, default=0, metavar="N",
                   help="replicate to a lab and queue N points as the run starts")
    args = p.parse_args()
    if not 0 <= args.lab_backlog <= 1_000_000:
        p.error("--lab-backlog must be within [0, 1000000]")
    if not 0 < args.duration_s <= 3600:
        p.error("--duration-s must be within (0, 3600] s")
    if not 0 <= args.hogs <= 16:
        p.error("--hogs must be within [0, 16]")
    tmp = Path(tempfile.mkdtemp(prefix="fb-bench-", dir="/tmp"))
    env = {**os.environ, "FERTIBENCH_RUNTIME_DIR": str(tmp / "run"),
           "FERTIBENCH_DATA_DIR": str(tmp / "data")}
    (tmp / "data").mkdir()
    server = None
    config: list[str] = []
    if args.lab_backlog:
        from tests.lab.pg_local import LocalPostgres

        server = LocalPostgres().start()
        (tmp / "bench.toml").write_text(
            f'[lab]\ndatabase_url = "{server.create_database("lab")}"\n', encoding="utf-8")
        config = ["--config", str(tmp / "bench.toml")]
    engine = subprocess.Popen([sys.executable, "-m", "app.cli", "engine", *config], env=env,
                              cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sock = tmp / "run" / "default.sock"
    burners: list[mp.Process] = []
    try:
        wait_for_socket(sock, 30, engine)
        with IpcClient(sock, timeout_s=10) as c:
            c.call("take_control")
            c.subscribe(telemetry=True, events=True)
            run_id = c.call("set_mode", mode="manual", rate_kg_h=100.0)["run_id"]
            scheduling = c.call("status").get("scheduling")
            if args.lab_backlog:
                _queue_points(tmp / "data" / "fertibench.sqlite", args.lab_backlog)
            for _ in range(args.hogs):
                burner = mp.Process(target=burn, args=(time.monotonic() + args.duration_s,))
                burner.start()
                burners.append(burner)
            end = time.monotonic() + args.duration_s
            received = 0
            while time.monotonic() < end:
                if c.poll(0.5) is not None:
                    received += 1
            lab = c.call("status")["lab"]
            c.call("set_mode", mode="stop")
            c.call("shutdown")
        engine.wait(30)
    finally:
        for burner in burners:
            burner.join()
        if engine.poll() is None:
            engine.kill()
            engine.wait()
        if server is not None:
            server.destroy()
    _, _, rows = read_cycle_log(tmp / "data" / "runs" / f"{run_id}.csv")
    lateness = sorted(r["lateness_ms"] for r in rows)

    def pct(q: float) -> float:
        return lateness[min(len(lateness) - 1, int(round(q * (len(lateness) - 1))))]

    out = {"lateness_p50_ms": pct(0.50), "lateness_p99_ms": pct(0.99),
           "lateness_max_ms": lateness[-1], "overruns": sum(r["overrun"] for r in rows),
           "cycles": len(rows), "telemetry_messages": received,
           "scheduling": scheduling, "hogs": args.hogs, "lab_backlog": args.lab_backlog,
           "lab_shipped": (args.lab_backlog + 1 - lab["backlog"]) if lab.get("configured")
           else 0,
           "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                       "python": platform.python_version()}}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"engine loop, {args.duration_s:g} s at 100 ms with a telemetry client and "
              f"{args.hogs} CPU hog(s) ({out['machine']['cpus']} CPUs), scheduling "
              f"{scheduling}:")
        print(f"  cycles {out['cycles']}, overruns {out['overruns']}, telemetry received "
              f"{received}")
        if args.lab_backlog:
            print(f"  lab: {out['lab_shipped']} of {args.lab_backlog + 1} queued records "
                  "shipped during the run")
        print(f"  lateness p50 {out['lateness_p50_ms']:.2f} ms, p99 "
              f"{out['lateness_p99_ms']:.2f} ms (target <= 1 real-time, <= 5 not), max "
              f"{out['lateness_max_ms']:.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
