"""The motor-threshold and scale steps of ``commission`` (see its module docstring),
as a mixin of :class:`app.engine.procedures.commission.Commission`: they use its
options, context, ``_step`` and ``_repeat``."""

from __future__ import annotations

from typing import Any

from app.engine.procedures.base import Steps

TITLES = {"link": "link and device identity", "watchdog": "heartbeat watchdog trip",
          "wheel_1": "wheel roller 1 by hand", "wheel_2": "wheel roller 2 by hand",
          "shaft": "meter shaft by hand", "motor": "motor start and stop voltages",
          "scale_zero": "scale zero", "scale_mass": "scale check weight",
          "scale_tare": "scale tare"}


class MotorAndScaleSteps:
    """Steps ``motor``, ``scale_zero``, ``scale_mass`` and ``scale_tare``."""

    options: Any
    ctx: Any
    io: Any
    _wait: Any
    _set_step: Any
    _confirm: Any
    _step: Any
    _repeat: Any

    def _turns_at(self, voltage_v: float, settle_s: float, what: str) -> Steps:
        """Hold ``voltage_v``; True when the shaft gave an edge in ``ramp_hold_s`` after
        a ``settle_s`` wait (as calibrate-speed's stop search: near the stop voltage the
        shaft turns at ~3 r/min, one edge per 5 s; the wait lets a coasting shaft stop)."""
        ctx, o = self.ctx, self.options
        ctx.command_voltage(voltage_v)
        if settle_s > 0:
            yield from self._wait(settle_s, f"{what}: {voltage_v:.2f} V, settling")
        start = ctx.shaft_pulses_total
        yield from self._wait(o.ramp_hold_s, f"{what}: {voltage_v:.2f} V, watching the shaft")
        return ctx.shaft_pulses_total - start >= 1

    def _stand_still(self, timeout_s: float) -> Steps:
        """0 V until no shaft edge for 3 s (a coasting shaft would read as a start)."""
        ctx = self.ctx
        ctx.command_voltage(0.0)
        end = ctx.now_s + timeout_s
        self._set_step("start voltage: waiting for the shaft to stand still", end)
        count, quiet_since = ctx.shaft_pulses_total, ctx.now_s
        while ctx.now_s < end and ctx.now_s - quiet_since < 3.0:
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
            if (yield from self._turns_at(v, 0.0, "start voltage")):
                start_v = v
                break
        stop_v = None
        if start_v is not None:
            top = min(cal.max_voltage_v, start_v + 0.5)
            ctx.command_voltage(top)
            yield from self._wait(3.0, f"stop voltage: running at {top:.2f} V")
            for v in (x for x in reversed(ladder) if x <= start_v + 1e-9):
                if not (yield from self._turns_at(v, 3.0, "stop voltage")):
                    break
                stop_v = v
        ctx.command_voltage(0.0)
        problems = []
        if start_v is None:
            problems.append(f"the motor did not start up to {cal.max_voltage_v:g} V")
        elif stop_v is None:
            problems.append(f"the motor did not keep turning at its start voltage "
                            f"{start_v:g} V")
        elif abs(stop_v - cal.stop_voltage_v) > o.stop_tolerance_v:
            problems.append(f"stop voltage {stop_v:g} V, the calibration's "
                            f"{cal.stop_voltage_v:g} V (allowed ±{o.stop_tolerance_v:g} V): "
                            "run calibrate-speed")
        self._step("motor", not problems, {
            "start_v": start_v, "stop_v": stop_v, "calibration_stop_v": cal.stop_voltage_v,
            "tolerance_v": o.stop_tolerance_v, "step_v": o.ramp_step_v},
            "; ".join(problems) or "ok")

    # -- scale --------------------------------------------------------------------------------
    def _hands(self, prompt: str, key: str, mass_g: float) -> Steps:
        """The technician empties the pan or puts the check weight on (the simulated
        bench's hands follow the confirmation), then the reading settles."""
        yield from self._confirm(prompt, key)
        self.io.sim_test_mass(mass_g)
        yield from self._wait(self.options.scale_settle_s, f"{TITLES[key]}: settling")

    def _scale(self, action: str | None, key: str) -> Steps:
        """Zero/tare (``action``), then a stable reading: ``(mass_g | None, problem)``."""
        if action is not None:
            request = self.io.scale_action(action)
            while not request.done:
                yield
            if request.error is not None:
                return None, f"{action} refused: {request.error}"
            yield from self._wait(1.0, f"{TITLES[key]}: {action}")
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
        shown = "no reading" if last is None else f"last {last.mass_g:g} g"
        return None, f"no stable reading within 10 s ({shown})"

    def _judge_scale(self, key: str, readings: dict[str, float | None],
                     wanted: dict[str, float], problems: list[str]) -> Steps:
        tol = self.options.scale_tolerance_g
        for name, want in wanted.items():
            got = readings.get(name)
            if got is not None and abs(got - want) > tol:
                problems.append(f"{name} read {got:g} g, expected {want:g} g (±{tol:g} g)")
        if problems and (yield from self._repeat(f"{TITLES[key]}: {'; '.join(problems)}")):
            return True
        measured = {**{f"{k}_g": v for k, v in readings.items()}, "tolerance_g": tol}
        self._step(key, not problems, measured, "; ".join(problems) or "ok")
        return False

    def _scale_zero(self) -> Steps:
        while True:
            yield from self._hands("Empty the scale pan, then confirm", "scale_zero", 0.0)
            mass, problem = yield from self._scale("zero", "scale_zero")
            if not (yield from self._judge_scale("scale_zero", {"empty": mass},
                                                 {"empty": 0.0}, [problem] if problem else [])):
                return

    def _scale_mass(self) -> Steps:
        m = self.options.test_mass_g
        while True:
            yield from self._hands(f"Put the check weight of {m:g} g on the pan, then confirm",
                                   "scale_mass", m)
            mass, problem = yield from self._scale(None, "scale_mass")
            if not (yield from self._judge_scale("scale_mass", {"check_weight": mass},
                                                 {"check_weight": m},
                                                 [problem] if problem else [])):
                return

    def _scale_tare(self) -> Steps:
        m = self.options.test_mass_g
        while True:
            yield from self._hands(f"Leave (or put) the {m:g} g check weight on the pan; "
                                   "confirm to tare", "scale_tare", m)
            tared, p1 = yield from self._scale("tare", "scale_tare")
            yield from self._hands("Take the check weight off the pan, then confirm",
                                   "scale_tare", 0.0)
            off, p2 = yield from self._scale(None, "scale_tare")
            _, p3 = yield from self._scale("zero", "scale_tare")  # clears the tare
            problems = [p for p in (p1, p2, p3) if p]
            if not (yield from self._judge_scale(
                    "scale_tare", {"tared": tared, "removed": off},
                    {"tared": 0.0, "removed": -m}, problems)):
                return
