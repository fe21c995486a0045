"""The lab shipper: a background thread of the engine process that keeps the lab database
up to date with the bench's store (``app.lab.ship``), outside the control loop.

It connects, migrates the lab schema and registers the bench, then ships the outbox
until it is empty, looks again every ``sync_interval_s``, and on a failure waits 1 s,
2 s, 4 s, ... up to ``retry_max_s`` before the next attempt (an outage of minutes or
days costs one connection attempt per ``retry_max_s``). Nothing it does can stop or
delay the engine: the store's writes never wait on the network, and the only lock the
two share is SQLite's, which the shipper holds for one small deletion per batch.

:meth:`LabShipper.status` is a copy of the last known state (no I/O): the engine's
telemetry and ``status`` reply call it from the control loop.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from app.lab import pg
from app.lab.outbox import Outbox
from app.lab.schema import LabSchemaTooNew
from app.lab.settings import LabSection, url_without_secrets
from app.lab.ship import BenchIdentity, identity, now_iso, prepare, ship_all

__all__ = ["LabShipper", "STATES"]

log = logging.getLogger(__name__)

STATES = ("starting", "synced", "shipping", "unreachable", "refused", "error")
"""``synced``: the outbox is empty; ``shipping``: a backlog is being sent;
``unreachable``: the server cannot be reached (retrying); ``refused``: the lab's schema
is newer than this fertibench (upgrade the bench); ``error``: another lab problem
(authentication, no such database, a bad password file), retried at ``retry_max_s``."""


class LabShipper:
    """Ships the store at ``store_path`` to ``lab`` as bench ``bench_name``.

    ``connect(lab, bench_name)`` opens a lab connection (``app.lab.pg.connect``). The
    thread waits on an event, so :meth:`close` and :meth:`wake` take effect at once."""

    def __init__(self, lab: LabSection, store_path: str | Path, bench_name: str, *,
                 connect: Callable[[LabSection, str], Any] = pg.connect) -> None:
        self.lab = lab
        self.bench_name = bench_name
        self._connect = connect
        self._outbox = Outbox(store_path)
        self._bench: BenchIdentity = identity(self._outbox, bench_name)
        self._conn: Any = None
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._lock = threading.Lock()
        self._status: dict[str, Any] = {"configured": True, "state": "starting",
                                        "lab": url_without_secrets(lab.database_url),
                                        "bench_id": self._bench.bench_id,
                                        **self._outbox.state().as_dict()}
        self._thread: threading.Thread | None = None
        self._name = url_without_secrets(lab.database_url)
        self.cycles = 0

    # -- the thread --------------------------------------------------------------------

    def start(self) -> LabShipper:
        self._thread = threading.Thread(target=self._run, name="lab-shipper", daemon=True)
        self._thread.start()
        return self

    def wake(self) -> None:
        """Look at the outbox now rather than at the next interval."""
        self._wake.set()

    def close(self, timeout_s: float = 10.0) -> None:
        """Stop the thread (an attempt in flight ends at its connect or statement
        timeout), ship what is queued if the lab is connected (a run's last records
        when the engine stops), and close the connections. Idempotent."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                # stuck in a connection attempt or a statement: leave its connections to
                # it (a daemon thread; it ends with the process) rather than share them
                log.warning("lab shipper: still busy after %.0f s at close", timeout_s)
                return
            self._thread = None
        if self._conn is not None:  # connected: what the last moments queued goes too
            try:
                self.sync_once()
            except Exception as exc:  # noqa: BLE001 - it stays queued for the next start
                log.warning("lab shipper: last sync at close failed: %s", exc)
        self._drop_connection()
        try:
            self._outbox.close()
        except Exception:  # noqa: BLE001 - closing twice
            pass

    def _run(self) -> None:
        backoff_s = 1.0
        while not self._stop.is_set():
            wait_s = self.lab.sync_interval_s
            try:
                self.sync_once()
                backoff_s = 1.0
            except LabSchemaTooNew as exc:
                self._failed("refused", exc)
                wait_s = self.lab.retry_max_s
            except pg.LabUnavailable as exc:
                self._failed("unreachable", exc)
                wait_s, backoff_s = backoff_s, min(backoff_s * 2.0, self.lab.retry_max_s)
            except Exception as exc:  # noqa: BLE001 - a lab problem never ends the thread
                if not isinstance(exc, pg.LabError):
                    log.exception("lab shipper: unexpected error")
                self._failed("error", exc)
                wait_s = self.lab.retry_max_s
            self.cycles += 1
            self._pause(wait_s)

    def _pause(self, wait_s: float) -> None:
        """Wait ``wait_s`` (or until woken); while the lab fails, the backlog shown is
        refreshed every ``sync_interval_s`` meanwhile (it grows while the lab is down) and
        the next attempt's time is shown."""
        failing = self._status["state"] in ("unreachable", "refused", "error")
        end = time.monotonic() + wait_s
        if failing:
            self._set(next_attempt_at=(datetime.now(UTC) + timedelta(seconds=wait_s)
                                       ).isoformat(timespec="milliseconds"))
        while not self._stop.is_set():
            remaining = end - time.monotonic()
            if remaining <= 0 or self._wake.wait(min(remaining, self.lab.sync_interval_s)):
                break
            if failing:
                try:
                    self._set(**self._outbox.state().as_dict())
                except Exception:  # noqa: BLE001 - the store busy: the next refresh
                    pass
        self._wake.clear()

    def sync_once(self) -> int:
        """Connect if needed and ship until the outbox is empty; returns the entries
        acknowledged. Raises the lab's errors (the connection is dropped on them)."""
        try:
            if self._conn is None:
                self._set(state="starting" if self._status["state"] == "starting"
                          else self._status["state"])
                conn = pg.call(self.lab, lambda: self._connect(self.lab, self.bench_name))
                try:
                    prepare(conn, self.lab, self._bench)
                except BaseException:
                    conn.close()
                    raise
                self._conn = conn
            state = self._outbox.state()
            if state.backlog:
                self._set(state="shipping", **state.as_dict())
            report = ship_all(self._conn, self.lab, self._bench, self._outbox,
                              self.lab.batch_size, after_batch=self._progress)
            if report.shipped == 0:  # idle: is the lab still there? (a state that is true)
                conn = self._conn
                pg.call(self.lab, lambda: conn.execute("SELECT 1").fetchone())
        except BaseException:
            self._drop_connection()
            raise
        state = self._outbox.state()
        if state.failing_since is not None:  # the lab answers again: the record says so
            self._outbox.done([], now_iso(), self._name)
            state = self._outbox.state()
        self._set(state="synced" if state.backlog == 0 else "shipping", error=None,
                  next_attempt_at=None, **state.as_dict())
        return report.shipped

    # -- state ---------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """The last known replication state (JSON-ready; no I/O): ``configured``,
        ``state`` (:data:`STATES`), ``lab`` (host/db), ``bench_id``, ``backlog``,
        ``rejected``, ``oldest_queued_at``, ``last_sync_at``, ``last_error``,
        ``failing_since``, ``next_attempt_at`` (while failing), ``shipped_total``."""
        with self._lock:
            return dict(self._status)

    def _progress(self) -> None:
        self._set(state="shipping", **self._outbox.state().as_dict())

    def _set(self, **changes: Any) -> None:
        changes.pop("error", None)
        with self._lock:
            self._status.update(changes)

    def _failed(self, state: str, exc: BaseException) -> None:
        message = exc.args[0] if exc.args else type(exc).__name__
        at = now_iso()
        log.warning("lab shipper: %s", message)
        try:
            self._outbox.failed(str(message), at, self._name)
            snapshot = self._outbox.state().as_dict()
        except Exception:  # noqa: BLE001 - the store busy: keep the last counts
            snapshot = {}
        with self._lock:
            self._status.update(snapshot)
            self._status.update(state=state, last_error=message)

    def _drop_connection(self) -> None:
        conn, self._conn = self._conn, None
        if conn is not None:
            try:
                conn.close()
            except Exception:  # noqa: BLE001 - a dead connection's close
                pass

