"""TUI benchmark: ``python bench/tui.py [--json] [--repeats N] [--run-s S]``.

Runs the engine (``fertibench engine`` = ``EngineService.run_foreground``, simulated
bench, real time) as its own process in a temporary runtime/data directory, as deployed,
and measures:

(a) ``cold_start_s``: a fresh interpreter running the TUI (``FertibenchApp`` on an
    ``EngineLink``, headless at 80x24) from process launch to the first frame (Textual's
    ``Ready``: DOM mounted, first screen painted); ``first_telemetry_s`` to the first
    telemetry snapshot drawn. Medians of ``--repeats`` launches; target start <= 1.5 s.
(b) ``lateness_p99_ms``: engine cycle lateness p99 [ms] of a manual 100 kg/h run of
    ``--run-s`` seconds while a TUI shows the Monitoring page (trend plots redrawn at
    10 Hz), from the engine's own run summary; ``baseline_p99_ms`` is the same run with
    no TUI attached. Target p99 <= 5 ms.

(c) ``tui_rss_peak_mb``: the TUI's resident memory (``VmRSS``) over a full constant-speed
    test (6 speeds x 3 targets x 3 repetitions = 54 catches, the simulated scale
    weighing) on an engine at ``--time-scale max`` while the TUI shows the Procedures
    page, sampled every 0.5 s; ``logs_mb`` the run's and the session's cycle logs
    together. Targets: RSS <= 150 MB, logs <= 20 MB (``--no-procedure`` skips it).

Process start and first frame are compared on ``time.monotonic`` (CLOCK_MONOTONIC,
shared by all processes on Linux).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The repository first: run as a script, sys.path[0] is bench/, whose control.py would
# shadow the control package (and a PYTHONPATH holding the root would come after it).
sys.path[:] = [p for p in sys.path if p and Path(p).resolve() != ROOT / "bench"]
sys.path.insert(0, str(ROOT))

TARGET_START_S = 1.5
TARGET_P99_MS = 5.0
TARGET_RSS_MB = 150.0
TARGET_LOGS_MB = 20.0


# -- child: the TUI, headless --------------------------------------------------------------

def tui_child(socket: str, page: str, hold: bool) -> int:
    """Run the TUI on ``socket``; print ``FRAME t``, ``TELEMETRY t`` and ``PAGE t``
    (monotonic seconds). Without ``hold`` exit after the first telemetry; with it run
    until stdin closes."""
    from app.tui.app import FertibenchApp
    from app.tui.link import EngineLink, TelemetryUpdated

    class Timed(FertibenchApp):
        seen_telemetry = False

        def on_ready(self) -> None:
            print(f"FRAME {time.monotonic():.6f}", flush=True)
            if page:
                self.switch_mode(page)
                self.call_after_refresh(
                    lambda: print(f"PAGE {time.monotonic():.6f}", flush=True))

        def on_telemetry_updated(self, message: TelemetryUpdated) -> None:
            if self.seen_telemetry:
                return  # FertibenchApp's own handler (called after this one) draws it
            self.seen_telemetry = True
            self.call_after_refresh(self._first_telemetry_drawn)

        def _first_telemetry_drawn(self) -> None:
            print(f"TELEMETRY {time.monotonic():.6f}", flush=True)
            if not hold:
                self.exit()

    link = EngineLink(socket)
    app = Timed(link)
    if hold:
        def wait_stdin() -> None:
            sys.stdin.read()
            app.call_from_thread(app.exit)

        threading.Thread(target=wait_stdin, daemon=True).start()
    try:
        app.run(headless=True, size=(80, 24))
    finally:
        link.stop()
    return 0


# -- parent --------------------------------------------------------------------------------

def _env(root: Path) -> dict[str, str]:
    return {**os.environ, "FERTIBENCH_RUNTIME_DIR": str(root / "run"),
            "FERTIBENCH_DATA_DIR": str(root / "data"), "PYTHONPATH": str(ROOT)}


def _start_engine(root: Path, time_scale: str | None = None
                  ) -> tuple[subprocess.Popen, Path]:
    from app.engine.launcher import wait_for_socket

    env = _env(root)
    log = open(root / "engine.log", "ab")  # noqa: SIM115 - closed when the engine is stopped
    args = [sys.executable, "-m", "app.cli", "engine"]
    if time_scale:
        args += ["--time-scale", time_scale]
    proc = subprocess.Popen(args, cwd=ROOT, env=env,
                            stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
    log.close()
    os.environ.update(env)  # socket_path() and IpcClient in this process use the same dirs
    from app.engine.paths import socket_path

    sock = socket_path("default")
    wait_for_socket(sock, 60.0, proc)
    return proc, sock


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _spawn_tui(sock: Path, root: Path, page: str, hold: bool) -> tuple[subprocess.Popen, float]:
    args = [sys.executable, str(Path(__file__).resolve()), "--tui-child", str(sock)]
    if page:
        args += ["--page", page]
    if hold:
        args.append("--hold")
    t0 = time.monotonic()
    proc = subprocess.Popen(args, cwd=ROOT, env=_env(root), stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    return proc, t0


def _close_tui(tui: subprocess.Popen) -> None:
    """End a ``--hold`` TUI child (its stdin closes; killed if it does not exit)."""
    assert tui.stdin is not None
    tui.stdin.close()
    try:
        tui.wait(20)
    except subprocess.TimeoutExpired:
        tui.kill()
        tui.wait()


def _read_marks(proc: subprocess.Popen, until: str, timeout_s: float = 60.0) -> dict[str, float]:
    marks: dict[str, float] = {}
    deadline = time.monotonic() + timeout_s
    assert proc.stdout is not None
    while until not in marks and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        key, _, value = line.strip().partition(" ")
        if key in ("FRAME", "TELEMETRY", "PAGE"):
            marks[key] = float(value)
    if until not in marks:
        raise RuntimeError(f"the TUI did not report {until} (exit code {proc.poll()})")
    return marks


def cold_start(sock: Path, root: Path) -> tuple[float, float]:
    """One launch: (seconds to the first frame, seconds to the first telemetry drawn)."""
    proc, t0 = _spawn_tui(sock, root, "", hold=False)
    try:
        marks = _read_marks(proc, "TELEMETRY")
    finally:
        proc.wait(30)
    return marks["FRAME"] - t0, marks["TELEMETRY"] - t0


def run_p99(sock: Path, run_s: float) -> dict:
    """A manual 100 kg/h run of ``run_s`` real seconds; the engine's run summary."""
    from app.engine.ipc import IpcClient

    with IpcClient(sock, timeout_s=10.0) as client:
        client.call("take_control", force=True)
        run_id = client.call("set_mode", mode="manual", rate_kg_h=100.0)["run_id"]
        time.sleep(run_s)
        client.call("set_mode", mode="stop")
        summary = client.call("run_summary", run_id=run_id)
        client.call("release_control")
    return summary


def _rss_mb(pid: int) -> float | None:
    """Resident memory of process ``pid`` [MB] (Linux ``/proc``), ``None`` if gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return None


def procedure_memory() -> dict:
    """(c): a 54-catch constant-speed test at --time-scale max with the TUI on F5."""
    from app.engine.ipc import IpcClient

    root = Path(tempfile.mkdtemp(prefix="fbm-", dir="/tmp"))
    engine, sock = _start_engine(root, "max")
    samples: list[float] = []
    try:
        tui, _ = _spawn_tui(sock, root, "procedures", hold=True)
        try:
            if "TELEMETRY" not in _read_marks(tui, "PAGE"):
                _read_marks(tui, "TELEMETRY")
            t0 = time.monotonic()
            with IpcClient(sock, timeout_s=30.0) as client:
                client.call("take_control", force=True)
                client.subscribe()
                run_id = client.call("procedure_start", procedure="constant-speed",
                                     options={})["run_id"]
                next_sample = 0.0
                while True:
                    msg = client.poll(0.2)
                    if time.monotonic() >= next_sample:
                        next_sample = time.monotonic() + 0.5
                        rss = _rss_mb(tui.pid)
                        if rss is not None:
                            samples.append(rss)
                    if msg is not None and msg.type == "event" and msg.event == "run_ended" \
                            and msg.data.get("run_id") == run_id:
                        ended = msg.data
                        break
                    if time.monotonic() - t0 > 1800:
                        raise RuntimeError("the constant-speed test took over 30 minutes")
                status = client.call("status")
                client.call("release_control")
            real_s = time.monotonic() - t0
        finally:
            _close_tui(tui)
    finally:
        _stop(engine)
    runs = root / "data" / "runs"
    run_log = runs / f"{run_id}.csv"
    session_log = runs / f"{status['session_id']}.csv.gz"
    logs_mb = (run_log.stat().st_size + session_log.stat().st_size) / 1e6
    peak = max(samples) if samples else None
    return {"tui_rss_start_mb": _round(samples[0] if samples else None),
            "tui_rss_peak_mb": _round(peak), "tui_rss_end_mb": _round(samples[-1]
                                                                     if samples else None),
            "target_rss_mb": TARGET_RSS_MB,
            "rss_ok": peak is not None and peak <= TARGET_RSS_MB,
            "logs_mb": round(logs_mb, 2), "run_log_mb": round(run_log.stat().st_size / 1e6, 2),
            "session_log_mb": round(session_log.stat().st_size / 1e6, 2),
            "target_logs_mb": TARGET_LOGS_MB, "logs_ok": logs_mb <= TARGET_LOGS_MB,
            "procedure_status": ended.get("status"), "bench_s": _round(ended.get("duration_s")),
            "procedure_real_s": round(real_s, 1)}


def _round(value: float | None) -> float | None:
    return None if value is None else round(value, 3)


def measure(repeats: int, run_s: float, procedure: bool = True) -> dict:
    root = Path(tempfile.mkdtemp(prefix="fbb-", dir="/tmp"))
    engine, sock = _start_engine(root)
    try:
        starts = [cold_start(sock, root) for _ in range(repeats)]
        baseline = run_p99(sock, run_s)
        tui, _ = _spawn_tui(sock, root, "monitoring", hold=True)
        try:
            _read_marks(tui, "PAGE")
            _read_marks(tui, "TELEMETRY")
            with_tui = run_p99(sock, run_s)
        finally:
            _close_tui(tui)
    finally:
        _stop(engine)
    memory = procedure_memory() if procedure else {}
    frame = statistics.median(s[0] for s in starts)
    first = statistics.median(s[1] for s in starts)
    return {**memory,
        "cold_start_s": round(frame, 3),
        "first_telemetry_s": round(first, 3),
        "cold_start_runs_s": [round(s[0], 3) for s in starts],
        "target_start_s": TARGET_START_S,
        "start_ok": frame <= TARGET_START_S,
        "lateness_p99_ms": _round(with_tui.get("lateness_p99_ms")),
        "baseline_p99_ms": _round(baseline.get("lateness_p99_ms")),
        "overruns": with_tui.get("overruns"),
        "cycles": with_tui.get("cycles"),
        "target_p99_ms": TARGET_P99_MS,
        "p99_ok": (with_tui.get("lateness_p99_ms") or 1e9) <= TARGET_P99_MS,
        "run_s": run_s,
        "repeats": repeats,
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_avg_1min": round(os.getloadavg()[0], 2),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--repeats", type=int, default=5, help="cold starts to take the median of")
    p.add_argument("--run-s", type=float, default=20.0, help="length of each timed run [s]")
    p.add_argument("--no-procedure", action="store_true",
                   help="skip (c), the TUI's memory over a 54-catch test")
    p.add_argument("--tui-child", metavar="SOCKET", help=argparse.SUPPRESS)
    p.add_argument("--page", default="", help=argparse.SUPPRESS)
    p.add_argument("--hold", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.tui_child:
        return tui_child(args.tui_child, args.page, args.hold)
    result = measure(max(1, args.repeats), args.run_s, not args.no_procedure)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"cold start to first frame   {result['cold_start_s']:.3f} s (median of "
              f"{args.repeats}; target <= {TARGET_START_S} s: "
              f"{'ok' if result['start_ok'] else 'MISSED'})")
        print(f"  to first telemetry drawn  {result['first_telemetry_s']:.3f} s")
        print(f"engine lateness p99, Monitoring open  {result['lateness_p99_ms']} ms "
              f"(target <= {TARGET_P99_MS} ms: {'ok' if result['p99_ok'] else 'MISSED'}); "
              f"without TUI {result['baseline_p99_ms']} ms; overruns {result['overruns']} "
              f"in {result['cycles']} cycles; load avg {result['load_avg_1min']} on "
              f"{result['cpus']} CPUs")
        if "tui_rss_peak_mb" in result:
            print(f"TUI memory over a 54-catch test at --time-scale max  peak "
                  f"{result['tui_rss_peak_mb']} MB (start {result['tui_rss_start_mb']}, end "
                  f"{result['tui_rss_end_mb']}; target <= {TARGET_RSS_MB:g} MB: "
                  f"{'ok' if result['rss_ok'] else 'MISSED'}); run + session logs "
                  f"{result['logs_mb']} MB (target <= {TARGET_LOGS_MB:g} MB: "
                  f"{'ok' if result['logs_ok'] else 'MISSED'}); {result['bench_s']} s of "
                  f"bench in {result['procedure_real_s']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
