"""The test suite with the machine's CPUs busy: ``python bench/under_load.py [--runs 2]
[--hogs 2] [--json]`` (``make test-under-load``).

Timing-dependent tests must wait on events, not on sleeps that happen to be long enough
on an idle machine; three once failed only when the machine was busy. This runs
``make test`` ``--runs`` times in a row with ``--hogs`` processes spinning beside it
(default: one per CPU, two on the bench PC) and prints each run's exit status and wall
time; it passes when every run passed. The hogs run at the same priority as the suite
(no nice), as another user's job on a shared machine would.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _spin() -> None:
    x = 0
    while True:
        x = (x * 1103515245 + 12345) % 2147483648


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=2, help="make test runs in a row (1-10)")
    p.add_argument("--hogs", type=int, default=os.cpu_count() or 2,
                   help="busy processes beside the suite (0-16; default one per CPU)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    if not 1 <= a.runs <= 10:
        p.error(f"--runs must be within [1, 10], got {a.runs}")
    if not 0 <= a.hogs <= 16:
        p.error(f"--hogs must be within [0, 16], got {a.hogs}")
    ctx = multiprocessing.get_context("spawn")
    hogs = [ctx.Process(target=_spin, daemon=True) for _ in range(a.hogs)]
    for h in hogs:
        h.start()
    runs = []
    try:
        for i in range(a.runs):
            t0 = time.monotonic()
            out = subprocess.run(["make", "test"], cwd=ROOT, capture_output=True, text=True)
            elapsed = time.monotonic() - t0
            tail = (out.stdout + out.stderr).strip().splitlines()[-1:] or [""]
            runs.append({"run": i + 1, "rc": out.returncode, "wall_s": round(elapsed, 1),
                         "last_line": tail[0]})
            if not a.json:
                print(f"run {i + 1}: rc {out.returncode}, {elapsed:.0f} s: {tail[0]}",
                      flush=True)
            if out.returncode != 0:
                sys.stderr.write(out.stdout[-6000:] + out.stderr[-2000:])
    finally:
        for h in hogs:
            h.terminate()
        for h in hogs:
            h.join()
    report = {"hogs": a.hogs, "cpus": os.cpu_count(), "runs": runs,
              "passed": all(r["rc"] == 0 for r in runs)}
    if a.json:
        print(json.dumps(report, indent=1))
    else:
        print("passed" if report["passed"] else "FAILED")
    return 0 if report["passed"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
