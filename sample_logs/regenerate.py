"""Record the sample runs on the simulated bench and render their reports.

``python sample_logs/regenerate.py`` runs, through the real engine (simulated FX3U over
Modbus TCP, scale on a pty; seed 1; the clock as fast as possible), a flowmeter accuracy
test, a constant-speed bench test with 3 repetitions (2, 4, 6 km/h x 251, 719, 1110
g/min), an n(Vc) and a q(n, L) calibration. Each lands in ``sample_logs/<procedure>/``
as ``cycle_log.csv`` (every control cycle of the run, as the engine recorded it) and
``report.html`` / ``report.md``, rendered from that log alone -- the same as
``fertibench report --from-log sample_logs/<procedure>/cycle_log.csv``.
tests/test_sample_logs.py checks that the committed reports match what the code renders.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

RUNS = {
    "flowmeter-accuracy": {},
    "constant-speed": {"speeds_kmh": [2.0, 4.0, 6.0], "repetitions": 3},
    "calibrate-speed": {},
    "calibrate-discharge": {},
}


def render_sample(folder: Path) -> None:
    from app.reports import render_from_log

    log = folder / "cycle_log.csv"
    for fmt, name in (("html", "report.html"), ("md", "report.md")):
        (folder / name).write_text(render_from_log(log, fmt), encoding="utf-8", newline="")


def record() -> None:
    tmp = Path(tempfile.mkdtemp(prefix="fb-samples-", dir="/tmp"))
    os.environ["FERTIBENCH_RUNTIME_DIR"] = str(tmp / "run")
    os.environ["FERTIBENCH_DATA_DIR"] = str(tmp / "data")
    import argparse

    from app.commands.procedure import Responder, _follow
    from app.config import loads
    from app.engine.ipc import IpcClient
    from app.engine.service import EngineService

    # Headless answers: the operator steps (the hand-set gate of calibrate-discharge)
    # confirmed; new calibrations are saved but not activated, so every sample run uses
    # the same (paper) calibration.
    answers = argparse.Namespace(yes=True, override_reason=None, activate=False)

    cfg = loads('[bench]\noperator = "sample run"\nmaterial = "urea granules (simulated)"\n')
    svc = EngineService(cfg, time_scale="max").start_background()
    try:
        with IpcClient(svc.socket_path, timeout_s=60) as client:
            client.call("take_control")
            client.subscribe()
            for name, options in RUNS.items():
                run_id = client.call("procedure_start", procedure=name,
                                     options=options)["run_id"]
                status = _follow(client, run_id, Responder(answers, None), quiet=True)
                print(f"{name}: {status}", flush=True)
                if status != "completed":
                    raise SystemExit(f"{name} ended {status}: {client.call('status')['alarms']}")
                folder = ROOT / "sample_logs" / name
                folder.mkdir(parents=True, exist_ok=True)
                shutil.copy(tmp / "data" / "runs" / f"{run_id}.csv", folder / "cycle_log.csv")
    finally:
        svc.stop()
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> int:
    if "--render-only" not in sys.argv:
        record()
    for name in RUNS:
        render_sample(ROOT / "sample_logs" / name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
