"""Shared fixtures for the engine infrastructure tests."""

from __future__ import annotations

import os
import shutil
import tempfile
import threading
import time
from pathlib import Path

import pytest


@pytest.fixture
def short_dir():
    """A fresh directory with a short path: Unix socket paths are limited to 107 bytes and
    pytest's tmp_path can be longer than that."""
    path = Path(tempfile.mkdtemp(prefix="fb-", dir="/tmp"))
    yield path
    shutil.rmtree(path, ignore_errors=True)


def _fds() -> set[str]:
    return set(os.listdir("/proc/self/fd")) if os.path.isdir("/proc/self/fd") else set()


@pytest.fixture(autouse=True)
def no_leaked_threads_or_descriptors():
    """Every engine test must leave no thread running and no descriptor open."""
    threads0, fds0 = set(threading.enumerate()), _fds()
    yield
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        extra = set(threading.enumerate()) - threads0
        if not extra and _fds() <= fds0:
            break
        time.sleep(0.01)
    assert not extra, f"threads left running: {sorted(t.name for t in extra)}"
    leaked = _fds() - fds0
    assert not leaked, "descriptors left open: " + ", ".join(
        f"{fd} -> {_target(fd)}" for fd in sorted(leaked))


def _target(fd: str) -> str:
    try:
        return os.readlink(f"/proc/self/fd/{fd}")
    except OSError:
        return "?"
