"""The control loop: fixed-rate cycles of read -> compute -> write -> record -> publish.

One :class:`Engine` owns the rig, the modes, the safety logic and the records. It runs
on one thread (:meth:`run`); commands from clients arrive on other threads and are
queued with :meth:`submit`, executed at the start of the next cycle, so the rig is only
ever touched by the loop thread.

Modes: ``stop`` (outputs safe), ``manual`` (kg/h preset or free rate, a direct voltage
for calibration; liquid: a flow or a direct frequency), ``auto`` (kg/ha following the
ground speed), ``procedure`` (a bench procedure drives the targets). Leaving ``stop``
starts a new run (its own CSV and store record); returning to ``stop`` ends it.

Safety (each decision is recorded):

* comms watchdog: after ``alarms.comms_fail_cycles`` consecutive cycles with a device
  error (the heartbeat is the first exchange of each cycle; a failed exchange ends the
  cycle: more would only add their timeouts; the PLC ladder's own heartbeat watchdog
  zeroes the DA after ``devices.plc.watchdog_ms``, 250 ms by default) the engine
  raises COMMS_LOST, goes to ``stop`` and commands the safe state on
  every cycle until a write succeeds; it keeps cycling (the drivers reconnect) and
  refuses to drive again until the operator acknowledges;
* stall: voltage above the stop threshold but no shaft edge for
  ``max(stall_timeout_s, 3 expected edge periods)`` -> STALL, stop;
* the PLC's own heartbeat watchdog tripped -> DEVICE_ERROR, stop (re-arms it);
* warnings: wheel sensors disagreeing, off-rate beyond ``off_rate_pct`` for
  ``off_rate_time_s``, an auto target held at a calibration limit.

Size: longer than the house's ~400 lines on purpose -- the cycle, the modes, the trips
and a run's start and end share the loop thread's state, and splitting them would
pass that state around; what does not need it lives apart (safety, snapshots,
procedure_ctx, records, pacing, scheduler, commissioning).
"""

from __future__ import annotations

import logging
import queue
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

from app.config import Config
from app.engine import commissioning, pacing, procedures, snapshots
from app.engine.alarms import AlarmManager, message_for
from app.engine.clock import Clock, SteppedClock
from app.engine.ipc_schema import DeviceState, LatenessMs, Mode
from app.engine.procedure_ctx import EngineProcedureContext
from app.engine.realtime import GcPacer, acquire_realtime
from app.engine.records import RunBook
from app.engine.rig_liquid import LiquidRig
from app.engine.rigs import CommandRefused, GranularRig, GranularTarget, ReadingRejected
from app.engine.safety import check_granular_safety, sensor_sanity, supervise_simulator
from app.engine.scheduler import Scheduler
from control.text import Msg, text_of
from devices.errors import DeviceError
from devices.factory import DeviceSet
from devices.fx3u import ProgramMismatch

log = logging.getLogger(__name__)

TELEMETRY_PERIOD_S = 0.1  # of real time: ~10 Hz whatever the time scale


class Engine:
    """See the module docstring. ``publish(kind, name, data)`` reaches the clients."""

    def __init__(self, cfg: Config, *, clock: Clock, devices: DeviceSet,
                 rig: GranularRig | LiquidRig, runbook: RunBook,
                 publish: Callable[[str, str, dict[str, Any]], None]) -> None:
        self.cfg = cfg
        self.clock = clock
        self.devices = devices
        self.rig = rig
        self.runbook = runbook
        self.publish = publish
        self.scheduler = Scheduler(clock, cfg.controller.sample_time_s)
        self.alarms = AlarmManager(runbook.store, lambda: runbook.current_run_id,
                                   lambda name, data: publish("event", name, data))
        self.mode: Mode = "stop"
        self.driving = False
        self.procedure: Any = None
        self._commands: queue.Queue[tuple[Callable[[], Any], Future]] = queue.Queue()
        self._stop_requested = False
        self.fail_cycles = 0
        self.comms_ok = True
        self.last_error: Msg | None = None
        self._telemetry_due = 0.0
        self._lateness: LatenessMs = {"p50": None, "p99": None, "max": None}
        self._lateness_due = 0.0
        self._drive_since_s = 0.0
        self._target_since_s = 0.0
        self._off_rate_since: float | None = None
        self._rejected_cycles = 0
        self._sim_failure_seen = False
        self._off_since: float | None = None  # Hall health: motor off since
        self._off_pulses0 = 0
        self._disagree_since: float | None = None
        self._motor_on_since: float | None = None
        self._last_target_flow = 0.0
        self.cycle_index = -1
        self.now_s = clock.now_s()
        self._in_cycle = False
        self._ending: str | None = None
        self._ended_by: Msg | None = None  # why the run ended, for its summary
        self.deadline_s: float | None = None  # engine time the run ends by itself
        self.lease_client: int | None = None  # the run stops when this client is gone
        self.scheduling = Msg("normal (embedded engine)")  # what run() was granted
        #: Why the PLC is not driven: it runs another program version (None: it is ours).
        self.program_refusal: Msg | None = None
        #: The lab replication's state (app.lab.shipper.LabShipper.status: a copy, no
        #: I/O), or None without a lab; the service sets it when [lab] is configured.
        self.lab_status: Callable[[], dict[str, Any]] | None = None
        self.commissioning = commissioning.current(runbook.store, cfg)
        self.procedure_context = EngineProcedureContext(self)

    # commands from other threads ----------------------------------------------------
    def submit(self, fn: Callable[[], Any], timeout_s: float = 10.0) -> Any:
        """Run ``fn`` on the loop thread at the next cycle; return its result or raise."""
        fut: Future = Future()
        self._commands.put((fn, fut))
        return fut.result(timeout=timeout_s)

    def request_stop(self) -> None:
        """Ask the loop to end after the current cycle (signal handlers, shutdown)."""
        self._stop_requested = True

    def run_commands(self) -> None:
        while True:
            try:
                fn, fut = self._commands.get_nowait()
            except queue.Empty:
                return
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                fut.set_result(fn())
            except BaseException as exc:  # the caller gets it; the loop goes on
                fut.set_exception(exc)

    # modes ------------------------------------------------------------------------
    def enter_mode(self, mode: Mode, *, kind: str | None = None,
                   meta: dict[str, Any] | None = None,
                   resume_run_id: str | None = None,
                   people: dict[str, str] | None = None) -> str | None:
        """Switch mode on the loop thread; leaving stop starts a run. Returns the run id."""
        if mode != "stop" and self.alarms.latched:
            codes = ", ".join(sorted({a.code for a in self.alarms.latched}))
            raise CommandRefused(Msg("mode: refused until the alarm(s) {codes} are acknowledged",
                                     codes=codes))
        sim = self.devices.sim
        if mode != "stop" and sim is not None and sim.failure is not None:
            raise CommandRefused(Msg("mode: the simulated bench is down ({failure}); restart "
                                     "the engine",
                                     failure=sim.failure))
        if mode != "stop" and not self.comms_ok:
            raise CommandRefused(Msg("mode: devices not reachable ({last_error})",
                                     last_error=self.last_error))
        if mode != "stop" and self.program_refusal is not None:
            raise CommandRefused(Msg("mode: {program_refusal}",
                                     program_refusal=self.program_refusal))
        if mode != "stop":
            try:
                commissioning.check_gate(self.commissioning, kind or mode)
            except ValueError as exc:
                raise CommandRefused(text_of(exc)) from None
        if mode == "stop":
            self._to_stop("completed")
            return None
        if self.mode == "stop":
            self._end_run()  # a run stopped earlier in this cycle is closed first
            self.deadline_s = self.lease_client = None
            self.rig.reset()
            self.runbook.start_run(kind or mode, self.now_s, meta or {},
                                   resume_run_id=resume_run_id, **(people or {}))
            self._drive_since_s = self.now_s
        self.mode = mode
        self.driving = True
        self._target_since_s = self.now_s
        self._off_rate_since = None
        self.publish("event", "mode_changed", {"mode": mode, "run_id": self.runbook.run_id})
        return self.runbook.run_id

    def note_new_target(self) -> None:
        """A command changed the target (a rate bump): the off-rate check waits for the
        loop to get there again, as after a start."""
        self._target_since_s = self.now_s

    def limit_run(self, *, duration_s: float | None = None,
                  lease_client: int | None = None) -> None:
        """The current run ends in the engine after ``duration_s`` [s of bench time], and
        (``lease_client``) when that IPC client disconnects -- whatever happens to the
        client that started it. Replaces earlier limits of the run."""
        if self.mode == "stop":
            raise CommandRefused(Msg("mode: no run to limit"))
        self.deadline_s = None if duration_s is None else self.now_s + duration_s
        self.lease_client = lease_client

    def client_gone(self, client_id: int) -> None:
        """An IPC client disconnected (loop thread): end the run it leased."""
        if self.lease_client is not None and self.lease_client == client_id \
                and self.mode != "stop":
            log.warning("client %d holding the run's lease is gone: stopping", client_id)
            self._ended_by = Msg("client {client_id} disconnected (--stop-on-disconnect)",
                                 client_id=client_id)
            self._to_stop("aborted")

    def _check_deadline(self) -> None:
        if self.deadline_s is not None and self.mode != "stop" \
                and self.now_s >= self.deadline_s - 1e-9:
            self._ended_by = Msg("duration reached")
            self._to_stop("completed")

    def trip(self, code: str, message: Msg) -> None:
        """Stop because of ``code``: the run ends ``failed``, a stop-class alarm (its own
        row, acknowledged before the next start) is told, and only then is the safe
        state commanded -- over a dead link that write waits for its timeouts, and
        whoever sees the alarm must not wait for them (nor see the engine driving)."""
        self._to_stop("failed", device_io=False)
        self.alarms.raise_alarm(code, message, self.now_s, severity="stop", repeat=True)
        try:
            self.rig.safe()
        except DeviceError as exc:
            self.last_error = message_for(exc)

    def _to_stop(self, status: str, *, device_io: bool = True) -> None:
        """Leave the driving modes; ``device_io=False``: the caller commands the safe
        state itself right after (the link is down: tell the clients first)."""
        was = self.mode
        self.deadline_s = self.lease_client = None
        self.mode, self.driving = "stop", False
        if self.procedure is not None:
            proc, self.procedure = self.procedure, None
            # The reason an active procedure ends with: a STOP ends the run "completed",
            # which is no reason to show ("identify aborted: completed").
            reason = (Msg("stopped by STOP") if status == "completed"
                      else Msg("stopped ({status})", status=status))
            try:
                proc.shutdown(self.procedure_context, reason)
                status = proc.run_status
            except Exception:  # noqa: BLE001 - stopping must go on
                log.exception("procedure shutdown failed")
            self.procedure_context.remember(proc, status)
            if proc.name == "commission":
                self.refresh_commissioning()
        if device_io:
            try:
                self.rig.safe()
            except DeviceError as exc:
                self.last_error = message_for(exc)
        if was != "stop":
            self._ending = status
            self.publish("event", "mode_changed", {"mode": "stop", "run_id": None})
            if not self._in_cycle:
                self._end_run()

    def _end_run(self) -> None:
        """Close the run after the cycle that stopped it was recorded into it."""
        if self._ending is not None:
            run_id = self.runbook.run_id
            summary = self.runbook.end_run(self._ending, self.now_s)
            if run_id is not None:
                self.alarms.close_run(run_id)
            if self._ended_by:
                summary["ended_by"] = self._ended_by
            self._ending = self._ended_by = None
            self.publish("event", "run_ended", summary)

    def commissioning_run(self) -> str | None:
        """The run id of the commissioning running now (None: none)."""
        proc = self.procedure
        return getattr(proc, "run_id", None) if getattr(proc, "name", "") == "commission" \
            else None

    def refresh_commissioning(self) -> None:
        """Re-read the commissioning state (a commission run ended, an override)."""
        self.commissioning = commissioning.current(self.runbook.store, self.cfg)
        self.publish("event", "commissioning_changed", self.commissioning.to_dict())

    def _verify_program(self) -> bool:
        """Check the PLC's program version once per connection; False (nothing more is
        written to it: its registers are another program's) while it is not ours."""
        try:
            self.rig.verify_program()
        except ProgramMismatch as exc:
            if self.program_refusal is None:
                self.program_refusal = message_for(exc)
                log.error("%s", exc)
                self._to_stop("failed", device_io=False)
                self.alarms.raise_alarm("DEVICE_ERROR", message_for(exc), self.now_s,
                                        severity="stop", repeat=True)
            return False
        self.program_refusal = None
        return True

    # procedures -------------------------------------------------------------------
    def start_procedure(self, name: str | None, options: dict[str, Any] | None,
                        resume_run_id: str | None = None, *, operator: str | None = None,
                        material: str | None = None) -> str:
        """Start (or resume) a bench procedure on the loop thread; returns its run id.
        ``name`` is ignored with ``resume_run_id`` (the run's own kind is resumed).
        ``operator``/``material`` (``None``: the config's) are recorded with the run; a
        resumed run keeps those it was started with."""
        if self.mode != "stop":
            raise CommandRefused(Msg("mode: stop the current {mode} run first", mode=self.mode))
        if resume_run_id is not None:
            run = self.runbook.store.run(resume_run_id)
            if run.kind not in procedures.PROCEDURES:
                raise CommandRefused(Msg("resume_run_id: run {resume_run_id!r} is a {kind} "
                                         "run, not a procedure",
                                         resume_run_id=resume_run_id, kind=run.kind))
            name, meta = run.kind, {}
        elif name is None:
            raise CommandRefused(Msg("procedure: name a procedure, or give resume_run_id"))
        else:
            meta = procedures.run_meta(name, procedures.options_for(name, options))
        if isinstance(self.rig, GranularRig):  # nothing moves until the procedure says so
            self.rig.set_target(GranularTarget("voltage_v", 0.0))
        else:
            self.rig.set_target("frequency_hz", 0.0)
        people = {k: v for k, v in (("operator", operator), ("material", material))
                  if v is not None}  # a resumed run keeps its own (RunBook.start_run)
        run_id = self.enter_mode("procedure", kind=name, meta=meta,
                                 resume_run_id=resume_run_id, people=people)
        assert run_id is not None, "a mode other than stop runs in a run"
        store = self.runbook.store
        try:
            proc = (procedures.resume(store, run_id) if resume_run_id
                    else procedures.create(name, store, run_id))
            self.procedure = proc
            proc.startup(self.procedure_context)
        except Exception:
            self.procedure = None
            self._to_stop("failed")
            raise
        return run_id

    # the cycle --------------------------------------------------------------------
    def cycle(self) -> None:
        timing = self.scheduler.wait_next()
        self.cycle_index = timing.index
        self.now_s = timing.start_s
        self.run_commands()  # a stop commanded here ends its run at once
        self._check_deadline()
        self._in_cycle = True
        try:
            self._cycle(timing)
        finally:
            self._in_cycle = False
            self._end_run()
        pacing.pace_idle(self)

    @property
    def time_scale(self) -> float | str:
        """Bench time per real time: ``1.0``, the scaled clock's factor, or ``"max"``."""
        return pacing.time_scale(self.clock)

    def held_for_operator(self) -> bool:
        """The bench clock stands still for a person (app.engine.pacing)."""
        return pacing.held_for_operator(self)

    @property
    def commands_waiting(self) -> int:
        return self._commands.qsize()

    def _cycle(self, timing: Any) -> None:
        supervise_simulator(self)
        ok = True
        rejected: Msg | None = None
        try:
            if not self.rig.program_ok and not self._verify_program():
                # A PLC with another program: read its version again next cycle, write
                # nothing (the engine drives only the program it knows).
                self._watchdog(True)
                self.runbook.record(snapshots.cycle_row(self, timing, True, self.program_refusal))
                self.publish_telemetry()
                return
            # Heartbeat first: the PLC's watchdog must see a live loop even in a cycle
            # whose read fails. If even that fails the link is down: the cycle is lost
            # (more exchanges would only add their timeouts).
            self.rig.keepalive()
            self.rig.read(self.now_s)
        except DeviceError as exc:
            ok, self.last_error = False, message_for(exc)
        except ReadingRejected as exc:
            rejected = message_for(exc)
        output = 0.0
        if rejected is not None:
            # Nothing of this read is used: hold the output (and the heartbeat) as it is.
            output = self.rig.held_output()
        elif ok and self.procedure is not None:
            self._step_procedure()
        if ok and self.driving and rejected is None:
            try:
                output = self.rig.compute(timing.dt_s)
            except CommandRefused as exc:
                self.alarms.raise_alarm("DEVICE_ERROR", message_for(exc), self.now_s)
                self._to_stop("failed")
        if ok:  # after a failed read the cycle is lost: a write would only add a timeout
            try:
                self.rig.write(output, self.driving)
            except DeviceError as exc:
                ok, self.last_error = False, message_for(exc)
            except CommandRefused as exc:  # the rig will not drive these devices
                self.trip("DEVICE_ERROR", message_for(exc))
        self._watchdog(ok)
        sensor_sanity(self, rejected)
        if ok and rejected is None:
            self._safety_checks()
        snapshots.record_skipped(self, timing)
        self.runbook.record(snapshots.cycle_row(self, timing, ok, rejected))
        self.publish_telemetry()

    def _step_procedure(self) -> None:
        proc = self.procedure
        try:
            proc.step(self.procedure_context)
        except Exception as exc:  # noqa: BLE001 - a failed procedure must stop the motor
            log.exception("procedure failed")
            self.publish("event", "procedure", {
                "run_id": self.runbook.run_id, "procedure": getattr(proc, "name", None),
                "kind": "state", "state": "failed", "step": "", "progress": 0.0,
                "message": text_of(exc), "data": None})
            self._to_stop("failed")
            return
        if proc.state in ("done", "aborted", "failed"):
            self._to_stop({"done": "completed"}.get(proc.state, proc.state))

    def _watchdog(self, ok: bool) -> None:
        if ok:
            if not self.comms_ok:
                self.publish("event", "comms_restored", {"time_s": self.now_s})
                self.rig.program_ok = False  # reconnected: the PLC may have been reloaded
            self.fail_cycles, self.comms_ok = 0, True
            return
        self.fail_cycles += 1
        if self.fail_cycles >= self.cfg.alarms.comms_fail_cycles:
            if self.comms_ok:
                self.comms_ok = False
                self.trip("COMMS_LOST", Msg("no device answer for {cycles} cycles: {error}",
                                            cycles=self.fail_cycles, error=self.last_error))
            else:
                try:  # as soon as the link allows: safe state again
                    self.rig.safe()
                except DeviceError:
                    pass

    def _safety_checks(self) -> None:
        check_granular_safety(self)

    # records and telemetry (app.engine.snapshots) -------------------------------------
    def publish_telemetry(self) -> None:
        real = time.monotonic()
        if real < self._telemetry_due:
            return
        self._telemetry_due = real + TELEMETRY_PERIOD_S
        if real >= self._lateness_due:
            self._lateness_due = real + 1.0
            s = self.scheduler.stats.summary()
            self._lateness = {"p50": s.p50_ms, "p99": s.p99_ms, "max": s.max_ms}
        self.publish("telemetry", "", self.telemetry())

    @property
    def lateness_ms(self) -> LatenessMs:
        """Cycle lateness over the last second's window (telemetry's ``lateness_ms``)."""
        return self._lateness

    def telemetry(self) -> dict[str, Any]:
        """One snapshot: the keys of ipc_schema.CoreTelemetry and the rig's."""
        return snapshots.telemetry(self)

    def device_states(self) -> dict[str, DeviceState]:
        return snapshots.device_states(self)

    # main loop ----------------------------------------------------------------------
    def run(self, *, own_process: bool = False) -> None:
        """Cycle until :meth:`request_stop`; always ends in the safe state.

        ``own_process``: this is the engine's own process (``fertibench engine``): ask
        for real-time scheduling of this thread (not on the stepped clock) and keep the
        garbage collector out of the cycles (app.engine.realtime)."""
        errors = 0
        gc_pacer = GcPacer()
        if own_process:
            if not isinstance(self.clock, SteppedClock):
                self.scheduling = acquire_realtime(self.cfg.controller.realtime_priority)
            else:
                self.scheduling = Msg("normal (stepped clock: never real-time)")
            log.info("engine loop scheduling: %s", self.scheduling)
            gc_pacer.start()
        try:
            while not self._stop_requested:
                try:
                    if self.held_for_operator():
                        pacing.hold_for_operator(self)
                        continue
                    self.cycle()
                    gc_pacer.after_cycle()
                    errors = 0
                except Exception as exc:  # noqa: BLE001 - a bug must not leave the motor on
                    errors += 1
                    log.exception("engine cycle failed")
                    self.last_error = Msg("internal error: {exc}", exc=exc)
                    self._to_stop("failed")
                    if errors >= 10:  # the same bug every cycle: give up, outputs safe
                        raise
        finally:
            gc_pacer.stop()
            self.close()

    def close(self) -> None:
        self.run_commands()
        try:
            self._to_stop("aborted" if self.mode != "stop" else "completed")
        finally:
            self.procedure_context.close()
            self.runbook.close(self.now_s)
            while True:  # nobody may wait forever on a command queued at the end
                try:
                    _, fut = self._commands.get_nowait()
                except queue.Empty:
                    break
                fut.set_exception(CommandRefused(Msg("engine stopped")))
