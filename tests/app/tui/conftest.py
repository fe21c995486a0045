"""Fixtures of the TUI tests: a fake link (frozen telemetry) and a real engine on the
simulated bench (``fertibench engine``, i.e. ``EngineService``, as a child process) with
its runtime and data directories in a fresh short temporary directory."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from app.config import Config, loads
from app.engine.launcher import wait_for_socket
from app.engine.paths import socket_path
from tests.app.tui.fakes import FakeLink

ROOT = Path(__file__).resolve().parents[3]

#: Time scale of the live engine: the stepped clock (cycles as fast as the engine computes
#: them, deterministic, like the engine's own tests); a loaded machine makes a real-time
#: or scaled clock late and trips the simulated PLC's heartbeat watchdog at random.
LIVE_TIME_SCALE = "max"


@pytest.fixture
def fake_link() -> FakeLink:
    return FakeLink()


@pytest.fixture
def short_dir(monkeypatch) -> Iterator[Path]:
    """Runtime/data directories with a short path (Unix sockets take <= 107 bytes)."""
    path = Path(tempfile.mkdtemp(prefix="fbt-", dir="/tmp"))
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(path / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(path / "data"))
    yield path
    shutil.rmtree(path, ignore_errors=True)


class EngineProcess:
    """``fertibench engine`` (``EngineService.run_foreground``) as a child process on the
    simulated bench, in the test's runtime/data directories; ``socket_path`` like
    ``EngineService``. Stopped with SIGTERM (safe state, records closed)."""

    def __init__(self, root: Path, config_text: str | None, time_scale: float | str) -> None:
        args = [sys.executable, "-m", "app.cli", "engine", "--time-scale", str(time_scale)]
        cfg = loads(config_text) if config_text else Config()
        if config_text:
            path = root / "bench.toml"
            path.write_text(config_text)
            args += ["--config", str(path)]
        self.log_path = root / "engine-stdout.log"
        with open(self.log_path, "ab") as out:
            self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=out,
                                         stderr=subprocess.STDOUT, cwd=ROOT)
        self.socket_path = socket_path(cfg.bench.name)
        try:
            wait_for_socket(self.socket_path, 60.0, self.proc)
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture
def start_engine(short_dir, monkeypatch) -> Iterator[Callable[..., EngineProcess]]:
    """``start_engine(config_text=None, time_scale=LIVE_TIME_SCALE)`` -> a running engine
    process; every engine started is stopped at the end of the test.

    The engine runs in its own process, as deployed, not as ``EngineService.
    start_background`` in the test process: there, Textual's rendering holds the GIL
    long enough (100s of ms) to trip the simulated PLC's 500 ms heartbeat watchdog at
    random, and the busy process defeats Pilot's idle detection (1 s per key press).

    Even so the TUI redraws at 10 Hz while a test runs, and Pilot's idle detection
    (process CPU time against wall time) would often wait its 1 s maximum after every
    key; the idle threshold is raised so a key press costs Pilot's minimum slice. The
    tests wait for explicit conditions (``wait_for``) instead.
    """
    from textual import _wait

    monkeypatch.setattr(_wait, "SLEEP_IDLE", 1.0)
    started: list[EngineProcess] = []

    def start(config_text: str | None = None,
              time_scale: float | str = LIVE_TIME_SCALE) -> EngineProcess:
        engine = EngineProcess(short_dir, config_text, time_scale)
        started.append(engine)
        return engine

    yield start
    for engine in started:
        engine.stop()


async def wait_for(pilot, predicate: Callable[[], object], timeout_s: float = 10.0,
                   what: str | Callable[[], str] = "condition") -> None:
    """Pause the pilot until ``predicate()`` holds (AssertionError after ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        await pilot.pause(0.05)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for "
                         f"{what() if callable(what) else what}")


async def screen_is(pilot, app, screen_type: type, timeout_s: float = 10.0,
                    what: str | Callable[[], str] = "screen") -> None:
    """Wait until ``app.screen`` is a mounted ``screen_type``, then let its children
    settle one more round: a busy machine showed that a pushed screen can be current
    before its children are composed (NoMatches on an id just after it appeared)."""
    await wait_for(pilot, lambda: isinstance(app.screen, screen_type) and app.screen.is_mounted,
                   timeout_s=timeout_s, what=what)
    await pilot.pause()


@pytest.fixture(autouse=True)
def no_link_threads_left():
    """Closing the app stops the link: no link or IPC reader thread may outlive a test."""
    yield
    names = ("fertibench-ipc-client", "engine-link")
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        left = [t.name for t in threading.enumerate() if t.name.startswith(names)]
        if not left:
            return
        time.sleep(0.05)
    raise AssertionError(f"threads left running: {left}")
