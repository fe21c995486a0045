"""Shared fixtures of the app tests."""

from __future__ import annotations

import shutil
import tempfile

import pytest

from app.engine.launcher import stop_engine


@pytest.fixture
def env(tmp_path, monkeypatch):
    """A bench of its own for a CLI test: data in ``tmp_path/data``, the runtime
    directory short (a Unix socket path is limited to 107 bytes); the engine a command
    left running is stopped afterwards."""
    run = tempfile.mkdtemp(prefix="fb-", dir="/tmp")
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", run)
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(tmp_path / "data"))
    (tmp_path / "data").mkdir()
    yield tmp_path
    stop_engine("default")
    shutil.rmtree(run, ignore_errors=True)
