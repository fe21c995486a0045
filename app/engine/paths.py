"""Where the engine keeps its files, and the one-engine-per-bench lock.

* Data directory (database, run logs): ``$FERTIBENCH_DATA_DIR`` if set, else
  ``platformdirs.user_data_dir("fertibench")`` (``~/.local/share/fertibench`` on Linux).
* Runtime directory (socket, lock file): ``$FERTIBENCH_RUNTIME_DIR`` if set, else
  ``platformdirs.user_runtime_dir("fertibench")`` (``$XDG_RUNTIME_DIR/fertibench``) when
  that base exists and is writable, else ``/tmp/fertibench-<uid>``. The ``/tmp`` fallback
  is shared ground, so it must be ours and private (0700) or we refuse to use it.

Both are created mode 0700 on first use. An existing runtime directory (wherever it comes
from) must be owned by us and not writable by group or others, or we refuse it: whoever
can write there can replace the engine's socket and lock file. ``EngineLock`` is an ``fcntl.flock`` on
``<runtime>/<bench>.lock``: the kernel drops it when the holder dies, so a lock file left
by a killed engine never blocks a new one. The file holds JSON ``{pid, socket,
started_at, bench}`` for the "already running" message and for ``read_running``. The file
is never deleted (deleting a flock file lets two processes lock different inodes); it is
emptied on release.
"""

from __future__ import annotations

import fcntl
import json
import os
import stat
import sys
import time
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path

import platformdirs

from app.engine._checks import identifier
from app.engine.ipc_protocol import MAX_SOCKET_PATH_BYTES
from control.text import Msg

__all__ = [
    "DATA_DIR_ENV",
    "RUNTIME_DIR_ENV",
    "EngineAlreadyRunning",
    "EngineLock",
    "LockInfo",
    "data_dir",
    "lock_path",
    "read_running",
    "runtime_dir",
    "socket_path",
]

APP_NAME = "fertibench"
DATA_DIR_ENV = "FERTIBENCH_DATA_DIR"
RUNTIME_DIR_ENV = "FERTIBENCH_RUNTIME_DIR"


def _private_dir(path: Path, *, must_be_private: bool = False) -> Path:
    """Create ``path`` with mode 0700 if missing; with ``must_be_private``, an existing one
    must be a directory owned by us and closed to group and others."""
    if not path.exists():
        path.mkdir(parents=True, mode=0o700, exist_ok=True)
        os.chmod(path, 0o700)  # mkdir's mode is filtered by the umask
    st = os.lstat(path)
    if not stat.S_ISDIR(st.st_mode):
        raise RuntimeError(Msg("{path} exists and is not a directory", path=path))
    if must_be_private and (st.st_uid != os.getuid() or st.st_mode & 0o077):
        raise RuntimeError(Msg("{path} is not a private directory of user {uid} (owner "
                               "{st_uid}, mode {mode:o}); remove it or set {RUNTIME_DIR_ENV}",
                               path=path, uid=os.getuid(), st_uid=st.st_uid,
                               mode=stat.S_IMODE(st.st_mode), RUNTIME_DIR_ENV=RUNTIME_DIR_ENV))
    return path


def data_dir(create: bool = True) -> Path:
    """Directory for the database and run logs (created 0700 unless ``create=False``)."""
    override = os.environ.get(DATA_DIR_ENV)
    path = Path(override) if override else Path(platformdirs.user_data_dir(APP_NAME,
                                                                           appauthor=False))
    return _private_dir(path) if create else path


def _platform_runtime_dir() -> Path | None:
    # On Linux platformdirs falls back to /tmp/runtime-<uid> with a warning when
    # XDG_RUNTIME_DIR is unset; we prefer our own, checked fallback instead.
    if sys.platform.startswith("linux") and not os.environ.get("XDG_RUNTIME_DIR"):
        return None
    path = Path(platformdirs.user_runtime_dir(APP_NAME, appauthor=False))
    base = path.parent
    if base.is_dir() and os.access(base, os.W_OK | os.X_OK):
        return path
    return None


def _runtime_private(path: Path) -> Path:
    """``path`` (an existing directory) if only we can write to it; else RuntimeError
    naming it and what to do (module docstring)."""
    st = os.stat(path)
    if st.st_uid != os.getuid():
        raise RuntimeError(Msg("runtime dir {path} is owned by user {st_uid}, not by you "
                               "({uid}): its owner could replace the engine's socket; set "
                               "{RUNTIME_DIR_ENV} to a directory of your own",
                               path=path, st_uid=st.st_uid, uid=os.getuid(),
                               RUNTIME_DIR_ENV=RUNTIME_DIR_ENV))
    if st.st_mode & 0o022:
        raise RuntimeError(Msg("runtime dir {path} is writable by group or others (mode "
                               "{mode:o}): they could replace the engine's socket; run 'chmod "
                               "go-w {path}' or set {RUNTIME_DIR_ENV} to a private directory",
                               path=path, mode=stat.S_IMODE(st.st_mode),
                               RUNTIME_DIR_ENV=RUNTIME_DIR_ENV))
    return path


def runtime_dir(create: bool = True) -> Path:
    """Directory for the socket and the lock file (created 0700 unless ``create=False``;
    an existing one must be ours and closed to writes by others)."""
    override = os.environ.get(RUNTIME_DIR_ENV)
    if override:
        path = Path(override)
        return _runtime_private(_private_dir(path)) if create else path
    platform_path = _platform_runtime_dir()
    if platform_path is not None:
        return _runtime_private(_private_dir(platform_path)) if create else platform_path
    path = Path("/tmp") / f"{APP_NAME}-{os.getuid()}"
    return _private_dir(path, must_be_private=True) if create else path


def _bench(bench_name: str) -> str:
    return identifier("bench_name", bench_name, max_len=32)


def socket_path(bench_name: str = "default") -> Path:
    """The engine socket of bench ``bench_name`` (letters, digits, '_', '.', '-')."""
    path = runtime_dir() / f"{_bench(bench_name)}.sock"
    if len(os.fsencode(path)) > MAX_SOCKET_PATH_BYTES:
        raise ValueError(Msg("socket path {path} is longer than {MAX_SOCKET_PATH_BYTES} bytes; "
                             "set {RUNTIME_DIR_ENV} to a shorter directory",
                             path=path, MAX_SOCKET_PATH_BYTES=MAX_SOCKET_PATH_BYTES,
                             RUNTIME_DIR_ENV=RUNTIME_DIR_ENV))
    return path


def lock_path(bench_name: str = "default") -> Path:
    """The lock file of bench ``bench_name``."""
    return runtime_dir() / f"{_bench(bench_name)}.lock"


@dataclass(frozen=True, slots=True)
class LockInfo:
    """Who holds a bench: process id, socket path, start time (ISO UTC), bench name."""

    pid: int
    socket: str
    started_at: str
    bench: str

    def describe(self) -> Msg:
        """One line naming the running engine."""
        return Msg("engine for bench {bench!r} is running: pid {pid}, socket {socket}, "
                   "started {started_at}", bench=self.bench, pid=self.pid, socket=self.socket,
                   started_at=self.started_at)


class EngineAlreadyRunning(RuntimeError):
    """Another live engine holds the bench's lock; ``info`` describes it (may be None)."""

    def __init__(self, bench: str, info: LockInfo | None) -> None:
        self.info = info
        super().__init__(info.describe() if info else
                         Msg("engine for bench {bench!r} is running (lock held; details "
                             "unreadable)", bench=bench))


def _read_info(fd: int) -> LockInfo | None:
    try:
        raw = os.pread(fd, 65536, 0)
        data = json.loads(raw.decode("utf-8"))
        return LockInfo(int(data["pid"]), str(data["socket"]), str(data["started_at"]),
                        str(data["bench"]))
    except (ValueError, KeyError, TypeError, OSError):
        return None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    return True


class EngineLock:
    """Exclusive per-bench engine lock; ``acquire()``/``release()`` or ``with``.

    ``socket``: the socket path to advertise (default ``socket_path(bench_name)``);
    ``started_at``: ISO UTC start time to advertise (default now).
    """

    def __init__(self, bench_name: str = "default", *, socket: str | os.PathLike | None = None,
                 started_at: str | None = None) -> None:
        self.bench = _bench(bench_name)
        self.path = lock_path(self.bench)
        self.socket = os.fspath(socket) if socket is not None else os.fspath(
            socket_path(self.bench))
        self.started_at = started_at
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """True while this object holds the lock."""
        return self._fd is not None

    def acquire(self) -> LockInfo:
        """Take the lock and write our info; ``EngineAlreadyRunning`` if another holds it."""
        if self._fd is not None:
            raise RuntimeError(Msg("EngineLock for bench {bench!r} is already held",
                                   bench=self.bench))
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
        try:
            for attempt in range(3):
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    info = _read_info(fd)
                    # read_running's brief shared-lock probe also blocks us; only a
                    # lock that stays held means a running engine.
                    if attempt == 2 or (info is not None and _pid_alive(info.pid)):
                        raise EngineAlreadyRunning(self.bench, info) from None
                    time.sleep(0.01)
        except BaseException:
            os.close(fd)
            raise
        started = self.started_at or datetime.now(UTC).isoformat(timespec="seconds")
        info = LockInfo(os.getpid(), self.socket, started, self.bench)
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(asdict(info)).encode("utf-8"), 0)
        os.fsync(fd)
        self._fd = fd
        return info

    def release(self) -> None:
        """Empty the lock file and unlock (idempotent)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            os.ftruncate(fd, 0)
        finally:
            os.close(fd)  # closing the descriptor drops the flock

    def __enter__(self) -> EngineLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def read_running(bench_name: str = "default") -> LockInfo | None:
    """Info of the live engine holding bench ``bench_name``, or ``None`` if none does
    (no lock file, lock not held, or the recorded pid is dead)."""
    path = lock_path(bench_name)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except FileNotFoundError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            info = _read_info(fd)
            return info if info is not None and _pid_alive(info.pid) else None
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None  # nobody holds it: whatever the file says is stale
    finally:
        os.close(fd)
