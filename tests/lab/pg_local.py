"""A real PostgreSQL server for the tests and ``bench/lab.py``: the binaries of the
``pgserver`` wheel (PostgreSQL 16 from PyPI, a test dependency), run with ``initdb`` and
``pg_ctl`` in a directory of ours, listening on a Unix socket only.

We drive ``pg_ctl`` ourselves rather than ``pgserver.get_server`` because the tests stop,
kill and restart the server (``pgserver`` shares one server per data directory between
processes and restarts it on its own). As root (CI containers) the server runs as the
system user ``pgserver`` (PostgreSQL refuses root), made with ``pgserver``'s own helper.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import psutil
import psycopg

with warnings.catch_warnings():  # pgserver asks platformdirs for XDG_RUNTIME_DIR at import
    warnings.simplefilter("ignore")
    from pgserver import _commands as pg_commands
    from pgserver import utils as pg_utils

BIN = Path(pg_commands.POSTGRES_BIN_PATH)
PORT = 5432


class LocalPostgres:
    """A PostgreSQL cluster in a temporary directory (removed by :meth:`destroy`)."""

    def __init__(self) -> None:
        # short: a Unix socket path must stay under ~107 bytes
        self.root = Path(tempfile.mkdtemp(prefix="fbpg-"))
        self.data = self.root / "data"
        self.log = self.root / "server.log"
        self.user: str | None = None
        if os.geteuid() == 0:
            self.user = "pgserver"
            pg_utils.ensure_user_exists(self.user)
            pg_utils.ensure_prefix_permissions(self.root)
            pg_utils.ensure_prefix_permissions(BIN)
            pg_utils.ensure_folder_permissions(BIN, 0o055)
            pg_utils.ensure_folder_permissions(BIN.parent / "lib", 0o044)
            self.root.chmod(0o777)
        self.data.mkdir()
        if self.user is not None:
            shutil.chown(self.data, self.user, self.user)
        self._run("initdb", "-D", str(self.data), "--auth=trust", "--encoding=utf8",
                  "-U", "postgres", "--no-sync")

    def _run(self, exe: str, *args: str, timeout: float = 60.0) -> str:
        result = subprocess.run([str(BIN / exe), *args], capture_output=True, text=True,
                                user=self.user, timeout=timeout, stdin=subprocess.DEVNULL)
        if result.returncode != 0:
            raise RuntimeError(f"{exe} failed ({result.returncode}): {result.stderr.strip()}")
        return result.stdout

    # -- life cycle ------------------------------------------------------------------------

    def start(self) -> LocalPostgres:
        # fsync off: the tests' durability is the bench's SQLite, not this throwaway server
        self._run("pg_ctl", "-D", str(self.data), "-w", "-t", "60", "-l", str(self.log),
                  "-o", f"-h '' -k {self.root} -p {PORT} -c fsync=off "
                        "-c max_connections=50", "start")
        return self

    def stop(self, mode: str = "fast") -> None:
        """``pg_ctl stop -m mode`` (``immediate``: no shutdown checkpoint, crash recovery
        at the next start, as after a power cut)."""
        self._run("pg_ctl", "-D", str(self.data), "-w", "-m", mode, "stop")

    def kill(self) -> None:
        """SIGKILL the postmaster and every backend (a crashed server), then clear the
        pid file a start would otherwise trust."""
        pid = self.pid()
        if pid is None:
            return
        proc = psutil.Process(pid)
        procs = [proc, *proc.children(recursive=True)]
        for p in procs:
            try:
                p.send_signal(signal.SIGKILL)
            except psutil.NoSuchProcess:
                pass
        psutil.wait_procs(procs, timeout=10)

    def pid(self) -> int | None:
        pidfile = self.data / "postmaster.pid"
        try:
            pid = int(pidfile.read_text().split()[0])
        except (OSError, ValueError, IndexError):
            return None
        return pid if psutil.pid_exists(pid) else None

    def running(self) -> bool:
        try:
            with psycopg.connect(self.url("postgres"), connect_timeout=2):
                return True
        except psycopg.OperationalError:
            return False

    def destroy(self) -> None:
        if self.pid() is not None:
            try:
                self.stop("immediate")
            except (RuntimeError, subprocess.TimeoutExpired):
                self.kill()
        shutil.rmtree(self.root, ignore_errors=True)

    # -- databases ---------------------------------------------------------------------------

    def url(self, dbname: str) -> str:
        return f"postgresql://postgres@/{dbname}?host={self.root}&port={PORT}"

    def create_database(self, name: str) -> str:
        """A new empty database ``name`` (dropped first if it exists); its URL."""
        with psycopg.connect(self.url("postgres"), autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)


def wait_for(predicate, timeout_s: float, what: str, poll_s: float = 0.05) -> None:
    """Poll ``predicate`` until it is true; AssertionError naming ``what`` after
    ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(poll_s)
    if not predicate():
        raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


@dataclass(frozen=True)
class Bench:
    """A bench of a test: ``config`` names it and the lab; ``data`` holds its store."""

    name: str
    config: Path
    data: Path

    @property
    def store(self) -> Path:
        return self.data / "fertibench.sqlite"


def make_bench(root: Path, name: str, url: str, extra: str = "") -> Bench:
    """A bench ``name`` under ``root`` replicating to ``url`` (``extra``: more TOML,
    e.g. ``[lab]`` keys after the URL)."""
    data = root / name / "data"
    data.mkdir(parents=True)
    config = root / name / "bench.toml"
    config.write_text(f'[bench]\nname = "{name}"\n\n[lab]\ndatabase_url = "{url}"\n'
                      f"sync_interval_s = 0.2\nretry_max_s = 2.0\n{extra}", encoding="utf-8")
    return Bench(name, config, data)
