"""The liquid rig's steps of ``commission`` (a mixin of
:class:`app.engine.procedures.commission.Commission`):

* ``flowmeter``: the meter answers at its station (``[devices.bus.flowmeter]
  device_id``) on the bus's baud rate: flow and total read, finite, not negative;
* ``vfd_link``: the drive answers: its output frequency (read-back register) with the
  pump stopped (below 1 Hz);
* ``vfd_comms_loss``: the comms-loss stop written (treatment and time-out) and read back:
  it must stop the pump when the link goes quiet;
* ``vfd_run_stop``: RUN at ``vfd_test_pct`` of the drive's maximum: its output frequency
  reaches 95 % of the command and the meter sees at least ``flow_min_m3_h`` within
  ``vfd_timeout_s``; STOP: the output falls below 1 Hz within ``vfd_timeout_s``.
"""

from __future__ import annotations

import math
from typing import Any

from app.engine.procedures._text import joined
from app.engine.procedures.base import Steps
from control.text import Msg, text_of
from devices.errors import DeviceError

LIQUID_STEPS = ("flowmeter", "vfd_link", "vfd_comms_loss", "vfd_run_stop")
LIQUID_TITLES = {"flowmeter": Msg("flowmeter address, baud and reading"),
                 "vfd_link": Msg("drive link and output frequency"),
                 "vfd_comms_loss": Msg("drive comms-loss stop read back"),
                 "vfd_run_stop": Msg("drive run and stop, the meter sees the flow")}
#: The drive counts as stopped below this output frequency [Hz].
STOPPED_HZ = 1.0


class LiquidSteps:
    """Steps ``flowmeter``, ``vfd_link``, ``vfd_comms_loss``, ``vfd_run_stop``."""

    options: Any
    ctx: Any
    io: Any
    _wait: Any
    _set_step: Any
    _step: Any
    _is_done: Any

    def _liquid_steps(self) -> Steps:
        for key, run in (("flowmeter", self._flowmeter), ("vfd_link", self._vfd_link),
                         ("vfd_comms_loss", self._vfd_comms_loss),
                         ("vfd_run_stop", self._vfd_run_stop)):
            if not self._is_done(key):
                yield from run()
        self.io.stop_drive()

    def _flowmeter(self) -> Steps:
        yield from self._wait(0.5, Msg("flowmeter: reading"))
        try:
            got = self.io.flowmeter_identity()
        except DeviceError as exc:
            self._step("flowmeter", False, {}, Msg("the flowmeter did not answer: {exc}",
                                                   exc=exc))
            return
        problems = [Msg("{name} {value!r} is not a reading", name=k, value=got[k])
                    for k in ("flow_m3_h", "total_m3")
                    if not (math.isfinite(got[k]) and got[k] >= 0.0)]
        self._step("flowmeter", not problems, got, joined(problems) or Msg("ok"))

    def _vfd_link(self) -> Steps:
        yield from self._wait(0.5, Msg("drive: reading its output frequency"))
        try:
            hz = self.io.vfd_output_hz()
        except DeviceError as exc:
            self._step("vfd_link", False, {}, Msg("the drive did not answer: {exc}", exc=exc))
            return
        problems = [] if hz < STOPPED_HZ else [
            Msg("output {output_hz:g} Hz with the pump stopped", output_hz=hz)]
        self._step("vfd_link", not problems, {"output_hz": hz, **self.io.vfd_identity()},
                   joined(problems) or Msg("ok"))

    def _vfd_comms_loss(self) -> Steps:
        yield from self._wait(0.2, Msg("drive: comms-loss stop"))
        try:
            stop = self.io.arm_comms_loss_stop()
        except DeviceError as exc:
            self._step("vfd_comms_loss", False, {}, text_of(exc))
            return
        measured = {"supported": stop.supported, "treatment": stop.treatment,
                    "timeout_s": stop.timeout_s, "stops": stop.stops}
        self._step("vfd_comms_loss", stop.stops, measured,
                   Msg("ok") if stop.stops else stop.describe())

    def _vfd_run_stop(self) -> Steps:
        o, ctx, io = self.options, self.ctx, self.io
        hz = round(io.max_frequency_hz * o.vfd_test_pct / 100.0, 3)
        io.command_frequency_hz(hz)
        t0 = ctx.now_s
        end = t0 + o.vfd_timeout_s
        self._set_step(Msg("drive: RUN at {frequency_hz:g} Hz", frequency_hz=hz), end)
        rise_s = flow_s = None
        while ctx.now_s < end and (rise_s is None or flow_s is None):
            yield
            if rise_s is None and (io.last_output_hz or 0.0) >= 0.95 * hz:
                rise_s = ctx.now_s - t0
            if flow_s is None and io.flow_m3_h >= o.flow_min_m3_h:
                flow_s = ctx.now_s - t0
        output, flow = io.last_output_hz, io.flow_m3_h
        io.stop_drive()
        t1 = ctx.now_s
        end = t1 + o.vfd_timeout_s
        self._set_step(Msg("drive: STOP"), end)
        stop_s = None
        while ctx.now_s < end:
            yield
            if (io.last_output_hz or 0.0) < STOPPED_HZ:
                stop_s = ctx.now_s - t1
                break
        problems = []
        if rise_s is None:
            problems.append(Msg("the drive's output reached {output_hz:g} Hz, not "
                                "{frequency_hz:g} Hz", output_hz=output or 0, frequency_hz=hz))
        if flow_s is None:
            problems.append(Msg("the meter showed {flow_m3_h:g} m³/h, needs {min_m3_h:g}",
                                flow_m3_h=flow, min_m3_h=o.flow_min_m3_h))
        if stop_s is None:
            problems.append(Msg("the drive did not stop within {timeout_s:g} s",
                                timeout_s=o.vfd_timeout_s))
        self._step("vfd_run_stop", not problems, {
            "commanded_hz": hz, "output_hz": output, "rise_s": rise_s, "flow_m3_h": flow,
            "flow_after_s": flow_s, "stop_s": stop_s}, joined(problems) or Msg("ok"))
