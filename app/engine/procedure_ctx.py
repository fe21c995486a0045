"""The engine's implementation of :class:`app.engine.procedures.ProcedureContext`.

Everything here runs on the engine loop thread, except the scale exchange, which runs
on one worker thread (a serial read takes tens of ms to seconds and must not delay a
cycle); the procedure polls the request each cycle. On the stepped clock (simulator,
``--time-scale max``) the read is done in the cycle instead, so engine time stands still
during it.

Actuator requests set the granular rig's target; the engine's normal output write of
the same cycle carries them out, so the effect shows in the next cycle's measurements.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import TYPE_CHECKING, Any

from app.engine.clock import SteppedClock
from app.engine.commission_io import EngineCommissionIO
from app.engine.plant_models import (
    active_plant_model,
    nominal_model,
    plant_model,
    with_plant_model,
)
from app.engine.procedure_ctx_compare import CompareControls
from app.engine.procedure_ctx_liquid import EngineLiquidLine
from app.engine.procedures import ProcedureEvent
from app.engine.procedures.calibration_save import apply_coefficients
from app.engine.rig_liquid import LiquidRig
from app.engine.rigs import CommandRefused, GranularRig, GranularTarget
from control.calibration import Calibration, OutOfRange
from control.hall_control import HallReading
from control.text import Msg, message_of
from devices.errors import DeviceError

if TYPE_CHECKING:
    from app.config import MachineSection
    from app.engine.core import Engine
    from devices.scale import ScaleReading
    from devices.sim.bench import SimulatedBench

SHAFT_MAGNETS = 4


class _WeightRequest:
    """A scale read running on the worker thread (see WeightRequest in .base)."""

    def __init__(self, future: Future) -> None:
        self._future = future

    @property
    def done(self) -> bool:
        return self._future.done()

    @property
    def result(self) -> ScaleReading | None:
        if not self._future.done() or self._future.exception() is not None:
            return None
        return self._future.result()

    @property
    def error(self) -> str | None:
        if not self._future.done():
            return None
        exc = self._future.exception()
        if exc is None:
            return None
        return message_of(exc) or " ".join(str(exc).split())  # a code travels on


class _WorkRequest(_WeightRequest):
    """A computation on the compute worker thread (see WorkRequest in .base): the same
    future, its return value named ``value``."""

    @property
    def value(self) -> Any:
        return self.result


class EngineProcedureContext(CompareControls):
    """One per engine; the procedure sees the current cycle through it (the
    compare-bench additions are in :mod:`app.engine.procedure_ctx_compare`)."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self._executor: ThreadPoolExecutor | None = None
        self._compute: ThreadPoolExecutor | None = None
        self._pending: _WeightRequest | None = None
        self._unstable_since: float | None = None
        self.log_records: list[str] = []
        #: How the last procedure ended (``status``'s ``last_procedure``, see remember).
        self.last_procedure: dict[str, Any] | None = None
        self._commission_io: EngineCommissionIO | None = None

    # helpers -------------------------------------------------------------------------
    @property
    def granular_rig(self) -> GranularRig:
        """The granular rig (CommandRefused on the liquid rig, naming it)."""
        return self._rig

    @property
    def _rig(self) -> GranularRig:
        rig = self.engine.rig
        if not isinstance(rig, GranularRig):
            raise CommandRefused(Msg("procedures run on the granular rig"))
        return rig

    @property
    def _sim(self) -> SimulatedBench | None:
        sim = self.engine.devices.sim
        return sim if sim is not None and sim.granular \
            else None

    def _target(self, target: GranularTarget) -> None:
        try:
            self._rig.set_target(target)
        except CommandRefused as exc:
            cause = exc.__cause__ or exc.__context__
            if isinstance(cause, OutOfRange):
                raise cause from None
            raise

    # measurements --------------------------------------------------------------------
    @property
    def now_s(self) -> float:
        return self.engine.now_s

    @property
    def shaft_speed_rpm(self) -> float | None:
        s = self._rig.state
        stalled = s.seconds_since_edge is None or s.seconds_since_edge > \
            self.engine.cfg.alarms.stall_timeout_s + 6.0
        if s.shaft_pulses == 0 or not s.shaft_period_s or stalled:
            return None
        return 60.0 / (SHAFT_MAGNETS * s.shaft_period_s)

    @property
    def shaft_pulses_total(self) -> int:
        return self._rig.state.shaft_pulses

    @property
    def true_shaft_speed_rpm(self) -> float | None:
        return self._rig.state.true_shaft_speed_rpm

    @property
    def hall_reading(self) -> HallReading | None:
        return self._rig.reading

    @property
    def voltage_v(self) -> float:
        return self._rig.state.voltage_v

    @property
    def liquid(self) -> EngineLiquidLine | None:
        rig = self.engine.rig
        if not isinstance(rig, LiquidRig):
            return None
        return EngineLiquidLine(rig)

    @property
    def calibration(self) -> Calibration:
        return self._rig.calibration

    @property
    def machine(self) -> MachineSection:
        return self.engine.cfg.machine

    @property
    def scale_capacity_g(self) -> float | None:
        scale = self.engine.devices.scale
        return None if scale is None else scale.settings.capacity_g

    @property
    def config_hash(self) -> str:
        return self.engine.cfg.hash

    @property
    def calibration_version(self) -> int | None:
        return self.engine.runbook.calibration_version

    @property
    def seed(self) -> int | None:
        cfg = self.engine.cfg
        return cfg.simulator.seed if cfg.bench.simulated else None

    # actuators ------------------------------------------------------------------------
    def command_voltage(self, voltage_v: float) -> None:
        self._target(GranularTarget("voltage_v", float(voltage_v)))

    def command_speed_rpm(self, speed_rpm: float) -> None:
        self._target(GranularTarget("speed_rpm", float(speed_rpm)))

    def command_auto(self, rate_kg_ha: float, fixed_speed_kmh: float) -> None:
        rig = self._rig
        m = self.engine.cfg.machine
        if fixed_speed_kmh >= m.min_speed_kmh:  # below it the meter stops: nothing to reach
            flow = rig.flow_for_rate_kg_ha(rate_kg_ha, fixed_speed_kmh)
            self.calibration.check_reachable_flow(flow, m.gate_mm, motors=m.motors)
        rig.set_target(GranularTarget("auto", float(rate_kg_ha), "fixed",
                                      float(fixed_speed_kmh)))

    def stop_motor(self) -> None:
        rig = self.engine.rig
        if isinstance(rig, GranularRig):
            rig.set_target(GranularTarget("voltage_v", 0.0))
        else:  # the liquid rig's pump (commissioning runs there too)
            rig.set_target("frequency_hz", 0.0)

    def set_gate_mm(self, gate_mm: float) -> bool:
        e = self.engine
        machine = dataclasses.replace(e.cfg.machine, gate_mm=float(gate_mm))
        e.cfg = dataclasses.replace(e.cfg, machine=machine)
        self._rig.cfg = e.cfg
        sim = self._sim
        if sim is not None:
            sim.set_gate_mm(gate_mm)
            return True
        return False

    def begin_catch(self) -> bool:
        sim = self._sim
        if sim is None:
            return False
        sim.begin_catch()
        return True

    def end_catch(self) -> bool:
        sim = self._sim
        if sim is None:
            return False
        sim.end_catch()
        return True

    def request_weight(self) -> _WeightRequest | None:
        scale = self.engine.devices.scale
        if scale is None:
            return None
        if self._pending is not None and not self._pending.done:
            return self._pending
        self._watch_stability(self._pending)
        self._pending = self._on_scale_worker(scale.read)
        return self._pending

    def request_scale_action(self, action: str) -> _WeightRequest | None:
        """Zero (``"zero"``) or tare (``"tare"``) the scale off the loop, as a request
        polled like a weight (``result`` is None for these; ``error`` says why)."""
        scale = self.engine.devices.scale
        if scale is None:
            return None
        if action not in ("zero", "tare"):
            raise ValueError(Msg("action must be 'zero' or 'tare', got {action!r}", action=action))
        if self._pending is not None and not self._pending.done:
            raise ValueError(Msg("a scale exchange is still running"))
        self._pending = None
        return self._on_scale_worker(getattr(scale, action))

    def _on_scale_worker(self, call: Any) -> _WeightRequest:
        if isinstance(self.engine.clock, SteppedClock):
            # As fast as possible: engine time waits for nothing, so a serial exchange
            # of tens of ms would last hundreds of engine seconds and the procedure's
            # scale timeout would fire. The stepped clock stands still while we read.
            fut: Future = Future()
            try:
                fut.set_result(call())
            except DeviceError as exc:
                fut.set_exception(exc)
            return _WeightRequest(fut)
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="scale")
        return _WeightRequest(self._executor.submit(call))

    def compute(self, fn: Callable[[], Any]) -> _WorkRequest:
        fut: Future = Future()
        if isinstance(self.engine.clock, SteppedClock):
            # Engine time stands still while it runs (as for a scale read).
            try:
                fut.set_result(fn())
            except Exception as exc:  # the request carries it to the procedure
                fut.set_exception(exc)
            return _WorkRequest(fut)
        if self._compute is None:
            self._compute = ThreadPoolExecutor(max_workers=1, thread_name_prefix="compute")
        return _WorkRequest(self._compute.submit(fn))

    @property
    def commission_io(self) -> EngineCommissionIO:
        """The commissioning procedure's device access (app.engine.commission_io)."""
        if self._commission_io is None:
            self._commission_io = EngineCommissionIO(self.engine, self)
        return self._commission_io

    def _watch_stability(self, done: _WeightRequest | None) -> None:
        """SCALE_UNSTABLE when the readings stay unstable for ``alarms.scale_unstable_s``."""
        if done is None:
            return
        reading = done.result
        now = self.engine.now_s
        if reading is None or reading.stable:
            self._unstable_since = None
            return
        if self._unstable_since is None:
            self._unstable_since = now
        elif now - self._unstable_since > self.engine.cfg.alarms.scale_unstable_s:
            self.engine.alarms.raise_alarm(
                "SCALE_UNSTABLE", Msg("scale unstable for {unstable_s:.0f} s (last {mass_g:.2f} "
                                      "g): check for draught or contact",
                                      unstable_s=now - self._unstable_since,
                                      mass_g=reading.mass_g), now)

    def activate_calibration(self, version: int) -> None:
        e = self.engine
        row = e.runbook.store.activate_calibration(version)
        cal = apply_coefficients(self._rig.calibration, row.kind, row.coefficients,
                                 version=str(version))
        rig = self._rig
        rig.reconfigure(e.cfg, cal, rig.schedule)
        rig.calibration = cal
        e.runbook.calibration_version = max(version, e.runbook.calibration_version or 0)
        e.runbook.calibration_versions[row.kind] = version
        e.publish("event", "calibration_activated", {"version": version, "kind": row.kind})

    @property
    def plant_model(self) -> dict[str, Any]:
        e = self.engine
        _, active = active_plant_model(e.runbook.store, e.cfg.bench.rig)
        if active is not None:
            return active
        if isinstance(e.rig, LiquidRig):
            line = e.rig.line
            return {"rig": "liquid", "gain": line.gain, "lag_s": line.lag_s,
                    "delay_s": line.delay_s}
        cal = self._rig.calibration
        return nominal_model(e.cfg, cal.speed.slope_rpm_per_v, cal.speed.intercept_rpm,
                             cal.stop_voltage_v)

    def activate_plant_model(self, version: int) -> None:
        e = self.engine
        coefficients = plant_model(e.runbook.store, version)
        e.runbook.store.activate_calibration(version)
        cfg = with_plant_model(e.cfg, coefficients)
        rig = e.rig
        rig.plant_model = coefficients
        if isinstance(rig, LiquidRig):
            rig.reconfigure(cfg, None, None)
        else:
            rig.reconfigure(cfg, rig.calibration, rig.schedule)
        e.cfg = cfg
        e.publish("event", "plant_model_activated", {"version": version,
                                                     "rig": coefficients.get("rig")})

    def emit(self, event: ProcedureEvent) -> None:
        self.engine.publish("event", "procedure", event.to_dict())
        record = event.log_record()
        if record is not None:
            self.log_records.append(record)

    def take_log_records(self) -> list[str]:
        out, self.log_records = self.log_records, []
        return out

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None
        if self._compute is not None:
            self._compute.shutdown(wait=True, cancel_futures=True)
            self._compute = None

    def remember(self, proc: Any, status: str) -> None:
        """Keep how ``proc`` ended (run, verdict, summary, points), so a client that was
        away (an SSH drop) sees the result of a test that finished meanwhile."""
        run_id = getattr(proc, "run_id", None)
        result = self.engine.runbook.store.result(run_id) if run_id else None
        self.last_procedure = {
            "run_id": run_id, "name": proc.name, "status": status,
            "state": proc.state, "passed": None if result is None else result.passed,
            "summary": None if result is None else result.summary,
            "points_done": proc.progress.points_done,
            "points_total": proc.progress.points_total, "ended_at_s": self.engine.now_s,
            "options": proc.options_dict}

    def describe(self) -> dict[str, Any] | None:
        """Telemetry of the running procedure (state, progress, the input it waits for)."""
        proc = self.engine.procedure
        if proc is None:
            return None
        p = proc.progress
        awaiting = proc.awaiting
        request = None if awaiting is None else awaiting.to_dict()
        if request is not None and "weight" in request["accepts"]:
            # The weigh form shows the live reading (unstable ones as not final).
            last = self._pending.result if self._pending is not None else None
            if request["proposed"] is None and last is not None:
                request["proposed"] = {"mass_g": last.mass_g, "stable": last.stable}
            request["capacity_g"] = self.scale_capacity_g
        return {"name": proc.name, "run_id": self.engine.runbook.run_id, "state": proc.state,
                "step": p.step, "fraction": p.fraction, "countdown_s": p.countdown_s,
                "points_done": p.points_done, "points_total": p.points_total,
                "awaiting": request, "options": proc.options_dict}
