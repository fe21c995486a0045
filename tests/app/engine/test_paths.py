import json
import os
import signal
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from app.engine import paths
from app.engine.paths import (
    EngineAlreadyRunning,
    EngineLock,
    data_dir,
    lock_path,
    read_running,
    runtime_dir,
    socket_path,
)

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture
def env_dirs(short_dir, monkeypatch):
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    return short_dir


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


def test_environment_overrides_and_private_directories(env_dirs):
    assert data_dir(create=False) == env_dirs / "data" and not (env_dirs / "data").exists()
    assert data_dir() == env_dirs / "data" and _mode(env_dirs / "data") == 0o700
    assert runtime_dir() == env_dirs / "run" and _mode(env_dirs / "run") == 0o700
    assert socket_path() == env_dirs / "run" / "default.sock"
    assert lock_path("rig-2") == env_dirs / "run" / "rig-2.lock"


@pytest.mark.parametrize("bad", ["", "../x", "a/b", ".hidden", "x" * 33, 5])
def test_bench_names_are_checked(env_dirs, bad):
    with pytest.raises(ValueError, match="bench_name"):
        socket_path(bad)


def test_socket_path_too_long_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(tmp_path / ("d" * 110)))
    with pytest.raises(ValueError, match="longer than 107 bytes"):
        socket_path()


def test_platform_runtime_dir_and_tmp_fallback(monkeypatch, short_dir):
    monkeypatch.delenv("FERTIBENCH_RUNTIME_DIR", raising=False)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(short_dir))
    assert runtime_dir(create=False) == short_dir / "fertibench"
    monkeypatch.delenv("XDG_RUNTIME_DIR")
    assert runtime_dir(create=False) == Path(f"/tmp/fertibench-{os.getuid()}")
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(short_dir / "missing"))
    assert runtime_dir(create=False) == Path(f"/tmp/fertibench-{os.getuid()}")


def test_shared_fallback_directory_must_be_private(short_dir):
    loose = short_dir / "loose"
    loose.mkdir()
    os.chmod(loose, 0o755)
    with pytest.raises(RuntimeError, match="not a private directory"):
        paths._private_dir(loose, must_be_private=True)
    os.chmod(loose, 0o700)
    assert paths._private_dir(loose, must_be_private=True) == loose
    afile = short_dir / "file"
    afile.write_text("")
    with pytest.raises(RuntimeError, match="not a directory"):
        paths._private_dir(afile)


def test_engine_lock_in_process(env_dirs):
    assert read_running() is None
    with EngineLock(started_at="2025-03-01T08:00:00+00:00") as lock:
        assert lock.held
        info = read_running()
        assert info.pid == os.getpid() and info.bench == "default"
        assert info.socket == str(socket_path())
        with pytest.raises(EngineAlreadyRunning) as err:
            EngineLock().acquire()
        message = str(err.value)
        assert f"pid {os.getpid()}" in message and str(socket_path()) in message
        assert "2025-03-01T08:00:00+00:00" in message and err.value.info == info
        assert read_running("other") is None  # benches are independent
        with EngineLock("other"):
            assert read_running("other").bench == "other"
        with pytest.raises(RuntimeError, match="already held"):
            lock.acquire()
    assert not lock.held and read_running() is None
    assert lock_path().exists()  # never deleted, only emptied
    with EngineLock() as again:  # free again
        assert again.held


def test_stale_lock_file_of_a_dead_engine_is_ignored(env_dirs):
    lock_path().write_text(json.dumps({"pid": 999_999_999, "socket": "/x.sock",
                                       "started_at": "2020-01-01T00:00:00+00:00",
                                       "bench": "default"}))
    assert read_running() is None
    with EngineLock() as lock:
        assert read_running().pid == os.getpid() and lock.held


def test_engine_lock_across_processes(env_dirs):
    script = textwrap.dedent("""
        import time
        from app.engine.paths import EngineLock
        EngineLock().acquire()
        print("locked", flush=True)
        time.sleep(30)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, stdout=subprocess.PIPE,
                            text=True, env=dict(os.environ))
    try:
        assert proc.stdout.readline().strip() == "locked"
        assert read_running().pid == proc.pid
        with pytest.raises(EngineAlreadyRunning, match=f"pid {proc.pid}"):
            EngineLock().acquire()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        assert read_running() is None  # the kernel released the dead engine's lock
        with EngineLock() as lock:
            assert lock.held
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()


def test_runtime_dir_writable_by_others_is_refused_with_what_to_do(env_dirs):
    run = env_dirs / "run"
    run.mkdir()
    os.chmod(run, 0o777)
    with pytest.raises(RuntimeError) as info:
        runtime_dir()
    assert str(info.value) == (
        f"runtime dir {run} is writable by group or others (mode 777): they could replace "
        f"the engine's socket; run 'chmod go-w {run}' or set FERTIBENCH_RUNTIME_DIR to a "
        "private directory")
    with pytest.raises(RuntimeError, match="writable by group or others"):
        socket_path()  # the CLI's first use: status, run, the TUI
    os.chmod(run, 0o755)  # readable by others is fine: only writers can swap the socket
    assert runtime_dir() == run


def test_runtime_dir_of_another_user_is_refused(env_dirs, monkeypatch):
    run = env_dirs / "run"
    run.mkdir(mode=0o700)
    me = os.getuid()
    monkeypatch.setattr(os, "getuid", lambda: me + 1)
    with pytest.raises(RuntimeError, match=rf"runtime dir {run} is owned by user {me}, not "
                                           rf"by you \({me + 1}\)"):
        runtime_dir()


def test_runtime_dir_we_create_is_private_despite_the_umask(env_dirs):
    old = os.umask(0)
    try:
        assert runtime_dir() == env_dirs / "run"
    finally:
        os.umask(old)
    assert _mode(env_dirs / "run") == 0o700
