"""Bench procedures: the context the engine provides, the lifecycle, events and inputs.

The base class of the procedures is :class:`app.engine.procedures.procedure.Procedure`.

A procedure is a cooperative state machine stepped by the engine loop once per control
cycle. It has no thread, never sleeps and never blocks: time is ``ctx.now_s``, the engine
clock (which may run faster than wall time on the simulator), and slow I/O such as a
serial scale read is a request polled every cycle. Internally each procedure is written
as a generator that yields once per cycle (its local variables are the state); the
public interface below is all the engine and the TUI see.

Lifecycle (the engine's side; all calls from the engine loop thread, never concurrently):

1. ``proc = Cls(store, run_id, options)`` — the run must exist in the store with
   ``kind == Cls.name`` and meta ``procedure_options`` (see :func:`run_meta`); with
   ``options=None`` the run's stored options are used (this is how a run is resumed).
   Completed points are reloaded from the store; the run continues at the first missing.
2. ``proc.startup(ctx)`` once: raises ``ValueError`` (message names the option) when the
   options cannot run with this calibration/machine, before anything is commanded.
3. ``proc.step(ctx)`` every cycle while ``proc.state`` is ``running`` or
   ``waiting_input``, after the cycle's measurements are in ``ctx``.
4. ``proc.shutdown(ctx, reason)`` once when the engine stops stepping it — always: after
   a terminal state, on an alarm, a mode change or an engine stop. It stops the motor,
   ends an open catch and restores the gate. ``proc.run_status`` then gives the status
   for ``Store.end_run``.

``abort()`` and ``submit_input()`` are called by the engine's command handler (queued
into the loop thread, since procedures are not thread-safe).
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

from app.engine import _json
from app.engine.procedures._options import ProcedureOptions

if TYPE_CHECKING:
    from app.config import MachineSection
    from control.calibration import Calibration
    from control.hall_control import HallReading
    from devices.scale import ScaleReading

__all__ = ["ProcedureContext", "LiquidLine", "WeightRequest", "WorkRequest",
           "ProcedureEvent", "Progress", "InputRequest", "ProcedureFailed",
           "ConfirmRequired", "State", "ACTIVE_STATES", "run_meta", "Steps",
           "join_log_records"]

State = Literal["idle", "running", "waiting_input", "done", "aborted", "failed"]
ACTIVE_STATES = ("running", "waiting_input")
Steps = Generator[None, None, Any]
"""What the procedures' internal generators are: one ``yield`` per control cycle."""

#: Engine-clock seconds between two ``progress`` events (state/step/point events are
#: emitted at once); the TUI reads ``proc.progress`` from telemetry in between.
PROGRESS_EVENT_INTERVAL_S = 1.0


@runtime_checkable
class WeightRequest(Protocol):
    """One non-blocking scale read issued by :meth:`ProcedureContext.request_weight`.

    The engine performs the serial exchange off the control loop (tens of ms to seconds)
    and fills the fields in; the procedure polls them once per cycle. ``done`` becomes
    True exactly once and never reverts; then exactly one of ``result`` (the reading,
    stable or not, ``mass_g`` in grams) and ``error`` (one-line reason: timeout,
    overload, no reply) is set.
    """

    @property
    def done(self) -> bool: ...

    @property
    def result(self) -> ScaleReading | None: ...

    @property
    def error(self) -> str | None: ...


@runtime_checkable
class WorkRequest(Protocol):
    """A computation started with :meth:`ProcedureContext.compute`: ``done`` becomes True
    once; then ``value`` holds ``fn``'s return value or ``error`` the one-line reason it
    raised."""

    @property
    def done(self) -> bool: ...

    @property
    def value(self) -> Any: ...

    @property
    def error(self) -> str | None: ...


@runtime_checkable
class LiquidLine(Protocol):
    """The liquid rig as a procedure sees it (:attr:`ProcedureContext.liquid`)."""

    @property
    def flow_m3_h(self) -> float:
        """The flowmeter's line flow [m³/h] this cycle."""

    @property
    def true_flow_m3_h(self) -> float | None:
        """The simulator's true line flow [m³/h]; ``None`` on a real bench."""

    @property
    def max_flow_m3_h(self) -> float:
        """The pump's limit [m³/h]: flow targets must be below it."""

    def command_flow_m3_h(self, flow_m3_h: float) -> None:
        """Closed-loop line flow target [m³/h] in (0, max_flow_m3_h) through the rig's
        controller; ``ValueError`` naming the range outside it."""

    def command_pump_m3_h(self, command_m3_h: float) -> None:
        """Open loop: hold the drive at the frequency of pump command ``command_m3_h``
        [m³/h: the steady flow it gives with the line's gain 1] in [0, max_flow_m3_h]
        (``identify``); ``ValueError`` naming the range outside it."""


@runtime_checkable
class ProcedureContext(Protocol):
    """What a procedure sees of the engine during one control cycle (engine implements).

    Measurements are those of the current cycle, read before ``step``. Actuator requests
    replace the previous request and take effect with this cycle's output write, so their
    effect shows in the measurements from the next cycle on; the last one stays in force
    until another request or ``stop_motor``.
    """

    @property
    def now_s(self) -> float:
        """Engine clock [s] at the start of this cycle: monotonic, advancing by the cycle
        period (faster than wall time on an accelerated simulator). It must be the value
        the engine writes to the run's cycle log as ``t_s``: points store catch windows
        in it so reports can cut the flow-vs-time traces out of the log."""

    @property
    def shaft_speed_rpm(self) -> float | None:
        """Meter shaft speed [r/min] from the last Hall edge period (G5, 4 magnets:
        ``15 / period_s``), held between edges; ``None`` before the first edge or when the
        shaft counts as stalled (no edge for longer than the engine's stall timeout).
        Updated only when an edge arrives: a fresh value is recognised by
        ``shaft_pulses_total`` having increased."""

    @property
    def shaft_pulses_total(self) -> int:
        """Shaft Hall pulses since the engine started, unwrapped (never decreases)."""

    @property
    def true_shaft_speed_rpm(self) -> float | None:
        """The simulator's true shaft speed [r/min] this cycle (what the Hall edges only
        sample); ``None`` on a real bench. For judging a controller on the truth."""

    @property
    def hall_reading(self) -> HallReading | None:
        """This cycle's raw shaft registers of the PLC (its clock [ms], pulse count, last
        edge period and last edge time [0.1 ms ticks]; ``control.hall_control``), for
        procedures that time the edges themselves (``identify``); ``None`` before the
        first accepted read."""

    @property
    def voltage_v(self) -> float:
        """Control voltage [V] actually applied to the drive during this cycle."""

    @property
    def liquid(self) -> LiquidLine | None:
        """The liquid rig's line (flow, target) when the bench is the liquid rig, else
        ``None``; on the liquid rig the granular members (shaft, calibration) raise."""

    @property
    def calibration(self) -> Calibration:
        """The active calibration (G3 + G4, stop/max voltage) used by the controller."""

    @property
    def machine(self) -> MachineSection:
        """The live machine parameters (``gate_mm`` reflects :meth:`set_gate_mm`)."""

    @property
    def scale_capacity_g(self) -> float | None:
        """Capacity [g] of the configured scale; ``None`` when no scale is configured."""

    @property
    def config_hash(self) -> str:
        """Hash of the live configuration, recorded with every point."""

    @property
    def calibration_version(self) -> int | None:
        """Store version of the active calibration (``None``: the config's own)."""

    @property
    def seed(self) -> int | None:
        """Simulator seed (``None`` on real devices), recorded with every point."""

    def command_voltage(self, voltage_v: float) -> None:
        """Constant control voltage [V] in [0, max_voltage_v], open loop (n(Vc) tests;
        voltages below the stop voltage are allowed: the stop-threshold search needs them)."""

    def command_speed_rpm(self, speed_rpm: float) -> None:
        """Closed-loop shaft speed target [r/min] through the runtime controller; raises
        ``control.calibration.OutOfRange`` at once when the calibration cannot hold it."""

    def command_auto(self, rate_kg_ha: float, fixed_speed_kmh: float) -> None:
        """Auto mode with a fixed simulated ground speed [km/h] fed to the controller
        (G §5.2) and target rate [kg/ha]; the target flow per motor follows G2 with the
        live machine parameters. ``OutOfRange`` at once when unreachable."""

    def stop_motor(self) -> None:
        """Command 0 V (the safe state). Idempotent."""

    def set_gate_mm(self, gate_mm: float) -> bool:
        """Use gate width ``gate_mm`` [mm] from the next cycle: the target chain uses it
        (``machine.gate_mm``) and, on the simulator, the bench physics. Returns True when
        the rig itself set it (simulator, actuated gate); False when the operator must
        set it by hand -- the procedure then stops the motor and waits for a ``confirm``."""

    def begin_catch(self) -> bool:
        """Start the catch now. Simulator: empty the scale pan; from this cycle on the
        outlet's discharge lands in it. True when done by the rig; False on a manual bench
        -- the procedure then asks the operator to place the empty container and confirm
        (the catch is timed from the confirmation)."""

    def end_catch(self) -> bool:
        """End the catch now (the motor keeps running). Simulator: divert the discharge
        from the pan (the pan keeps the mass caught so far, which the scale reads). True
        when done by the rig; False: the operator removes the container and confirms."""

    def request_weight(self) -> WeightRequest | None:
        """Start one non-blocking scale read; ``None`` when no scale is configured (the
        procedure then waits for a typed weight). At most one request is outstanding."""

    def compute(self, fn: Callable[[], Any]) -> WorkRequest:
        """Run ``fn`` (a fit: pure computation, no device access) off the loop thread and
        return at once; the procedure polls the request each cycle (a fit of a few
        tenths of a second must not make a control cycle late)."""

    def activate_calibration(self, version: int) -> None:
        """Make stored calibration ``version`` active (``Store.activate_calibration``) and
        let the controller use it from the next cycle, bumplessly."""

    @property
    def plant_model(self) -> dict[str, Any]:
        """What the controller assumes of the plant now: the active plant model's
        coefficients (``app.engine.plant_models``), else the nominal one (the speed
        calibration's n(Vc) and stop voltage, the configured model lag)."""

    def activate_plant_model(self, version: int) -> None:
        """Make stored plant model ``version`` active and live from the next cycle
        (bumplessly; the predictive controller takes its lag)."""

    def emit(self, event: ProcedureEvent) -> None:
        """Publish an event: the IPC ``procedure`` event (``event.to_dict()``; the engine
        may coalesce ``progress`` events, which come once per engine-clock second). Points
        and the result also go to the cycle log's ``procedure_record`` column
        (:meth:`ProcedureEvent.log_record`, :func:`join_log_records`). Must not block; may
        be called from ``submit_input`` too (a typed weight commits its point at once)."""


@dataclass(frozen=True)
class Progress:
    """Where a procedure is: ``fraction`` of the planned work done (0..1), the current
    ``step`` text, ``countdown_s`` [s] left in the current timed phase (None if untimed)
    and the completed/planned point counts."""

    fraction: float
    step: str
    countdown_s: float | None
    points_done: int
    points_total: int


@dataclass(frozen=True)
class InputRequest:
    """An input the procedure accepts now. ``accepts``: the ``submit_input`` kinds
    (``weight``, ``confirm``, ``tachometer``, ``override``, ``activate``); ``required``:
    False while the procedure can proceed without it (e.g. a typed weight while the scale
    is being polled). ``expected_g`` [g] is the mass the catch should have; ``proposed``
    carries what the operator confirms (a scale reading, a calibration diff)."""

    accepts: tuple[str, ...]
    prompt: str
    required: bool = True
    point_key: str | None = None
    repetition: int | None = None
    expected_g: float | None = None
    proposed: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"accepts": list(self.accepts), "prompt": self.prompt,
                "required": self.required, "point_key": self.point_key,
                "repetition": self.repetition, "expected_g": self.expected_g,
                "proposed": self.proposed}


@dataclass(frozen=True)
class ProcedureEvent:
    """A procedure event. ``kind``: ``state`` | ``step`` | ``progress`` | ``point`` |
    ``input`` | ``warning`` | ``result``; ``progress`` is the fraction done (0..1);
    ``data``: the point (``{point_key, repetition, data}``), the input request or the
    result (``{summary, passed}``)."""

    run_id: str
    procedure: str
    kind: str
    state: str
    step: str
    progress: float
    message: str = ""
    data: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """The IPC ``procedure`` event's ``data``."""
        return {"run_id": self.run_id, "procedure": self.procedure, "kind": self.kind,
                "state": self.state, "step": self.step, "progress": self.progress,
                "message": self.message, "data": self.data}

    def log_record(self) -> str | None:
        """One record for the cycle log's ``procedure_record`` column (``None``: none);
        the engine writes the records of a row with :func:`join_log_records`.

        A point gives ``{"point": {"point_key", "repetition", "data"}}``, a result
        ``{"result": {"summary", "passed"}}``, as compact JSON; ``app.reports`` rebuilds a
        report from a log with these (``render_from_log``).
        """
        if self.kind in ("point", "result") and self.data is not None:
            return _json.dumps({self.kind: self.data}, "procedure_record")
        return None


def join_log_records(records: list[str]) -> str | None:
    """The ``procedure_record`` cell of one cycle-log row: the records emitted since the
    previous row (a point and the result can land in one cycle, a typed weight between
    two) as a JSON array, or ``None`` when there were none."""
    return "[" + ",".join(records) + "]" if records else None


class ProcedureFailed(Exception):
    """Raised inside a procedure's steps to end it in state ``failed`` with this message."""


class ConfirmRequired(ValueError):
    """A typed value that is plausible only if confirmed (weight outside ±50 % of the
    expected mass); resend it with ``"confirm": true``. ``check`` is the WeightCheck."""

    def __init__(self, message: str, check: Any) -> None:
        super().__init__(message)
        self.check = check


def run_meta(name: str, options: ProcedureOptions) -> dict[str, Any]:
    """Meta entries the engine puts into ``Store.create_run(meta=...)`` (and the cycle
    log header) for a procedure run: ``procedure`` and ``procedure_options``."""
    return {"procedure": name, "procedure_options": options.to_dict()}
