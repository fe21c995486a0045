"""Find, start (detached) and stop the engine process for a bench.

The TUI and ``fertibench run`` call :func:`ensure_engine`: attach to the engine that
holds the bench's lock, or start ``fertibench engine`` in a new session (detached from
the terminal, so it keeps running, and stops the motor safely, if the SSH session
drops), its output going to ``engine.log`` in the data directory.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from app.config import Config
from app.engine.ipc import EngineUnavailable, IpcClient
from app.engine.paths import data_dir, read_running, socket_path
from control.text import Msg


def engine_command(config_path: str | None, time_scale: str | float | None) -> list[str]:
    cmd = [sys.executable, "-m", "app.cli", "engine"]
    if config_path:
        cmd += ["--config", str(Path(config_path).resolve())]
    if time_scale not in (None, 1, 1.0, "1"):
        cmd += ["--time-scale", str(time_scale)]
    return cmd


def wait_for_socket(path: Path, timeout_s: float, proc: subprocess.Popen | None = None) -> None:
    """Until the engine answers ``status`` on ``path``; raise with the log tail if not."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(Msg("engine exited with code {returncode}: {log_tail}",
                                   returncode=proc.returncode, log_tail=_log_tail()))
        try:
            with IpcClient(path, timeout_s=1.0) as client:
                client.call("status")
                return
        except (EngineUnavailable, OSError):
            time.sleep(0.05)
    raise RuntimeError(Msg("engine did not answer on {path} within {timeout_s:g} s: {log_tail}",
                           path=path, timeout_s=timeout_s, log_tail=_log_tail()))


def _log_tail() -> str:
    log = data_dir() / "engine.log"
    try:
        lines = log.read_text(errors="replace").strip().splitlines()
    except OSError:
        return "(no engine.log)"
    return " | ".join(lines[-3:]) or "(engine.log empty)"


def ensure_engine(cfg: Config, config_path: str | None, time_scale: str | float | None = None,
                  timeout_s: float = 20.0) -> tuple[Path, bool]:
    """Socket of the bench's engine, starting one if none runs; (socket, started)."""
    running = read_running(cfg.bench.name)
    if running is not None:
        return Path(running.socket), False
    path = socket_path(cfg.bench.name)
    log = open(data_dir() / "engine.log", "ab")  # noqa: SIM115 - handed to the child
    try:
        proc = subprocess.Popen(engine_command(config_path, time_scale), stdin=subprocess.DEVNULL,
                                stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                                cwd=os.getcwd(), env={**os.environ, "PYTHONUNBUFFERED": "1"})
    finally:
        log.close()
    wait_for_socket(path, timeout_s, proc)
    return path, True


def stop_engine(bench: str, timeout_s: float = 15.0) -> bool:
    """Ask the bench's engine to shut down (safe state first); False if none runs."""
    running = read_running(bench)
    if running is None:
        return False
    with IpcClient(running.socket, timeout_s=5.0) as client:
        client.call("take_control", force=True)
        client.call("shutdown")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if read_running(bench) is None:
            return True
        time.sleep(0.05)
    raise RuntimeError(Msg("engine pid {pid} did not exit within {timeout_s:g} s",
                           pid=running.pid, timeout_s=timeout_s))
