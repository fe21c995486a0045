"""``compare-bench``: several controllers, one after another, on the same steps from rest.

For each controller (controller-major: a controller runs all its cases, then the next is
selected) and each case, the procedure

1. stops the motor (0 V / 0 Hz) and waits until it is at rest: no shaft Hall edge for
   ``rest_s`` (granular) or the measured flow below ``rest_flow_m3_h`` for ``rest_s``
   (liquid), at most ``rest_timeout_s`` (then the run fails: the rig does not stop);
2. selects the controller (only now, with the motor stopped: the runtime controller is
   rebuilt for the new kind and reset, so it starts from its feed-forward -- bumpless,
   nothing was driving), see :data:`compare_summary.CONTROLLER_SETTINGS`;
3. steps the target from rest to the case's shaft speed [r/min] (granular, through the
   closed loop) or flow [m³/h] (liquid) and samples the measured signal and, on the
   simulator, the truth every control cycle for the hold (``speed_hold_s`` /
   ``flow_hold_s``);
4. stores the row as a point: the metrics on both (:mod:`.compare_summary`), the
   controller's record (kind, schedule source, gains) and a decimated trace for the
   report's overlay plots.

A case the calibration cannot hold (below the stop voltage, above the maximum) is
stored as an *unreachable* row with the reason, not run. At the end (and on any abort)
the motor stops and the configured controller is selected again; every controller is
checked at startup, so one that cannot run here (``predictive`` PLC-side) refuses the
run before anything moves. On the liquid rig, selecting ``ba-bp-pid`` runs the bat
algorithm once (about 8 s of loop time, the pump stopped; at ``--time-scale max`` the
bench clock waits for it) and the drive gets STOP, so the next step sends RUN again.

Defaults: granular -- controllers ``pid`` (the runtime gains), ``paper-table2``
(G Table 2), ``predictive`` (the tuned schedule); the four segment reference speeds
50, 35, 19, 6.5 r/min (control.schedule.SEGMENT_REFERENCE_RPM). Liquid -- ``pid``
(Cohen-Coon, incremental as the paper's), ``pid-positional`` (the same gains as a
positional PID with derivative on the measurement: the fair baseline, without the
incremental clamp that cancels the proportional action after the derivative kick),
``bp-pid``, ``ba-bp-pid``; 0.3, 0.6, 0.8 m³/h (L Tables 2-4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol, cast

from app.bounds import bounded
from app.engine.procedures import _options as opt
from app.engine.procedures.base import LiquidLine, ProcedureContext, ProcedureFailed, Steps
from app.engine.procedures.compare_summary import (
    CONTROLLER_SETTINGS,
    CONTROLLERS,
    case_label,
    decimate,
    row_metrics,
    summarize_compare,
)
from app.engine.procedures.procedure import Procedure
from app.engine.store import Store
from control.calibration import OutOfRange
from control.schedule import SEGMENT_REFERENCE_RPM
from control.text import Msg, text_of

__all__ = ["CompareBench", "CompareBenchOptions", "CompareContext", "LIQUID_SETPOINTS_M3_H"]

#: The liquid paper's rig setpoints [m³/h] (L Tables 2-4).
LIQUID_SETPOINTS_M3_H = (0.3, 0.6, 0.8)
#: Longest wait [s of bench time] for a controller prepared off the loop (the bat
#: algorithm's initial weights: about 8 s on 2 CPUs).
PREPARE_TIMEOUT_S = 300.0


class ControllerNotReady(ValueError):
    """:meth:`CompareContext.select_controller`: the controller is still being prepared
    off the control loop; the same call succeeds later."""


#: At most this many samples of each trace are stored with a row (for the plots).
TRACE_POINTS = 240


class CompareContext(ProcedureContext, Protocol):
    """What ``compare-bench`` needs beyond :class:`ProcedureContext` (the engine's
    context implements it; both rigs)."""

    # The rig's kind, the liquid line and the simulator's truth are the procedure
    # context's own (``liquid``, ``true_shaft_speed_rpm``): one way to reach them.

    def select_controller(self, kind: str, schedule_preset: str = "") -> dict[str, Any]:
        """Run controller ``kind`` (config ``controller.kind``, with ``schedule_preset``)
        from the next cycle, reset; refused (``ValueError``) unless the motor is
        commanded stopped. Returns the controller's record (kind, schedule source,
        gains). The first call remembers the configured controller."""

    def check_controller(self, kind: str, schedule_preset: str = "") -> None:
        """``ValueError`` naming the setting when :meth:`select_controller` would refuse
        ``kind`` for another reason than a running motor."""

    def restore_controller(self) -> None:
        """Select the controller the configuration had before the first
        :meth:`select_controller` again (nothing when none was selected)."""


@dataclass(frozen=True)
class CompareBenchOptions(opt.ProcedureOptions):
    """Options of ``compare-bench``; units in the names. ``controllers`` empty: the
    rig's defaults (module doc); ``speeds_rpm`` are the granular cases, ``flows_m3_h``
    the liquid ones (each rig uses its own).

    ``rest_s``: how long without a shaft edge counts as at rest. After the last edge less
    than a quarter turn is left, so a shaft coasting down with the motor lag T (1 s)
    turned at most ``15 / T`` r/min then and ``15 e^(-rest_s / T)`` r/min after
    ``rest_s``: 0.005 r/min after the default 8 s (a real motor stops sooner: friction).
    """

    controllers: tuple[str, ...] = ()
    speeds_rpm: tuple[float, ...] = bounded(SEGMENT_REFERENCE_RPM, 0.5, 100.0, "r/min")
    flows_m3_h: tuple[float, ...] = bounded(LIQUID_SETPOINTS_M3_H, 0.01, 1.0, "m³/h")
    speed_hold_s: float = bounded(20.0, 2.0, 600.0, "s")
    flow_hold_s: float = bounded(90.0, 10.0, 1200.0, "s")
    rest_s: float = bounded(8.0, 1.0, 120.0, "s")
    rest_timeout_s: float = bounded(120.0, 10.0, 1200.0, "s")
    rest_flow_m3_h: float = bounded(0.01, 0.001, 0.2, "m³/h")
    band_pct: float = bounded(2.0, 0.5, 10.0, "%")

    def __post_init__(self) -> None:
        opt.check_bounded(self)
        opt.set_field(self, "speeds_rpm", opt.bounded_numbers(self, "speeds_rpm", max_len=12))
        opt.set_field(self, "flows_m3_h", opt.bounded_numbers(self, "flows_m3_h", max_len=12))
        known = sorted({c for names in CONTROLLERS.values() for c in names})
        names = tuple(self.controllers)
        if len(names) > 6:
            raise ValueError(Msg("controllers must list 0 to 6 names, got {names_len}",
                                 names_len=len(names)))
        for i, name in enumerate(names):
            if name not in known:
                raise ValueError(Msg("controllers must name {choices}, got {name!r} at index {i}",
                                     choices=', '.join(known), name=name, i=i))
        if len(set(names)) != len(names):
            dup = next(n for n in names if names.count(n) > 1)
            raise ValueError(Msg("controllers must not repeat a name, got {dup!r} twice", dup=dup))
        opt.set_field(self, "controllers", names)
        if self.rest_timeout_s < self.rest_s:
            raise ValueError(Msg("rest_timeout_s must be >= rest_s = {rest_s:g} s, got "
                                 "{rest_timeout_s:g}",
                                 rest_s=self.rest_s, rest_timeout_s=self.rest_timeout_s))

    def plan(self, rig: str) -> tuple[tuple[str, ...], tuple[float, ...]]:
        """(controllers, case targets) on ``rig``."""
        controllers = self.controllers or CONTROLLERS[rig]
        return controllers, self.speeds_rpm if rig == "granular" else self.flows_m3_h

    def hold_s(self, rig: str) -> float:
        return self.speed_hold_s if rig == "granular" else self.flow_hold_s


def _selects_controllers(ctx: Any) -> bool:
    """The context is a :class:`CompareContext` (checked on the class: the engine's
    context raises for the other rig's measurements, so no runtime Protocol check)."""
    return all(callable(getattr(type(ctx), name, None)) for name in
               ("select_controller", "check_controller", "restore_controller"))


def _key(controller: str, target: float) -> str:
    return f"cmp:{controller}:{target:g}"


class CompareBench(Procedure):
    """Controllers compared on the bench (see the module doc)."""

    name = "compare-bench"
    options_type = CompareBenchOptions
    options: CompareBenchOptions

    def __init__(self, store: Store, run_id: str,
                 options: CompareBenchOptions | None = None) -> None:
        super().__init__(store, run_id, options)
        rig = store.run(run_id).rig
        self.rig = rig if rig in CONTROLLERS else "granular"

    @property
    def cctx(self) -> CompareContext:
        return cast(CompareContext, self.ctx)

    def _expected(self) -> list[tuple[str, int]]:
        controllers, cases = self.options.plan(self.rig)
        return [(_key(c, t), 1) for c in controllers for t in cases]

    def _check(self, ctx: ProcedureContext) -> None:
        if not _selects_controllers(ctx):
            raise ValueError(Msg("compare-bench runs in the engine (its context selects "
                                 "controllers)"))
        self.rig = "granular" if ctx.liquid is None else "liquid"
        allowed = CONTROLLERS[self.rig]
        for i, name in enumerate(self.options.controllers):
            if name not in allowed:
                raise ValueError(Msg("controllers: {name!r} (index {i}) does not run on the "
                                     "{rig} rig; it takes {choices}",
                                     name=name, i=i, rig=self.rig, choices=', '.join(allowed)))
        controllers, _ = self.options.plan(self.rig)
        for name in controllers:
            kind, preset = CONTROLLER_SETTINGS[self.rig][name]
            try:
                cast(CompareContext, ctx).check_controller(kind, preset)
            except ValueError as exc:
                raise ValueError(Msg("controllers: {name!r} cannot run here: {exc}",
                                     name=name, exc=exc)) from None
        if self.rig == "liquid":
            for x in self.options.flows_m3_h:
                if not x < 1.0:
                    raise ValueError(Msg("flows_m3_h values must be below the pump limit 1 "
                                         "m³/h, got {x:g}",
                                         x=x))

    def summary(self) -> dict[str, Any]:
        controllers, cases = self.options.plan(self.rig)
        return summarize_compare(self.points, controllers, cases, self.rig,
                                 self.options.band_pct / 100.0)

    def passed(self) -> bool:
        return bool(self.summary()["passed"])

    def shutdown(self, ctx: ProcedureContext, reason: str) -> None:
        super().shutdown(ctx, reason)  # the motor is stopped first
        if _selects_controllers(ctx):
            cast(CompareContext, ctx).restore_controller()

    # -- steps ---------------------------------------------------------------------------
    def _steps(self) -> Steps:
        controllers, cases = self.options.plan(self.rig)
        plan = self._expected()
        for i, (key, _) in enumerate(plan):
            if self._is_done(key):
                continue
            controller = controllers[i // len(cases)]
            target = cases[i % len(cases)]
            what = Msg("{index}/{total}: {controller}, {case}", index=i + 1, total=len(plan),
                       controller=controller, case=case_label(target, self.rig))
            reason = self._unreachable(target)
            if reason is not None:
                self._commit(key, 1, self._row(controller, target, {}, unreachable=reason))
                continue
            yield from self._rest(what)
            kind, preset = CONTROLLER_SETTINGS[self.rig][controller]
            record = yield from self._select(kind, preset, what)
            yield from self._run_step(key, controller, target, record, what)
        self.cctx.stop_motor()  # the engine's stop follows; no rest to wait for after the last
        self._finish()

    def _select(self, kind: str, preset: str, what: str) -> Steps:
        """Select the controller; one still being prepared off the loop (the bat
        algorithm's weights) is waited for, the motor stopped, at most
        ``PREPARE_TIMEOUT_S`` of bench time."""
        start = self.ctx.now_s
        while True:
            try:
                return self.cctx.select_controller(kind, preset)
            except ControllerNotReady as exc:
                if self.ctx.now_s - start > PREPARE_TIMEOUT_S:
                    raise ProcedureFailed(Msg("{what}: {exc}", what=what, exc=exc)) from None
                self._set_step(Msg("{what}: waiting for the controller ({exc})", what=what,
                                   exc=exc))
                yield

    def _unreachable(self, target: float) -> str | None:
        if self.rig == "liquid":
            return None  # checked against the pump limit in _check
        try:
            self.ctx.calibration.check_reachable_speed(target)
        except OutOfRange as exc:
            return text_of(exc)
        return None

    @property
    def _line(self) -> LiquidLine:
        line = self.ctx.liquid
        assert line is not None, "the liquid rig's steps run on the liquid rig"
        return line

    def _rest(self, what: str) -> Steps:
        """Stop the motor and wait for ``rest_s`` without motion (module doc, step 1)."""
        o = self.options
        yield from self._wait_at_rest(o.rest_s, Msg("{what}: motor stopped, waiting for rest",
                                                    what=what),
                                      rest_flow_m3_h=o.rest_flow_m3_h,
                                      timeout_s=o.rest_timeout_s)

    def _sample(self, pulses0: int) -> tuple[float, float | None]:
        """(measured, truth) this cycle."""
        c = self.cctx
        if self.rig == "liquid":
            return self._line.flow_m3_h, self._line.true_flow_m3_h
        fresh = c.shaft_pulses_total > pulses0  # an edge since the step: a real period
        speed = c.shaft_speed_rpm if fresh else None
        return (speed or 0.0), c.true_shaft_speed_rpm

    def _run_step(self, key: str, controller: str, target: float, record: dict[str, Any],
                  what: str) -> Steps:
        o, c = self.options, self.cctx
        hold = o.hold_s(self.rig)
        truth0 = (self._line.true_flow_m3_h if self.rig == "liquid"
                  else c.true_shaft_speed_rpm)
        if self.rig == "liquid":
            self._line.command_flow_m3_h(target)
        else:
            c.command_speed_rpm(target)
        t0 = c.now_s
        pulses0 = c.shaft_pulses_total if self.rig == "granular" else 0
        ts: list[float] = [0.0]
        measured: list[float] = [0.0]  # the step instant: at rest
        truth: list[float | None] = [truth0]
        self._set_step(Msg("{what}: step from rest", what=what), t0 + hold)
        while c.now_s - t0 < hold - 1e-9:
            yield
            y, yt = self._sample(pulses0)
            ts.append(c.now_s - t0)
            measured.append(y)
            truth.append(yt)
            self._timer.extra = min(1.0, (c.now_s - t0) / hold)
        c.stop_motor()
        band = o.band_pct / 100.0
        data = {"metrics": row_metrics(ts, measured, target, self.rig, band),
                "truth_metrics": None, "controller_record": record, "t0_s": t0,
                "hold_s": hold, "initial_truth": truth0}
        if all(x is not None and math.isfinite(x) for x in truth):
            data["truth_metrics"] = row_metrics(ts, [float(x) for x in truth if x is not None],
                                                target, self.rig, band)
        step = max(1, math.ceil(len(ts) / TRACE_POINTS))
        data["trace"] = {"t_s": decimate(ts, step, 3), "measured": decimate(measured, step),
                         "truth": decimate(truth, step)}
        self._commit(key, 1, self._row(controller, target, data))

    def _row(self, controller: str, target: float, data: dict[str, Any], *,
             unreachable: str | None = None) -> dict[str, Any]:
        kind, preset = CONTROLLER_SETTINGS[self.rig][controller]
        out: dict[str, Any] = {"type": "compare_step", "controller": controller,
                               "case": case_label(target, self.rig), "target": target,
                               "unit": "r/min" if self.rig == "granular" else "m³/h",
                               "kind": kind, "schedule_preset": preset or None,
                               "unreachable": unreachable, "metrics": None,
                               "truth_metrics": None}
        out.update(data)
        return out
