"""The liquid rig as a procedure sees it (``ProcedureContext.liquid``; the protocol is
:class:`app.engine.procedures.base.LiquidLine`): the flowmeter, the simulator's truth,
closed-loop flow targets and identify's open-loop pump commands."""

from __future__ import annotations

from app.engine.rig_liquid import LiquidRig
from app.engine.rigs import CommandRefused
from control.text import Msg, text_of


class EngineLiquidLine:
    """The liquid rig's line for a procedure (LiquidLine in .procedures.base)."""

    def __init__(self, rig: LiquidRig) -> None:
        self._rig = rig

    @property
    def flow_m3_h(self) -> float:
        return self._rig.state.flow_m3_h

    @property
    def true_flow_m3_h(self) -> float | None:
        # Read with the meter in the same cycle (LiquidRig.read): one instant for both.
        return self._rig.state.true_flow_m3_h

    @property
    def max_flow_m3_h(self) -> float:
        return self._rig.line.pump_max_m3_h

    def command_flow_m3_h(self, flow_m3_h: float) -> None:
        try:
            self._rig.set_target("flow_m3_h", float(flow_m3_h))
        except CommandRefused as exc:  # the protocol's ValueError naming the pump limit
            raise ValueError(text_of(exc)) from None

    def command_pump_m3_h(self, command_m3_h: float) -> None:
        rig = self._rig
        top = rig.line.pump_max_m3_h
        if not 0.0 <= command_m3_h <= top:
            raise ValueError(Msg("command_m3_h must be within [0, {top:g}] m^3/h, got "
                                 "{command_m3_h:g}",
                                 top=top, command_m3_h=command_m3_h))
        rig.set_target("frequency_hz", command_m3_h / top * rig.max_hz)
