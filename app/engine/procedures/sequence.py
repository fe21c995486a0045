"""``sequence``: a scripted sequence of targets, holds and operator waits (the steps and
their file format: :mod:`.sequence_steps`; the metrics: :mod:`.sequence_metrics`).

The engine runs it like every procedure, one ``step`` per control cycle, so it survives
its client. Steps follow one another without a stop (each starts from where the last
left the shaft); an operator wait stops the motor until the operator confirms. Each
finished step is one stored point (``step:<index>``), so an interrupted run resumes at
its first unfinished step -- from standstill, which that step's ``initial_rpm`` shows.

Per step and cycle the procedure samples the engine time, the measured shaft speed
(``ctx.shaft_speed_rpm``, 0 while there is none), the simulator's true shaft speed
(``ctx.true_shaft_speed_rpm``, None on a real bench) and the ground speed fed to auto
mode; on the liquid rig (``ctx.liquid``) the flowmeter's line flow and the true flow
instead (its sequences hold ``flow_m3_h`` steps and waits only; a point's
``initial_m3_h`` is the flow at the step's start, as ``initial_rpm`` is the speed).
On a speed-trace step the trace is interpolated at the step's elapsed time and fed to
auto mode each cycle (``command_auto(rate, speed)``: the controller's fixed ground
speed, as in the constant-speed test -- a bench has no wheels turning).

The summary: ``steps`` [{index, kind, label, target, unit, hold_s, metrics}],
``steps_done``, ``steps_planned``, ``source`` (the file); passed when every step ran.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from app.engine.procedures._options import ProcedureOptions
from app.engine.procedures.base import ProcedureContext, Steps
from app.engine.procedures.procedure import Procedure
from app.engine.procedures.sequence_metrics import (
    hold_metrics,
    step_response_metrics,
    tracking_metrics,
)
from app.engine.procedures.sequence_steps import Step, check_reachable, parse_steps
from control.rates import per_motor_flow_from_kg_h, per_motor_flow_g_min
from control.text import Msg

__all__ = ["Sequence", "SequenceOptions", "summarize_sequence"]


@dataclass(frozen=True)
class SequenceOptions(ProcedureOptions):
    """Options of ``sequence``: the parsed ``steps`` and the ``source`` file's name."""

    steps: tuple[Step, ...] = ()
    source: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "steps": [s.to_dict() for s in self.steps]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> SequenceOptions:
        """Options from ``{steps, source?}`` (:func:`parse_steps`); ``None``: no steps
        (such options cannot start: :meth:`Sequence._check`)."""
        if data is None:
            return cls()
        if not isinstance(data, Mapping):
            raise ValueError(Msg("options must be a dict, got {data!r}", data=data))
        unknown = sorted(set(data) - {"steps", "source"})
        if unknown:
            raise ValueError(Msg("options.{key} is not an option of sequence (allowed: steps, "
                                 "source)",
                                 key=unknown[0]))
        if "steps" not in data:
            raise ValueError(Msg("options.steps is missing (the [[step]] tables)"))
        source = data.get("source", "")
        if not isinstance(source, str) or len(source) > 200:
            raise ValueError(Msg("options.source must be text of at most 200 characters, got "
                                 "{source!r}",
                                 source=source))
        return cls(parse_steps(data["steps"]), source)


def _key(index: int) -> str:
    return f"step:{index}"


def summarize_sequence(points: list[dict[str, Any]], options: SequenceOptions
                       ) -> dict[str, Any]:
    """The summary (module doc) from the stored step points."""
    rows = [{k: p.get(k) for k in ("index", "kind", "label", "target", "unit", "hold_s",
                                   "initial_rpm", "initial_m3_h", "target_speed_rpm",
                                   "metrics")}
            for p in points if p.get("type") == "sequence_step"]
    return {"steps": rows, "steps_done": len(rows), "steps_planned": len(options.steps),
            "source": options.source, "passed": bool(rows) and len(rows) == len(options.steps)}


@dataclass
class _Samples:
    t_s: list[float] = dataclasses.field(default_factory=list)
    speed_rpm: list[float] = dataclasses.field(default_factory=list)
    true_rpm: list[float | None] = dataclasses.field(default_factory=list)
    ground_kmh: list[float] = dataclasses.field(default_factory=list)

    def add(self, ctx: ProcedureContext, t0: float, ground_kmh: float) -> None:
        """This cycle's sample: the shaft speed [r/min] (true one beside), or on the
        liquid rig the line flow [m³/h] in the same lists."""
        t = ctx.now_s - t0
        if self.t_s and t <= self.t_s[-1]:
            return  # the clock stood still (held for the operator): no new sample
        self.t_s.append(t)
        line = ctx.liquid
        if line is not None:
            self.speed_rpm.append(line.flow_m3_h)
            self.true_rpm.append(line.true_flow_m3_h)
        else:
            self.speed_rpm.append(ctx.shaft_speed_rpm or 0.0)
            self.true_rpm.append(ctx.true_shaft_speed_rpm)
        self.ground_kmh.append(ground_kmh)

    @property
    def truth(self) -> list[float] | None:
        if not self.true_rpm or any(x is None for x in self.true_rpm):
            return None
        return [float(x) for x in self.true_rpm if x is not None]


class Sequence(Procedure):
    """A scripted sequence (module doc). ``Sequence(store, run_id, options=None)``;
    ``None`` resumes the run's stored steps."""

    name = "sequence"
    options_type = SequenceOptions
    options: SequenceOptions

    def _expected(self) -> list[tuple[str, int]]:
        return [(_key(s.index), 1) for s in self.options.steps]

    def _check(self, ctx: ProcedureContext) -> None:
        if not self.options.steps:
            raise ValueError(Msg("options.steps is missing (the [[step]] tables)"))
        line = ctx.liquid
        if line is not None:
            check_reachable(self.options.steps, None, ctx.machine, "liquid",
                            line.max_flow_m3_h)
        else:
            check_reachable(self.options.steps, ctx.calibration, ctx.machine)

    def summary(self) -> dict[str, Any]:
        return summarize_sequence(self.points, self.options)

    def passed(self) -> bool:
        return bool(self.summary()["passed"])

    def _steps(self) -> Steps:
        total = len(self.options.steps)
        for step in self.options.steps:
            if self._is_done(_key(step.index)):
                continue
            what = Msg("{index}/{total}: {action}", index=step.index, total=total,
                       action=step.action())
            if step.kind == "wait":
                self.ctx.stop_motor()
                self._set_step(Msg("{index}/{total}: waiting for the operator (motor "
                                   "stopped)", index=step.index, total=total))
                yield from self._confirm(Msg("Sequence step {index}/{total}, motor stopped: "
                                             "{prompt}", index=step.index, total=total,
                                             prompt=step.prompt or Msg("confirm to go on")),
                                         _key(step.index), 1)
                self._commit(_key(step.index), 1, self._point(step, {}, None, None))
            else:
                yield from self._run(step, what)
        self.ctx.stop_motor()
        self._finish()

    # -- one target step -----------------------------------------------------------------

    def _point(self, step: Step, metrics: dict[str, Any], initial: float | None,
               target_rpm: float | None, t0: float | None = None) -> dict[str, Any]:
        return {"type": "sequence_step", "index": step.index, "kind": step.kind,
                "label": step.label, "target": step.value, "unit": step.unit,
                "hold_s": step.hold_s, "speed_kmh": step.speed_kmh,
                "speed_trace": step.trace.source if step.trace else None,
                "initial_rpm": None if step.kind == "flow_m3_h" else initial,
                "initial_m3_h": initial if step.kind == "flow_m3_h" else None,
                "target_speed_rpm": target_rpm,
                "step_start_s": t0, "step_end_s": self.ctx.now_s if t0 is not None else None,
                "metrics": metrics}

    def _target_speed_rpm(self, step: Step, ground_kmh: float) -> float:
        """The shaft speed [r/min] the calibration gives for the step's target."""
        m, cal = self.ctx.machine, self.ctx.calibration
        if step.kind == "speed_rpm":
            return float(step.value or 0.0)
        if step.kind == "rate_kg_h":
            flow = per_motor_flow_from_kg_h(float(step.value or 0.0), m.motors)
        else:
            flow = self._target_flow(step, ground_kmh)
        return cal.speed_for_flow_rpm(flow, m.gate_mm)

    def _target_flow(self, step: Step, ground_kmh: float) -> float:
        m = self.ctx.machine
        return per_motor_flow_g_min(float(step.value or 0.0), ground_kmh, m.width_per_motor_m,
                                    motors=m.motors, slip=m.slip)

    def _command(self, step: Step, elapsed_s: float) -> float:
        """Command the step's target for this cycle; returns the ground speed [km/h]."""
        ctx = self.ctx
        if step.kind == "flow_m3_h":
            line = ctx.liquid
            assert line is not None, "checked at startup: flow steps run on the liquid rig"
            line.command_flow_m3_h(float(step.value or 0.0))
        elif step.kind == "voltage_v":
            ctx.command_voltage(float(step.value or 0.0))
        elif step.kind in ("speed_rpm", "rate_kg_h"):
            ctx.command_speed_rpm(self._target_speed_rpm(step, 0.0))
        else:
            ground = step.speed_kmh if step.trace is None else step.trace.speed_at(elapsed_s)
            ctx.command_auto(float(step.value or 0.0), float(ground or 0.0))
            return float(ground or 0.0)
        return 0.0

    def _run(self, step: Step, what: str) -> Steps:
        ctx = self.ctx
        t0, hold = ctx.now_s, float(step.hold_s or 0.0)
        samples = _Samples()
        ground = self._command(step, 0.0)
        samples.add(ctx, t0, ground)
        initial = samples.speed_rpm[0]  # the speed (liquid: flow) at the step's start
        self._set_step(what, t0 + hold)
        while ctx.now_s < t0 + hold - 1e-9:
            yield
            elapsed = ctx.now_s - t0
            self._timer.extra = min(1.0, elapsed / hold)
            if step.trace is not None:  # the tractor's speed now, then this cycle's target
                ground = step.trace.speed_at(elapsed)
                samples.add(ctx, t0, ground)
                self._command(step, elapsed)
            else:
                samples.add(ctx, t0, ground)
        target_rpm = None if step.kind in ("voltage_v", "flow_m3_h") or step.trace else \
            self._target_speed_rpm(step, float(step.speed_kmh or 0.0))
        metrics = self._metrics(step, samples, initial, target_rpm)
        self._commit(_key(step.index), 1, self._point(step, metrics, initial, target_rpm, t0))

    def _metrics(self, step: Step, s: _Samples, initial: float, target_rpm: float | None
                 ) -> dict[str, Any]:
        truth = s.truth
        if len(s.t_s) < 2:
            return {}
        if step.kind == "flow_m3_h":
            value = float(step.value or 0.0)
            out = step_response_metrics(s.t_s, s.speed_rpm, value, initial, liquid=True)
            if truth is not None:
                out["truth"] = step_response_metrics(s.t_s, truth, value, truth[0], liquid=True)
            return out
        if step.kind == "voltage_v":
            out = hold_metrics(s.t_s, s.speed_rpm)
            if truth is not None:
                out["truth"] = hold_metrics(s.t_s, truth)
            return out
        if target_rpm is not None:
            out = step_response_metrics(s.t_s, s.speed_rpm, target_rpm, initial)
            if truth is not None:
                out["truth"] = step_response_metrics(s.t_s, truth, target_rpm, truth[0])
            return out
        m, cal = self.ctx.machine, self.ctx.calibration

        def target_flow(v: float) -> float:
            return self._target_flow(step, v)

        def flow(n: float) -> float:
            return cal.flow_for_speed_g_min(max(0.0, n), m.gate_mm)

        out = tracking_metrics(s.t_s, s.speed_rpm, s.ground_kmh, target_flow, flow,
                               m.min_speed_kmh)
        if truth is not None:
            out["truth"] = tracking_metrics(s.t_s, truth, s.ground_kmh, target_flow, flow,
                                            m.min_speed_kmh)
        return out
