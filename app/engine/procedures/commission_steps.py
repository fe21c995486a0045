"""The motor-threshold and scale steps of ``commission`` (see its module docstring),
as a mixin of :class:`app.engine.procedures.commission.Commission`: they use its
options, context, ``_step`` and ``_repeat``; and :func:`step_summary`, each step's
measurement in a few words."""

from __future__ import annotations

from typing import Any

from app.engine.procedures._text import joined
from app.engine.procedures.base import InputRequest, Steps
from app.i18n import N_
from control import rates
from control.text import Msg

#: How long the simulated technician takes for one revolution by hand [s].
SIM_HAND_TURN_S = 2.0
#: Plausible edge periods of a hand turn [s] (a revolution in 20 ms .. 160 s).
HAND_PERIOD_RANGE_S = (0.005, 10.0)
HAND_TURNS = {"wheel_1": (Msg("wheel roller 1"), rates.ROLLER_MAGNETS),
              "wheel_2": (Msg("wheel roller 2"), rates.ROLLER_MAGNETS),
              "shaft": (Msg("meter shaft"), rates.SHAFT_MAGNETS)}
TITLES = {"link": Msg("link and device identity"), "watchdog": Msg("heartbeat watchdog trip"),
          "wheel_1": Msg("wheel roller 1 by hand"), "wheel_2": Msg("wheel roller 2 by hand"),
          "shaft": Msg("meter shaft by hand"), "motor": Msg("motor start and stop voltages"),
          "scale_zero": Msg("scale zero"), "scale_mass": Msg("scale check weight"),
          "scale_tare": Msg("scale tare")}
#: The scale actions of the steps, as the technician reads them.
_ACTION_STEP = {"zero": N_("{title}: zero"), "tare": N_("{title}: tare")}
_ACTION_REFUSED = {"zero": N_("zero refused: {error}"), "tare": N_("tare refused: {error}")}


def _f(value: Any, spec: str = ".3g") -> str:
    return "-" if not isinstance(value, int | float) else format(value, spec)


def step_summary(key: str, m: dict[str, Any]) -> str:
    """What a step measured, in a few words (the TUI's step table, the CLI's)."""
    if not m:
        return ""
    if key == "link":
        return Msg("program {program}, watchdog {watchdog_ms} ms, clock +{advance_ms} ms/s",
                   program=m.get("program_version"), watchdog_ms=m.get("watchdog_ms"),
                   advance_ms=m.get("plc_clock_advance_ms"))
    if key == "watchdog":
        return Msg("tripped after {trip_ms} ms ({configured_ms} ±{tolerance_ms} ms)",
                   trip_ms=_f(m.get("trip_ms"), "g"), configured_ms=m.get("configured_ms"),
                   tolerance_ms=_f(m.get("tolerance_ms"), "g"))
    if key in ("wheel_1", "wheel_2", "shaft"):
        period = m.get("edge_period_s")
        return Msg("{pulses} of {expected} pulses, edges {period_s} s apart",
                   pulses=m.get("pulses"), expected=m.get("expected_pulses"),
                   period_s=_f(period))
    if key.startswith("da:"):
        return Msg("voltmeter {voltmeter_v} V, PLC {readback_v} V (±{tolerance_v} V)",
                   voltmeter_v=_f(m.get("voltmeter_v")), readback_v=_f(m.get("readback_v")),
                   tolerance_v=_f(m.get("tolerance_v"), "g"))
    if key == "motor":
        return Msg("starts at {start_v} V, turns down to {stop_v} V (cal. {calibration_v} V)",
                   start_v=_f(m.get("start_v")), stop_v=_f(m.get("stop_v")),
                   calibration_v=_f(m.get("calibration_stop_v")))
    if key == "scale_zero":
        return Msg("empty pan reads {mass_g} g", mass_g=_f(m.get("empty_g"), ".2f"))
    if key == "scale_mass":
        return Msg("check weight reads {mass_g} g", mass_g=_f(m.get("check_weight_g"), ".2f"))
    if key == "scale_tare":
        return Msg("tared {tared_g} g, weight off {removed_g} g",
                   tared_g=_f(m.get("tared_g"), ".2f"), removed_g=_f(m.get("removed_g"), ".2f"))
    if key == "flowmeter":
        return Msg("station {device_id} at {baudrate} Bd, {flow_m3_h} m³/h",
                   device_id=m.get("device_id"), baudrate=m.get("baudrate"),
                   flow_m3_h=_f(m.get("flow_m3_h"), ".3f"))
    if key == "vfd_link":
        return Msg("station {device_id}, output {output_hz} Hz", device_id=m.get("device_id"),
                   output_hz=_f(m.get("output_hz"), "g"))
    if key == "vfd_comms_loss":
        return (Msg("stops after {timeout_s} s of silence", timeout_s=_f(m.get("timeout_s"), "g"))
                if m.get("stops") else Msg("does not stop the pump"))
    if key == "vfd_run_stop":
        return Msg("{commanded_hz} Hz in {rise_s} s, flow {flow_m3_h} m³/h, stopped in "
                   "{stop_s} s", commanded_hz=_f(m.get("commanded_hz"), "g"),
                   rise_s=_f(m.get("rise_s"), ".1f"), flow_m3_h=_f(m.get("flow_m3_h"), ".3f"),
                   stop_s=_f(m.get("stop_s"), ".1f"))
    return ""


class _TurnWatch:
    """Counts and the times they changed while the technician turns a shaft."""

    def __init__(self, count: int, now_s: float) -> None:
        self.start, self.count = count, count
        #: Times [s] of the first and the latest change of the count (None: no change yet).
        self.first_s: float | None = None
        self.last_s: float | None = None
        self.t0_s = now_s

    def update(self, count: int, now_s: float) -> None:
        if count != self.count:
            self.first_s = now_s if self.first_s is None else self.first_s
            self.last_s, self.count = now_s, count

    @property
    def pulses(self) -> int:
        return (self.count - self.start) % 2**32

    def mean_period_s(self) -> float | None:
        if self.pulses < 2 or self.first_s is None or self.last_s is None:
            return None
        return (self.last_s - self.first_s) / (self.pulses - 1)


class MotorAndScaleSteps:
    """Steps ``wheel_1``, ``wheel_2``, ``shaft`` (by hand), ``motor``, ``scale_zero``,
    ``scale_mass`` and ``scale_tare``."""

    options: Any
    ctx: Any
    io: Any
    _wait: Any
    _set_step: Any
    _confirm: Any
    _step: Any
    _repeat: Any
    _offer: Any
    _emit: Any
    _await: Any
    state: Any

    # -- turning by hand ----------------------------------------------------------------
    def _count(self, key: str) -> int:
        if key == "shaft":
            return self.ctx.shaft_pulses_total
        return self.io.wheel_counts[0 if key == "wheel_1" else 1]

    def _hand_turn(self, key: str) -> Steps:
        what, expected = HAND_TURNS[key]
        ctx, io = self.ctx, self.io
        ctx.stop_motor()
        io.expect_hand_turn(True)
        try:
            while True:
                watch = _TurnWatch(self._count(key), ctx.now_s)
                self._set_step(Msg("{what}: turn it by hand", what=what))
                pending = self._offer(InputRequest(("confirm",), Msg(
                    "Motor stopped. Turn the {what} by hand exactly one revolution (from a "
                    "mark back to it; {pulses} pulses), then confirm", what=what,
                    pulses=expected), point_key=key),
                    lambda kind, data: None)
                self.state = "waiting_input"
                self._emit("input", pending.request.prompt, pending.request.to_dict())
                while not pending.done:
                    watch.update(self._count(key), ctx.now_s)
                    yield
                self._await = None
                settle = 0.5
                if io.sim_hand_turn(key, 1.0, SIM_HAND_TURN_S):
                    settle += SIM_HAND_TURN_S
                end = ctx.now_s + settle
                self._set_step(Msg("{what}: counting", what=what), end)
                while ctx.now_s < end or io.sim_hand_turning():
                    watch.update(self._count(key), ctx.now_s)
                    yield
                measured, problems = self._judge_turn(key, watch, expected)
                if not problems or not (yield from self._repeat(
                        what, Msg("{step}: {problems}", step=what, problems=joined(problems)))):
                    break
        finally:
            io.expect_hand_turn(False)
        self._step(key, not problems, measured, joined(problems) or Msg("ok"))

    def _judge_turn(self, key: str, watch: _TurnWatch, expected: int
                    ) -> tuple[dict[str, Any], list[str]]:
        lo, hi = HAND_PERIOD_RANGE_S
        period = self.io.shaft_period_s if key == "shaft" else watch.mean_period_s()
        problems: list[str] = []
        if watch.pulses != expected:
            problems.append(Msg("{pulses} pulses, expected {expected}", pulses=watch.pulses,
                                expected=expected))
        if period is None:
            problems.append(Msg("edge period none, plausible {lo_s:g}-{hi_s:g} s", lo_s=lo,
                                hi_s=hi))
        elif not lo <= period <= hi:
            problems.append(Msg("edge period {period_s:.3f} s, plausible {lo_s:g}-{hi_s:g} s",
                                period_s=period, lo_s=lo, hi_s=hi))
        return {"pulses": watch.pulses, "expected_pulses": expected,
                "edge_period_s": period}, problems

    def _turns_at(self, voltage_v: float, settle_s: float, what: Msg) -> Steps:
        """Hold ``voltage_v``; True when the shaft gave an edge in ``ramp_hold_s`` after
        a ``settle_s`` wait (as calibrate-speed's stop search: near the stop voltage the
        shaft turns at ~3 r/min, one edge per 5 s; the wait lets a coasting shaft stop)."""
        ctx, o = self.ctx, self.options
        ctx.command_voltage(voltage_v)
        if settle_s > 0:
            yield from self._wait(settle_s, Msg("{what}: {voltage_v:.2f} V, settling",
                                                what=what, voltage_v=voltage_v))
        start = ctx.shaft_pulses_total
        yield from self._wait(o.ramp_hold_s, Msg("{what}: {voltage_v:.2f} V, watching the "
                                                 "shaft", what=what, voltage_v=voltage_v))
        return ctx.shaft_pulses_total - start >= 1

    def _stand_still(self, timeout_s: float) -> Steps:
        """0 V for at least ``standstill_min_s`` and until no shaft edge for 3 s (a
        coasting shaft would read as a start). The minimum matters: a shaft stopped
        after a short spin gives one edge in several seconds while it coasts, so 3 s
        without an edge alone let the start search begin with the shaft still turning
        (seen: the DA step's 2.5 V held 1.6 s, 0.7 r/min left, an edge at 1.2 V read as
        the start voltage)."""
        ctx = self.ctx
        ctx.command_voltage(0.0)
        begin = ctx.now_s
        end = begin + max(timeout_s, self.options.standstill_min_s + 3.0)
        self._set_step(Msg("start voltage: waiting for the shaft to stand still"), end)
        count, quiet_since = ctx.shaft_pulses_total, ctx.now_s
        while ctx.now_s < end and (ctx.now_s - quiet_since < 3.0
                                   or ctx.now_s - begin < self.options.standstill_min_s):
            if ctx.shaft_pulses_total != count:
                count, quiet_since = ctx.shaft_pulses_total, ctx.now_s
            yield

    def _motor(self) -> Steps:
        o, ctx = self.options, self.ctx
        cal = ctx.calibration
        n = int((cal.max_voltage_v - o.ramp_from_v) / o.ramp_step_v + 1e-9)
        ladder = [round(o.ramp_from_v + k * o.ramp_step_v, 3) for k in range(n + 1)]
        yield from self._stand_still(20.0)
        start_v = None
        for v in ladder:
            # An edge, then another in a second hold at the same voltage: the shaft turns
            # and keeps turning. A lone edge can be a coasting shaft stopping a hair past
            # a magnet (the first hold sees it, the second sees nothing).
            if (yield from self._turns_at(v, 0.0, Msg("start voltage"))) and \
                    (yield from self._turns_at(v, 0.0, Msg("start voltage, confirming"))):
                start_v = v
                break
        stop_v = None
        if start_v is not None:
            top = min(cal.max_voltage_v, start_v + 0.5)
            ctx.command_voltage(top)
            yield from self._wait(3.0, Msg("stop voltage: running at {voltage_v:.2f} V",
                                           voltage_v=top))
            for v in (x for x in reversed(ladder) if x <= start_v + 1e-9):
                if not (yield from self._turns_at(v, 3.0, Msg("stop voltage"))):
                    break
                stop_v = v
        ctx.command_voltage(0.0)
        problems = []
        if start_v is None:
            problems.append(Msg("the motor did not start up to {max_voltage_v:g} V",
                                max_voltage_v=cal.max_voltage_v))
        elif stop_v is None:
            problems.append(Msg("the motor did not keep turning at its start voltage "
                                "{start_v:g} V", start_v=start_v))
        elif abs(stop_v - cal.stop_voltage_v) > o.stop_tolerance_v:
            problems.append(Msg("stop voltage {stop_v:g} V, the calibration's "
                                "{calibration_v:g} V (allowed ±{tolerance_v:g} V): "
                                "run calibrate-speed", stop_v=stop_v,
                                calibration_v=cal.stop_voltage_v,
                                tolerance_v=o.stop_tolerance_v))
        self._step("motor", not problems, {
            "start_v": start_v, "stop_v": stop_v, "calibration_stop_v": cal.stop_voltage_v,
            "tolerance_v": o.stop_tolerance_v, "step_v": o.ramp_step_v},
            joined(problems) or Msg("ok"))

    # -- scale --------------------------------------------------------------------------------
    def _hands(self, prompt: Msg, action: Msg, key: str, mass_g: float) -> Steps:
        """The technician empties the pan or puts the check weight on (the simulated
        bench's hands follow the confirmation), then the reading settles. ``action``:
        the prompt's first clause, for the step text."""
        self._set_step(Msg("{title}: {action}", title=TITLES[key], action=action))
        yield from self._confirm(prompt, key)
        self.io.sim_test_mass(mass_g)
        yield from self._wait(self.options.scale_settle_s,
                              Msg("{what}: settling", what=TITLES[key]))

    def _scale(self, action: str | None, key: str) -> Steps:
        """Zero/tare (``action``), then a stable reading: ``(mass_g | None, problem)``."""
        if action is not None:
            request = self.io.scale_action(action)
            while not request.done:
                yield
            if request.error is not None:
                return None, Msg(_ACTION_REFUSED[action], error=request.error)
            yield from self._wait(1.0, Msg(_ACTION_STEP[action], title=TITLES[key]))
        end = self.ctx.now_s + 10.0
        last = None
        while self.ctx.now_s < end:
            request = self.ctx.request_weight()
            while not request.done:
                yield
            last = request.result
            if last is not None and last.stable:
                return last.mass_g, None
            yield
        if last is None:
            return None, Msg("no stable reading within 10 s (no reading)")
        return None, Msg("no stable reading within 10 s (last {mass_g:g} g)",
                         mass_g=last.mass_g)

    def _judge_scale(self, key: str, readings: dict[str, float | None],
                     wanted: dict[str, float], problems: list[str]) -> Steps:
        tol = self.options.scale_tolerance_g
        for name, want in wanted.items():
            got = readings.get(name)
            if got is not None and abs(got - want) > tol:
                problems.append(Msg("{name} read {got_g:g} g, expected {expected_g:g} g "
                                    "(±{tolerance_g:g} g)", name=name, got_g=got,
                                    expected_g=want, tolerance_g=tol))
        if problems and (yield from self._repeat(
                TITLES[key], Msg("{step}: {problems}", step=TITLES[key],
                                 problems=joined(problems)))):
            return True
        measured = {**{f"{k}_g": v for k, v in readings.items()}, "tolerance_g": tol}
        self._step(key, not problems, measured, joined(problems) or Msg("ok"))
        return False

    def _scale_reads(self, key: str, prompt: Msg, hands: Msg, mass_g: float,
                     action: str | None, name: str) -> Steps:
        """One placement and one stable reading that must show ``mass_g`` (zero: the
        empty pan after ``zero``; the check weight as it is)."""
        while True:
            yield from self._hands(prompt, hands, key, mass_g)
            mass, problem = yield from self._scale(action, key)
            if not (yield from self._judge_scale(key, {name: mass}, {name: mass_g},
                                                 [problem] if problem else [])):
                return

    def _scale_zero(self) -> Steps:
        yield from self._scale_reads("scale_zero", Msg("Empty the scale pan, then confirm"),
                                     Msg("empty the scale pan"), 0.0, "zero", "empty")

    def _scale_mass(self) -> Steps:
        m = self.options.test_mass_g
        yield from self._scale_reads(
            "scale_mass", Msg("Put the check weight of {mass_g:g} g on the pan, then confirm",
                              mass_g=m),
            Msg("put the check weight of {mass_g:g} g on the pan", mass_g=m), m, None,
            "check_weight")

    def _scale_tare(self) -> Steps:
        m = self.options.test_mass_g
        while True:
            yield from self._hands(Msg("Leave (or put) the {mass_g:g} g check weight on the "
                                       "pan; confirm to tare", mass_g=m),
                                   Msg("leave (or put) the {mass_g:g} g check weight on the "
                                       "pan", mass_g=m), "scale_tare", m)
            tared, p1 = yield from self._scale("tare", "scale_tare")
            yield from self._hands(Msg("Take the check weight off the pan, then confirm"),
                                   Msg("take the check weight off the pan"), "scale_tare", 0.0)
            off, p2 = yield from self._scale(None, "scale_tare")
            _, p3 = yield from self._scale("zero", "scale_tare")  # clears the tare
            problems = [p for p in (p1, p2, p3) if p]
            if not (yield from self._judge_scale(
                    "scale_tare", {"tared": tared, "removed": off},
                    {"tared": 0.0, "removed": -m}, problems)):
                return
