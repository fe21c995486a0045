"""What ``compare-bench`` needs of the engine beyond the procedure context (both rigs):
selecting the controller kind at runtime -- only with the motor commanded stopped, reset so the next step starts from
its feed-forward, and the configured controller restored at the end
(:class:`app.engine.procedures.compare_bench.CompareContext`).

A mixin of :class:`app.engine.procedure_ctx.EngineProcedureContext` (``self.engine``).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from app.engine.procedures.compare_bench import ControllerNotReady
from app.engine.rig_liquid import ControllerPreparing, LiquidRig
from app.engine.rigs import CommandRefused, GranularRig
from control.text import Msg, text_of

if TYPE_CHECKING:
    from app.engine.core import Engine

__all__ = ["CompareControls"]


class CompareControls:
    """The compare-bench part of the engine's procedure context."""

    engine: Engine
    #: The configured controller section and record, kept by the first
    #: select_controller until restore_controller.
    _saved_controller: tuple[Any, dict[str, Any]] | None = None

    def _motor_stopped(self) -> bool:
        rig = self.engine.rig
        if isinstance(rig, GranularRig):
            return rig.target.kind in ("none", "voltage_v") and rig.target.value == 0.0
        return rig.target_kind in ("none", "frequency_hz") and rig.target_value == 0.0

    def _controller_config(self, kind: str, schedule_preset: str) -> tuple[Any, Any, dict]:
        """(config, schedule, record) with controller ``kind``; ``ValueError`` naming the
        setting when it cannot run here (e.g. 'predictive' PLC-side)."""
        from app.config import build
        from app.engine.service import resolve_schedule

        e = self.engine
        old = e.cfg.controller
        changed = {"kind": kind, "schedule_preset": schedule_preset,
                   "schedule_file": "" if schedule_preset else old.schedule_file}
        section = build(type(old), {**dataclasses.asdict(old), **changed}, "controller")
        cfg = dataclasses.replace(e.cfg, controller=section)
        schedule, record = resolve_schedule(cfg, e.runbook.store)
        return cfg, schedule, record

    def check_controller(self, kind: str, schedule_preset: str = "") -> None:
        self._controller_config(kind, schedule_preset)
        rig = self.engine.rig
        if isinstance(rig, LiquidRig):
            rig.prepare(kind)  # the bat algorithm starts off the loop now, not at its turn

    def select_controller(self, kind: str, schedule_preset: str = "") -> dict[str, Any]:
        e = self.engine
        if not self._motor_stopped():
            raise ValueError(Msg("controller: another controller is selected only with the "
                                 "motor stopped (0 V / 0 Hz commanded)"))
        cfg, schedule, record = self._controller_config(kind, schedule_preset)
        if self._saved_controller is None:
            self._saved_controller = (e.cfg.controller, dict(e.runbook.controller))
        self._apply_controller(cfg, schedule, record)
        return record

    def _apply_controller(self, cfg: Any, schedule: Any, record: dict[str, Any]) -> None:
        e, rig = self.engine, self.engine.rig
        try:
            if isinstance(rig, GranularRig):
                rig.reconfigure(cfg, rig.calibration, schedule)
            else:
                rig.reconfigure(cfg, None, schedule)
        except ControllerPreparing as exc:
            raise ControllerNotReady(text_of(exc)) from None
        except CommandRefused as exc:
            raise ValueError(text_of(exc)) from None
        rig.reset()  # the step starts from rest: no history, the feed-forward first
        if isinstance(rig, LiquidRig):
            # STOP to the drive, so the next step sends RUN again (on the stepped clock
            # building ba-bp-pid runs the bat algorithm in the cycle, over which the
            # drive's own comms-loss stop may have stopped it without the rig knowing).
            rig.stop_drive()
        e.cfg = cfg
        e.runbook.controller = record

    def restore_controller(self) -> None:
        if self._saved_controller is None:
            return
        from app.engine.service import resolve_schedule

        section, record = self._saved_controller
        self._saved_controller = None
        e = self.engine
        cfg = dataclasses.replace(e.cfg, controller=section)
        schedule, _ = resolve_schedule(cfg, e.runbook.store)
        self._apply_controller(cfg, schedule, record)

