"""Two benches, one lab, an outage: ``python bench/lab.py [--json] [--quick]``.

The scenario of issue 17, against a PostgreSQL 16 it starts itself (the ``pgserver``
wheel's binaries, tests/lab/pg_local.py):

1. two simulated benches (``bench-a``, ``bench-b``), each an engine process of its own
   (``fertibench engine --time-scale max``) with ``[lab] database_url`` set;
2. a constant-speed test on bench A through ``fertibench procedure`` (the engine ships as
   it records);
3. the lab server stopped (``pg_ctl stop -m fast``), the constant-speed test on bench B
   while it is down, ``--outage-s`` more (10 s), the server started again: B's engine
   ships its backlog by itself;
4. ``fertibench history --lab --json`` compared with each bench's SQLite, run by run and
   point by point, and every replicated table checked row for row (``lab sync --verify``'s
   check): ``lost`` (bench rows missing in the lab, or differing) and ``duplicated`` (lab
   rows beyond one per bench row, or runs/points listed twice by ``history --lab``);
5. the shipper's throughput: ``--burst`` points (20000) queued at once in a third store,
   drained by a shipper with the default batch size: ``records_per_s``.

``sync_lag_*``: per lab row, ``synced_at - queued_at`` (the lab's commit of the row's
latest state minus the bench queueing it; one machine, one clock) over the two benches'
rows: the median is the online lag, the 99th percentile includes bench B's rows queued
during the outage (their lag is the outage). ``online_lag_*``: the rows queued while the
server was up. Medians of single runs on a shared 2-CPU machine: read the orders of
magnitude, not the digits.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [p for p in sys.path if p and Path(p).resolve() != ROOT / "bench"]
sys.path.insert(0, str(ROOT))

import psycopg  # noqa: E402

from app.engine.store import Store  # noqa: E402
from app.engine.store_schema import OUTBOX_TABLES  # noqa: E402
from app.lab.outbox import Outbox  # noqa: E402
from app.lab.settings import LabSection  # noqa: E402
from app.lab.shipper import LabShipper  # noqa: E402
from app.lab.verify import verify  # noqa: E402
from tests.lab.pg_local import Bench, LocalPostgres, make_bench, wait_for  # noqa: E402

CONSTANT_SPEED = ["--repetitions", "1", "--yes", "--json", "--options",
                  json.dumps({"speeds_kmh": [6], "targets_g_min": [1110], "catch_s": 30})]


def _env(bench: Bench) -> dict[str, str]:
    run = bench.data.parent / "run"
    run.mkdir(exist_ok=True)
    return {**os.environ, "PYTHONPATH": str(ROOT), "FERTIBENCH_DATA_DIR": str(bench.data),
            "FERTIBENCH_RUNTIME_DIR": str(run)}


def _cli(bench: Bench, *args: str, timeout_s: float = 300) -> dict:
    out = subprocess.run([sys.executable, "-m", "app.cli", *args], env=_env(bench),
                         capture_output=True, text=True, timeout=timeout_s, cwd=ROOT)
    if out.returncode not in (0, 1):
        raise RuntimeError(f"fertibench {' '.join(args)}: {out.returncode}\n{out.stderr}")
    return json.loads(out.stdout)


def _backlog(bench: Bench) -> int:
    with Outbox(bench.store) as outbox:
        return outbox.state().backlog


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def _lags(url: str, bench_ids: list[str], outage: tuple[float, float]
          ) -> tuple[list[float], list[float]]:
    """All lags [s], and those of the rows queued outside ``outage`` (epoch s, from the
    server's stop to its start: online)."""
    lags, online = [], []
    with psycopg.connect(url) as conn:
        for table in OUTBOX_TABLES:
            for lag, queued in conn.execute(
                    f"SELECT EXTRACT(EPOCH FROM synced_at - queued_at)::float8, "  # noqa: S608
                    f"EXTRACT(EPOCH FROM queued_at)::float8 FROM {table} "
                    "WHERE bench_id = ANY(%s)", (bench_ids,)):
                lags.append(lag)
                if not outage[0] <= queued <= outage[1]:
                    online.append(lag)
    return lags, online


def _history_matches(history: dict, benches: list[Bench]) -> tuple[int, int]:
    """(lost, duplicated) between ``history --lab --json`` and the benches' stores."""
    lost = duplicated = 0
    listed: dict[tuple[str, str], list[dict]] = {}
    for run in history["runs"]:
        listed.setdefault((run["bench"], run["id"]), []).append(run)
    for bench in benches:
        with Store(bench.store) as store:
            for run in store.runs(100_000):
                rows = listed.get((bench.name, run.id), [])
                if not rows:
                    lost += 1 + len(store.points(run.id))
                    continue
                duplicated += len(rows) - 1
                lab_run = rows[0]
                same = all(lab_run[k] == getattr(run, k) for k in
                           ("kind", "rig", "started_at", "ended_at", "status", "operator",
                            "material"))
                lost += 0 if same else 1
                local = {p.id: p for p in store.points(run.id)}
                seen: dict[int, int] = {}
                for p in lab_run["points"]:
                    seen[p["id"]] = seen.get(p["id"], 0) + 1
                    q = local.get(p["id"])
                    if q is None or any(p[k] != getattr(q, k) for k in (
                            "procedure", "point_key", "repetition", "data", "created_at",
                            "config_hash", "calibration_version", "seed")):
                        lost += 1
                duplicated += sum(n - 1 for n in seen.values())
                lost += sum(1 for i in local if i not in seen)
    return lost, duplicated


def _burst(url: str, points: int) -> float:
    """Records per second a shipper drains from a backlog of ``points`` points."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "burst.sqlite"
        with Store(path) as store:
            store.create_run("BURST", "free", rig="granular", config_hash="bench")
            with store._tx() as db:  # one transaction: the triggers queue every point
                db.executemany(
                    "INSERT INTO procedure_points (run_id, procedure, point_key, "
                    "repetition, data_json, created_at) VALUES ('BURST', 'free', ?, 0, ?, "
                    "'2026-12-18T00:00:00.000+00:00')",
                    [(f"k{i}", json.dumps({"weighed_g": 1000.0 + i, "theta_pct": 98.2}))
                     for i in range(points)])
        shipper = LabShipper(LabSection(database_url=url, sync_interval_s=0.1), path,
                             "burst")
        t0 = time.perf_counter()
        shipper.start()
        try:
            wait_for(lambda: shipper.status()["state"] == "synced"
                     and shipper.status()["backlog"] == 0, 600, "the burst", poll_s=0.01)
        finally:
            elapsed = time.perf_counter() - t0
            shipper.close()
    return (points + 1) / elapsed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--quick", action="store_true", help="a smaller burst (2000)")
    parser.add_argument("--burst", type=int, default=None, help="points of the burst (20000)")
    parser.add_argument("--outage-s", type=float, default=None,
                        help="how long the lab stays down after bench B's test (10 s; "
                             "--quick 2 s)")
    args = parser.parse_args(argv)
    outage_s = args.outage_s if args.outage_s is not None else (2.0 if args.quick else 10.0)
    if not 0 <= outage_s <= 3600:
        parser.error(f"--outage-s must be within [0, 3600] s, got {outage_s:g}")
    burst = args.burst or (2000 if args.quick else 20_000)
    if not 1 <= burst <= 1_000_000:
        parser.error(f"--burst must be within [1, 1000000], got {burst}")

    server = LocalPostgres().start()
    root = Path(tempfile.mkdtemp(prefix="fblab-"))
    engines: list[subprocess.Popen] = []
    try:
        url = server.create_database("lab")
        benches = [make_bench(root, name, url) for name in ("bench-a", "bench-b")]
        for bench in benches:
            Store(bench.store).close()
            engines.append(subprocess.Popen(
                [sys.executable, "-m", "app.cli", "engine", "--config", str(bench.config),
                 "--time-scale", "max"], env=_env(bench), cwd=ROOT, start_new_session=True,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        for bench in benches:
            wait_for(lambda b=bench: _cli(b, "lab", "sync", "--status", "--json", "--config",
                                          str(b.config)).get("state") == "synced",
                     120, f"{bench.name}'s engine synced", poll_s=0.5)
        a, b = benches
        run_a = _cli(a, "procedure", "constant-speed", "--config", str(a.config),
                     *CONSTANT_SPEED)["run_id"]
        wait_for(lambda: _backlog(a) == 0, 60, "bench A shipped")
        down_at = time.time()
        server.stop("fast")
        run_b = _cli(b, "procedure", "constant-speed", "--config", str(b.config),
                     *CONSTANT_SPEED)["run_id"]
        queued_while_down = _backlog(b)
        time.sleep(outage_s)  # B's shipper backs off meanwhile (1 s, 2 s, ... retry_max_s)
        server.start()
        up_at = time.time()
        for bench in benches:
            wait_for(lambda bench=bench: _backlog(bench) == 0, 300, f"{bench.name} shipped",
                     poll_s=0.1)
        history = _cli(a, "history", "--lab", "--json", "--config", str(a.config))
        h_lost, h_dup = _history_matches(history, benches)
        with psycopg.connect(url) as conn:
            checks = [verify(bench.store, conn) for bench in benches]
        lags, online = _lags(url, [c.bench_id for c in checks], (down_at, up_at))
        records_per_s = _burst(url, burst)
        totals = [c.totals() for c in checks]
        out = {
            "sync_lag_p50_s": round(statistics.median(lags), 3),
            "sync_lag_p99_s": round(_percentile(lags, 0.99), 3),
            "online_lag_p50_s": round(statistics.median(online), 3),
            "online_lag_p99_s": round(_percentile(online, 0.99), 3),
            "records_per_s": round(records_per_s),
            "lost": sum(t["lost"] + t["mismatched"] for t in totals) + h_lost,
            "duplicated": sum(t["duplicated"] + t["extra"] for t in totals) + h_dup,
            "records": sum(t["rows"] for t in totals),
            "runs": {a.name: run_a, b.name: run_b},
            "history_runs": sorted(f"{r['bench']}/{r['id']}" for r in history["runs"]),
            "history_points": sum(len(r["points"]) for r in history["runs"]),
            "outage_s": round(up_at - down_at, 1),
            "queued_while_down": queued_while_down,
            "burst_points": burst,
        }
    finally:
        for proc in engines:
            try:
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(30)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                os.killpg(proc.pid, signal.SIGKILL)
        server.destroy()
        shutil.rmtree(root, ignore_errors=True)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for key, value in out.items():
            print(f"{key:>20}: {value}")
    return 0 if out["lost"] == 0 and out["duplicated"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
