"""The procedure base class: lifecycle, operator inputs, events and point storage.

The engine-facing contract (lifecycle, :class:`ProcedureContext`) is documented in
:mod:`app.engine.procedures.base`.
"""

from __future__ import annotations

import abc
import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from app.engine.procedures._options import ProcedureOptions
from app.engine.procedures.base import (
    ACTIVE_STATES,
    PROGRESS_EVENT_INTERVAL_S,
    InputRequest,
    ProcedureContext,
    ProcedureEvent,
    ProcedureFailed,
    Progress,
    State,
    Steps,
)
from app.engine.store import DuplicatePoint, NotFound, Store
from control.text import Msg, text_of

__all__ = ["Procedure"]


@dataclass
class _Await:
    request: InputRequest
    handler: Callable[[str, Mapping[str, Any]], dict[str, Any] | None]
    done: bool = False
    value: Any = None


@dataclass
class _Timer:
    step: str = Msg("starting")
    ends_s: float | None = None
    extra: float = 0.0  # fraction of the current point done, for the progress bar
    last_progress_s: float = field(default=-math.inf)


class Procedure(abc.ABC):
    """Base class: lifecycle, inputs, events and point storage (see the module doc).

    Subclasses set ``name``/``options_type`` and implement ``_expected`` (planned point
    keys, in order), ``_check(ctx)`` (raise ValueError) and ``_steps()`` (the generator),
    and ``summary()``/``passed()``.
    """

    name: ClassVar[str] = ""
    options_type: ClassVar[type[ProcedureOptions]] = ProcedureOptions

    def __init__(self, store: Store, run_id: str, options: ProcedureOptions | None = None
                 ) -> None:
        try:
            run = store.run(run_id)
        except NotFound:
            raise ValueError(Msg("run_id {run_id!r}: no such run in the store", run_id=run_id)) from None
        if run.kind != self.name:
            raise ValueError(Msg("run {run_id!r} is a {kind!r} run, not {name!r}",
                                 run_id=run_id, kind=run.kind, name=self.name))
        stored = run.meta.get("procedure_options") if isinstance(run.meta, dict) else None
        if options is None:
            options = self.options_type.from_dict(stored)
        elif not isinstance(options, self.options_type):
            raise ValueError(Msg("options must be {expected}, got {actual}",
                                 expected=self.options_type.__name__,
                                 actual=type(options).__name__))
        elif stored is not None and self.options_type.from_dict(stored) != options:
            raise ValueError(Msg("options differ from those stored with run {run_id!r}; a "
                                 "resumed run keeps its options (pass options=None)",
                                 run_id=run_id))
        self.store, self.run_id, self.options = store, run_id, options
        self._done: dict[tuple[str, int], dict[str, Any]] = {
            (p.point_key, p.repetition): p.data for p in store.points(run_id, self.name)}
        self.state: State = "idle"
        self.message = ""
        self._ctx: ProcedureContext | None = None
        self._gen: Steps | None = None
        self._await: _Await | None = None
        self._timer = _Timer()
        self._catch_open = False
        self._gate_changed = False
        self._gate_at_start = 0.0
        self._saved: dict[str, Any] = {}  # calibration save outcome, added to the summary

    # -- engine interface ----------------------------------------------------------------

    @property
    def ctx(self) -> ProcedureContext:
        assert self._ctx is not None, "ctx is set by startup/step"
        return self._ctx

    def startup(self, ctx: ProcedureContext) -> None:
        """Check the options against the rig and start; ``ValueError`` if impossible
        (the procedure is then ``failed`` and nothing was commanded)."""
        if self.state != "idle":
            raise ValueError(Msg("startup: procedure is already {state}", state=self.state))
        self._ctx = ctx
        try:
            self._check(ctx)
        except ValueError as exc:
            self._end("failed", text_of(exc))
            raise
        self._gen = self._steps()
        self.state = "running"
        resumed = len(self._done)
        self._emit("state", Msg("resumed with {points} point(s) done", points=resumed)
                   if resumed else Msg("started"))

    def step(self, ctx: ProcedureContext) -> None:
        """Advance by one control cycle (no-op unless running or waiting_input)."""
        if self.state not in ACTIVE_STATES or self._gen is None:
            return
        self._ctx = ctx
        try:
            next(self._gen)
        except StopIteration:
            self._end("done", self.message or Msg("completed"))
            return
        except (ProcedureFailed, ValueError) as exc:
            self._end("failed", text_of(exc))
            return
        t = self._timer
        if ctx.now_s - t.last_progress_s >= PROGRESS_EVENT_INTERVAL_S:
            t.last_progress_s = ctx.now_s
            self._emit("progress", "")

    def shutdown(self, ctx: ProcedureContext, reason: str) -> None:
        """Always called last: motor off, catch ended, gate restored; a still-active
        procedure ends ``aborted`` with ``reason``."""
        self._ctx = ctx
        ctx.stop_motor()
        if self._catch_open:
            ctx.end_catch()
            self._catch_open = False
        if self._gate_changed and ctx.machine.gate_mm != self._gate_at_start:
            if not ctx.set_gate_mm(self._gate_at_start):
                self._emit("warning", Msg("the gate is at {gate_mm:g} mm; set it back to the "
                                          "configured {configured_mm:g} mm",
                                          gate_mm=ctx.machine.gate_mm,
                                          configured_mm=self._gate_at_start))
        if self.state in ACTIVE_STATES or self.state == "idle":
            self._end("aborted", reason)
        if self._gen is not None:
            self._gen.close()

    def abort(self, reason: str = Msg("aborted by the operator")) -> None:
        """End now in state ``aborted`` (the engine then calls :meth:`shutdown`, which
        stops the motor); completed points stay stored, the point in progress is lost."""
        if self.state in ACTIVE_STATES or self.state == "idle":
            self._end("aborted", reason or Msg("aborted"))

    @functools.cached_property
    def options_dict(self) -> dict[str, Any]:
        """The options as a JSON-ready dict, once (they are frozen; the telemetry sends
        them with every snapshot, and a sequence's speed traces are long)."""
        return self.options.to_dict()

    @property
    def run_status(self) -> str:
        """Status for ``Store.end_run``: completed | aborted | failed (running before)."""
        return {"done": "completed", "aborted": "aborted", "failed": "failed"}.get(
            self.state, "running")

    @property
    def awaiting(self) -> InputRequest | None:
        """The input accepted now, if any (``required`` ones block the procedure)."""
        return None if self._await is None or self._await.done else self._await.request

    def submit_input(self, kind: str, data: Mapping[str, Any] | None = None
                     ) -> dict[str, Any] | None:
        """Give the procedure an operator input; returns the stored point's data when the
        input completed a point, else ``None``.

        ``kind``/``data``: ``weight`` {value, unit "g"|"kg", confirm?}, ``tachometer``
        {speed_rpm}, ``confirm`` {}, ``override`` {reason}, ``activate`` {activate: bool};
        ``data`` may also name ``point_key``/``repetition`` to guard against a stale form.
        Raises ``ValueError`` (``ConfirmRequired`` for a weight to confirm) naming the field.
        """
        data = {} if data is None else data
        if not isinstance(data, Mapping):
            raise ValueError(Msg("input data must be a dict, got {data!r}", data=data))
        pending = self._await
        if self.state not in ACTIVE_STATES or pending is None or pending.done:
            raise ValueError(Msg("no input expected now (procedure {state})", state=self.state))
        req = pending.request
        if kind not in req.accepts:
            raise ValueError(Msg("input kind {kind!r} not expected now; expected {accepted}",
                                 kind=kind, accepted=' or '.join(req.accepts)))
        for name in ("point_key", "repetition"):
            if name in data and data[name] != getattr(req, name):
                raise ValueError(Msg("{name} {given!r} is not the one awaiting input "
                                     "({awaited!r})",
                                     name=name, given=data[name], awaited=getattr(req, name)))
        body = {k: v for k, v in data.items() if k not in ("point_key", "repetition")}
        result = pending.handler(kind, body)
        pending.done = True
        if self.state == "waiting_input":
            self.state = "running"
        return result

    @property
    def progress(self) -> Progress:
        total = max(1, len(self._expected()))
        done = sum(1 for k in self._expected() if k in self._done)
        t = self._timer
        left = None
        if t.ends_s is not None and self._ctx is not None:
            left = max(0.0, t.ends_s - self._ctx.now_s)
        frac = 1.0 if self.state == "done" else min(1.0, (done + t.extra) / total)
        return Progress(frac, t.step, left, done, total)

    @property
    def points(self) -> list[dict[str, Any]]:
        """Completed points' data in planned order (resumed ones included)."""
        return [self._done[k] for k in self._expected() if k in self._done]

    @abc.abstractmethod
    def summary(self) -> dict[str, Any]:
        """The summary dict (the procedure's JSON keys), from the points so far."""

    @abc.abstractmethod
    def passed(self) -> bool:
        """The verdict stored with the result."""

    # -- for subclasses ------------------------------------------------------------------

    @abc.abstractmethod
    def _expected(self) -> list[tuple[str, int]]:
        """Planned ``(point_key, repetition)`` pairs, in run order."""

    @abc.abstractmethod
    def _check(self, ctx: ProcedureContext) -> None:
        """Raise ``ValueError`` (naming the option) if the options cannot run here."""

    @abc.abstractmethod
    def _steps(self) -> Steps:
        """The generator: one ``yield`` per cycle; ends after ``_finish``."""

    def _is_done(self, key: str, repetition: int = 1) -> bool:
        return (key, repetition) in self._done

    def _commit(self, key: str, repetition: int, data: dict[str, Any], *,
                replace: bool = False) -> dict[str, Any]:
        """Store and commit one point at once; emits a ``point`` event. ``replace`` only
        for records that a repeat overwrites (a catch record)."""
        ctx = self.ctx
        try:
            point = self.store.add_point(
                self.run_id, self.name, key, repetition, data, replace=replace,
                config_hash=ctx.config_hash, calibration_version=ctx.calibration_version,
                seed=ctx.seed)
        except DuplicatePoint:
            raise ProcedureFailed(Msg("point {key!r} repetition {repetition} is already stored "
                                      "(another process is writing this run?)",
                                      key=key, repetition=repetition)) from None
        self._done[(key, repetition)] = point.data
        self._timer.extra = 0.0
        self._emit("point", Msg("{key} #{repetition} stored", key=key, repetition=repetition),
                   {"point_key": key, "repetition": repetition, "data": point.data})
        return point.data

    def _set_step(self, text: str, ends_s: float | None = None, extra: float = 0.0) -> None:
        """Name the current step (emits ``step`` when the text changes); ``ends_s`` is the
        engine time the countdown runs to, ``extra`` the fraction of the point done."""
        changed = text != self._timer.step
        self._timer.step, self._timer.ends_s, self._timer.extra = text, ends_s, extra
        if changed and self._ctx is not None:
            self._emit("step", text)

    def _wait(self, seconds: float, step: str) -> Steps:
        """Yield for ``seconds`` of engine time, with a countdown."""
        end = self.ctx.now_s + seconds
        self._set_step(step, end)
        while self.ctx.now_s < end - 1e-9:
            yield

    def _wait_at_rest(self, rest_s: float, what: str, *, rest_flow_m3_h: float = 0.01,
                      timeout_s: float | None = None) -> Steps:
        """Stop the motor (the pump) and wait until the rig has been at rest for
        ``rest_s`` [s]: no new shaft edge (granular), the flow below ``rest_flow_m3_h``
        [m^3/h] (liquid). ``timeout_s``: fail (naming ``rest_timeout_s``) when it has not
        come to rest that long after the stop."""
        ctx = self.ctx
        ctx.stop_motor()
        line = ctx.liquid
        pulses = 0 if line is not None else ctx.shaft_pulses_total
        start = quiet_since = ctx.now_s
        self._set_step(what, start + rest_s)
        while ctx.now_s - quiet_since < rest_s - 1e-9:
            yield
            ctx, line = self.ctx, self.ctx.liquid
            if line is not None:
                moving = line.flow_m3_h >= rest_flow_m3_h
            else:
                moving, pulses = ctx.shaft_pulses_total != pulses, ctx.shaft_pulses_total
            if moving:
                quiet_since = ctx.now_s
                self._timer.ends_s = quiet_since + rest_s
            if timeout_s is not None and ctx.now_s - start > timeout_s:
                raise ProcedureFailed(Msg("rest_timeout_s: the rig did not come to rest within "
                                          "{timeout_s:g} s of stopping ({what})",
                                          timeout_s=timeout_s, what=what))

    def _ask(self, request: InputRequest,
             handler: Callable[[str, Mapping[str, Any]], dict[str, Any] | None] | None = None,
             ) -> Steps:
        """Wait for a required input; returns the accepted ``(kind, data)``.

        ``handler`` runs inside ``submit_input``: it validates (raising ``ValueError``
        rejects the input and keeps waiting) and may commit a point, whose data it returns
        to the submitter. Non-blocking requests use :meth:`_offer` instead.
        """
        box: dict[str, Any] = {}

        def wrapped(kind: str, data: Mapping[str, Any]) -> dict[str, Any] | None:
            out = handler(kind, data) if handler is not None else None
            box["value"] = (kind, dict(data))
            return out

        pending = self._offer(request, wrapped)
        self.state = "waiting_input"
        self._emit("input", request.prompt, request.to_dict())
        while not pending.done:
            yield
        self._await = None
        return box.get("value")

    def _offer(self, request: InputRequest,
               handler: Callable[[str, Mapping[str, Any]], dict[str, Any] | None]) -> _Await:
        """Accept an input without blocking (the caller polls the returned ``done``)."""
        self._await = _Await(request, handler)
        return self._await

    def _withdraw(self) -> None:
        self._await = None
        if self.state == "waiting_input":
            self.state = "running"

    def _confirm(self, prompt: str, key: str | None = None, repetition: int | None = None
                 ) -> Steps:
        """Wait for an operator ``confirm``."""
        yield from self._ask(InputRequest(("confirm",), prompt, point_key=key,
                                          repetition=repetition))

    def _set_gate(self, gate_mm: float) -> Steps:
        """Put the gate at ``gate_mm`` [mm]. The gate is set by hand, on the simulated
        bench too (decision: it mirrors the papers' rig, where the opening L is a
        hand-set slide; a simulator that moved it by itself taught the technician a step
        the real bench does not have): the motor stops, the technician sets it and
        confirms, then the simulator's gate follows. Nothing to do when it is already
        there."""
        ctx = self.ctx
        if not self._gate_changed:
            self._gate_at_start = ctx.machine.gate_mm
        if ctx.machine.gate_mm == gate_mm:
            return
        self._gate_changed = True
        ctx.stop_motor()  # hands near the meter: the motor must not turn
        yield from self._confirm(Msg("Motor stopped. Set the gate (opening) from "
                                     "{from_mm:g} to {to_mm:g} mm, then confirm",
                                     from_mm=ctx.machine.gate_mm, to_mm=gate_mm))
        ctx.set_gate_mm(gate_mm)

    def _configured_gate_mm(self) -> float:
        """The gate [mm] the machine had before this procedure changed it."""
        return self._gate_at_start if self._gate_changed else self.ctx.machine.gate_mm

    def _finish(self) -> None:
        """Store the summary and verdict (``Store.set_result``); emits ``result``."""
        summary, passed = self.summary(), self.passed()
        self.store.set_result(self.run_id, summary, passed)
        self._emit("result", Msg("passed") if passed else Msg("did not pass"),
                   {"summary": summary, "passed": passed})

    def _end(self, state: State, message: str) -> None:
        self.state, self.message = state, message
        self._await = None
        self._timer.ends_s = None
        self._emit("state", message)

    def _emit(self, kind: str, message: str, data: dict[str, Any] | None = None) -> None:
        if self._ctx is None:
            return
        self._ctx.emit(ProcedureEvent(self.run_id, self.name, kind, self.state,
                                      self._timer.step, self.progress.fraction, message, data))
