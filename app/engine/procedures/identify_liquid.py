"""The liquid rig's side of ``identify`` (a mixin of
:class:`app.engine.procedures.identify.Identify`): K, T and the dead time tau of the line
from pump-command steps and the flowmeter (:func:`control.identify_line.fit_line`).

One record (point ``flow-steps``): the pump at rest (its flow below
:data:`REST_FLOW_M3_H` for ``standstill_s``), then each of ``flow_fractions`` of the
pump's maximum held ``flow_hold_s``, then 0 for ``flow_hold_s``. The command steps
are open loop (the drive's frequency), times and flow samples on the engine clock (one
sample per cycle). Decision on the dead time: it is fitted, not taken from either of the
liquid paper's two values (its simulation section and its plant disagree on tau): the
rig's own line decides.
"""

from __future__ import annotations

from typing import Any

from app.engine.procedures.base import ProcedureFailed, Steps
from control.identify_line import fit_line
from control.text import Msg

#: The line counts as at rest below this flow [m^3/h].
REST_FLOW_M3_H = 0.01


def fit_liquid(record: dict[str, Any]) -> dict[str, Any]:
    """The summary's model keys from a ``flow-steps`` record: ``gain``, ``lag_s``,
    ``delay_s``, ``r2``, ``residual_rms_m3_h``, ``samples``, ``residuals_m3_h`` (per
    sample), ``ci`` (95 %). Pure."""
    fit = fit_line(record["command_t_s"], record["command_m3_h"], record["t_s"],
                         record["flow_m3_h"])
    return {"rig": "liquid", "gain": fit.gain, "lag_s": fit.lag_s, "delay_s": fit.delay_s,
            "r2": fit.r2, "residual_rms_m3_h": fit.residual_rms_m3_h,
            "samples": fit.samples, "ci": dict(fit.ci),
            "residuals_m3_h": [round(x, 6) for x in fit.residuals_m3_h]}


class LiquidIdentify:
    """``_liquid_steps``: the record, the fit, the save (see the module doc)."""

    options: Any
    ctx: Any
    _model: dict[str, Any] | None
    _is_done: Any
    _commit: Any
    _set_step: Any
    _wait_at_rest: Any
    _done: dict[tuple[str, int], dict[str, Any]]

    def _liquid_steps(self) -> Steps:
        if not self._is_done("flow-steps"):
            yield from self._flow_record()
        self.ctx.stop_motor()
        record = self._done[("flow-steps", 1)]
        self._set_step(Msg("fitting the model"))
        req = self.ctx.compute(lambda: fit_liquid(record))
        while not req.done:
            yield
        if req.error is not None:
            raise ProcedureFailed(Msg("the fit failed: {error}", error=req.error))
        self._model = req.value

    def _flow_record(self) -> Steps:
        o = self.options
        yield from self._wait_at_rest(o.standstill_s, Msg("pump stopped: waiting for the line "
                                                          "to rest"),
                                      rest_flow_m3_h=REST_FLOW_M3_H)
        ctx = self.ctx
        top = ctx.liquid.max_flow_m3_h
        plan = [(2.0, 0.0)] + [(o.flow_hold_s, f * top) for f in o.flow_fractions] + \
            [(o.flow_hold_s, 0.0)]
        t0 = ctx.now_s
        ct: list[float] = []
        cu: list[float] = []
        ts: list[float] = []
        ys: list[float] = []
        end = sum(h for h, _ in plan)
        while True:
            ctx = self.ctx
            t = ctx.now_s - t0
            ts.append(round(t, 4))
            ys.append(ctx.liquid.flow_m3_h)
            if t >= end - 1e-9:
                break
            acc, command = 0.0, 0.0
            for hold, value in plan:
                if t < acc + hold - 1e-9:
                    command = value
                    break
                acc += hold
            if not cu or cu[-1] != command:
                ct.append(round(t, 4))
                cu.append(command)
                self._set_step(Msg("flow steps: pump command {command_m3_h:.3f} m³/h",
                                   command_m3_h=command))
            ctx.liquid.command_pump_m3_h(command)
            yield
        ctx.stop_motor()
        self._commit("flow-steps", 1, {"type": "flow-steps", "command_t_s": ct,
                                       "command_m3_h": cu, "t_s": ts, "flow_m3_h": ys})
