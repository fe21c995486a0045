"""A stdout closed by its reader (``fertibench status | head -1``) ends the command
quietly: exit 141 (the shell's 128 + SIGPIPE), nothing on stderr."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from app.cli import BROKEN_PIPE_EXIT

ROOT = Path(__file__).resolve().parents[2]


def _env(tmp_path: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "80",
            "FERTIBENCH_DATA_DIR": str(tmp_path / "data"),
            "FERTIBENCH_RUNTIME_DIR": str(tmp_path / "run")}


def _cli(*argv: str) -> list[str]:
    return [sys.executable, "-m", "app.cli", "--lang", "en", *argv]


def test_status_printing_into_a_pipe_whose_reader_has_gone(tmp_path):
    cfg = tmp_path / "bench.toml"
    cfg.write_text('[bench]\nname = "pipe-bench"\n', encoding="utf-8")
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the first write
    try:
        done = subprocess.run(_cli("status", "--config", str(cfg)), stdout=write_end,
                              stderr=subprocess.PIPE, env=_env(tmp_path), timeout=60)
    finally:
        os.close(write_end)
    assert (done.returncode, done.stderr.decode()) == (BROKEN_PIPE_EXIT, "")


def test_a_reader_that_closes_after_the_first_line(tmp_path):
    """``status | head -1``: the first line arrives whole, the rest is dropped quietly."""
    cfg = tmp_path / "bench.toml"
    cfg.write_text('[bench]\nname = "pipe-bench"\n', encoding="utf-8")
    shell = (f"{' '.join(_cli('status', '--config', str(cfg)))} | head -1; "
             "echo \"rc=${PIPESTATUS[0]}\"")
    done = subprocess.run(["bash", "-c", shell], capture_output=True, env=_env(tmp_path),
                          timeout=60, text=True)
    lines = done.stdout.splitlines()
    assert lines[0] == (f"no engine running for bench 'pipe-bench' (socket "
                        f"{tmp_path / 'run' / 'pipe-bench.sock'})")
    assert lines[1] in ("rc=0", f"rc={BROKEN_PIPE_EXIT}") and done.stderr == ""
