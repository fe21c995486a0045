"""The issue's "what it must show", end to end (bench/lab.py --quick): a constant-speed
test on each of two simulated benches with engines, the lab server stopped for the
second test and started again; afterwards ``history --lab --json`` lists both runs with
their points exactly once, matching each bench's SQLite row for row, and every table of
both benches is in the lab row for row."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.slow


def test_two_benches_an_outage_and_one_history():
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "lab.py"), "--quick",
                          "--json"], capture_output=True, text=True, timeout=420, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    figures = json.loads(out.stdout)
    assert (figures["lost"], figures["duplicated"]) == (0, 0)
    runs = figures["runs"]
    listed = figures["history_runs"]  # the two tests and each engine's session run
    assert {f"bench-a/{runs['bench-a']}", f"bench-b/{runs['bench-b']}"} <= set(listed)
    assert len(listed) == len(set(listed)) == 4
    assert figures["history_points"] >= 2
    assert figures["queued_while_down"] > 0  # bench B's test really ran with the lab down
    assert figures["sync_lag_p99_s"] >= figures["sync_lag_p50_s"] > 0
    assert figures["records_per_s"] > 0
