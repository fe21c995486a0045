"""``commission``: prove a bench's PLC, sensors, drive and scale before a motor turns
under the controller. Each step is stored as it passes or fails (a point per step), the
verdict is recorded for the device configuration (app.engine.commissioning).

Steps (granular rig), in order:

* ``link``: the PLC answers, runs program version ``PROGRAM_VERSION``
  (plc/fertibench-fx3u.il), holds the configured watchdog time in D104, its clock
  advances with the engine's (±10 % over 1 s); the scale answers.
* ``watchdog``: the DA holds ``watchdog_test_v`` (below the stop voltage: nothing turns),
  the heartbeat stops, the PLC must drop the DA to 0 by itself. The trip time is measured
  on the PLC's own clock (D218 - D216: the scan that saw the last heartbeat change to the
  scan that tripped) and must be within ``watchdog_tolerance_ms`` of
  ``[devices.plc] watchdog_ms``; the time the engine saw it (``pc_observed_ms``, one
  cycle's resolution) is stored beside. Then the trip is re-armed (mode stop, heartbeat).
* ``wheel_1``, ``wheel_2``, ``shaft``: motor stopped, the technician turns each roller
  and the meter shaft one revolution by hand (from a mark back to it): 16, 16 and 4
  pulses exactly; the edge periods must be plausible for a hand turn (the shaft's from
  its period register D206, the rollers' from when their counts changed, one cycle's
  resolution): 5 ms to 10 s.
* ``da:<V>``: the DA at each of ``da_points_v`` (0, 1, 2.5, 5 V; the motor turns above
  its stop voltage); the technician types the voltmeter reading at the drive's input;
  it and the PLC's read-back (D212) must be within ``da_tolerance_v``.
* ``motor``: from a standing shaft (0 V for ``standstill_min_s`` and 3 s without an
  edge), the start voltage (ramping up from ``ramp_from_v`` in ``ramp_step_v`` steps held
  ``ramp_hold_s``: the first that gives a shaft edge in that hold and again in a second
  one -- a lone edge can be a coasting shaft stopping just past a magnet) and
  the stop voltage (ramping down, 3 s to settle each: the lowest that still turns it,
  calibrate-speed's definition); the stop voltage must be within ``stop_tolerance_v`` of
  the active calibration's.
* ``scale_zero``, ``scale_mass``, ``scale_tare`` (with a scale configured): zero on an
  empty pan (reads 0), the check weight ``test_mass_g`` (reads it), tare with it on
  (reads 0) and off again (reads minus it), each within ``scale_tolerance_g`` and stable.

A failed hand turn, DA reading or scale step can be repeated at once (input ``repeat``)
or recorded as failed (``confirm``).

On the liquid rig the steps are those of :mod:`.commission_liquid`: the flowmeter at its
address and baud rate, the drive's link, its comms-loss stop written and read back, and
its run and stop with the meter seeing the flow.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import partial
from typing import Any

from app.bounds import bounded
from app.engine.procedures import _options as opt
from app.engine.procedures._text import joined, stored
from app.engine.procedures.base import InputRequest, ProcedureContext, Steps
from app.engine.procedures.commission_liquid import LIQUID_STEPS, LIQUID_TITLES, LiquidSteps
from app.engine.procedures.commission_steps import (
    HAND_TURNS,
    TITLES,
    MotorAndScaleSteps,
    step_summary,
)
from app.engine.procedures.procedure import Procedure
from control.text import Msg
from devices.errors import DeviceError

__all__ = ["Commission", "CommissionOptions", "summarize_commission"]

#: The PLC clock must advance with the engine's within this fraction over 1 s.
CLOCK_TOLERANCE = 0.10


@dataclass(frozen=True)
class CommissionOptions(opt.ProcedureOptions):
    """Options of ``commission``; units in the names."""

    watchdog_tolerance_ms: float = bounded(100.0, 10.0, 1000.0, "ms")
    watchdog_test_v: float = bounded(1.0, 0.1, 10.0, "V")
    da_points_v: tuple[float, ...] = bounded((0.0, 1.0, 2.5, 5.0), 0.0, 10.0, "V")
    da_tolerance_v: float = bounded(0.05, 0.001, 1.0, "V")
    ramp_from_v: float = bounded(1.2, 0.0, 10.0, "V")
    ramp_step_v: float = bounded(0.05, 0.01, 1.0, "V")
    ramp_hold_s: float = bounded(10.0, 1.0, 60.0, "s")
    #: Least time at 0 V before the start search [s]: a coasting shaft gives sparse
    #: edges (one in 3 s is not a standstill), so at least ~5 motor lags.
    standstill_min_s: float = bounded(6.0, 0.0, 120.0, "s")
    stop_tolerance_v: float = bounded(0.3, 0.01, 5.0, "V")
    test_mass_g: float = bounded(1000.0, 1.0, 100000.0, "g")
    scale_tolerance_g: float = bounded(0.5, 0.001, 1000.0, "g")
    scale_settle_s: float = bounded(3.0, 0.5, 60.0, "s")
    #: Liquid rig: the run/stop check's frequency [% of the drive's maximum], the flow the
    #: meter must then show [m³/h] and how long each may take [s].
    vfd_test_pct: float = bounded(25.0, 5.0, 100.0, "%")
    flow_min_m3_h: float = bounded(0.02, 0.001, 10.0, "m³/h")
    vfd_timeout_s: float = bounded(30.0, 1.0, 600.0, "s")

    def __post_init__(self) -> None:
        opt.check_bounded(self)
        opt.set_field(self, "da_points_v", opt.bounded_numbers(self, "da_points_v", max_len=20))


def _da_key(voltage_v: float) -> str:
    return f"da:{voltage_v:.3f}"


def summarize_commission(points: list[dict[str, Any]], planned: int | None = None
                         ) -> dict[str, Any]:
    """``steps`` ({name, title, passed, measured, message}), ``passed`` (every planned
    step stored and passed), ``failed_steps``, ``watchdog_trip_ms`` [ms] (PLC clock),
    ``configured_watchdog_ms``, ``program_version``."""
    steps = [{"name": p["name"], "title": stored(p, "title"), "passed": p["passed"],
              "measured": p["measured"], "message": stored(p, "message"),
              "summary": stored(p, "summary") or step_summary(p["name"], p["measured"])}
             for p in points]
    by_name = {s["name"]: s for s in steps}
    wd = by_name.get("watchdog", {}).get("measured", {})
    link = by_name.get("link", {}).get("measured", {})
    complete = planned is None or len(steps) >= planned
    return {"steps": steps, "passed": bool(steps) and complete and all(
                s["passed"] for s in steps),
            "failed_steps": [s["name"] for s in steps if not s["passed"]],
            "steps_planned": planned if planned is not None else len(steps),
            "watchdog_trip_ms": wd.get("trip_ms"),
            "configured_watchdog_ms": wd.get("configured_ms"),
            "program_version": link.get("program_version")}


class Commission(MotorAndScaleSteps, LiquidSteps, Procedure):
    """The commissioning procedure (see the module doc)."""

    name = "commission"
    options_type = CommissionOptions
    options: CommissionOptions

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.liquid = self.store.run(self.run_id).rig == "liquid"

    def _has_scale(self) -> bool:
        return self._ctx is not None and self._ctx.scale_capacity_g is not None

    def _expected(self) -> list[tuple[str, int]]:
        if self.liquid:
            return [(k, 1) for k in LIQUID_STEPS]
        keys = ["link", "watchdog", "wheel_1", "wheel_2", "shaft",
                *(_da_key(v) for v in self.options.da_points_v), "motor"]
        if self._has_scale():
            keys += ["scale_zero", "scale_mass", "scale_tare"]
        return [(k, 1) for k in keys]

    def _check(self, ctx: ProcedureContext) -> None:
        if self.liquid:
            return
        o, cal = self.options, ctx.calibration
        if o.watchdog_test_v >= cal.stop_voltage_v:
            raise ValueError(Msg("watchdog_test_v must be below the stop voltage "
                                 "{stop_voltage_v:g} V (nothing may turn), got "
                                 "{watchdog_test_v:g} V",
                                 stop_voltage_v=cal.stop_voltage_v,
                                 watchdog_test_v=o.watchdog_test_v))
        high = [v for v in o.da_points_v if v > cal.max_voltage_v]
        if high:
            raise ValueError(Msg("da_points_v must be within [0, {max_voltage_v:g}] V, got "
                                 "{voltage_v:g} V",
                                 max_voltage_v=cal.max_voltage_v, voltage_v=high[0]))
        if ctx.scale_capacity_g is not None and o.test_mass_g > ctx.scale_capacity_g:
            raise ValueError(Msg("test_mass_g must be within [1, {scale_capacity_g:g}] g (the "
                                 "scale's capacity), got {test_mass_g:g}",
                                 scale_capacity_g=ctx.scale_capacity_g, test_mass_g=o.test_mass_g))

    @property
    def io(self) -> Any:
        # The engine's context adds commission_io (app.engine.commission_io) to the
        # ProcedureContext protocol; the step mixins see ctx and io as Any.
        return self.ctx.commission_io

    def summary(self) -> dict[str, Any]:
        out = summarize_commission(self.points, len(self._expected()))
        out["devices_hash"] = self.io.devices_hash
        out["simulated"] = self.io.simulated
        return out

    def passed(self) -> bool:
        return bool(summarize_commission(self.points, len(self._expected()))["passed"])

    def _finish(self) -> None:
        super()._finish()
        run = self.store.run(self.run_id)
        self.io.record(self.passed(), self.run_id, run.operator, self.summary())

    def _step(self, key: str, passed: bool, measured: dict[str, Any], message: str
              ) -> dict[str, Any]:
        title = TITLES.get(key) or LIQUID_TITLES.get(key) or Msg(
            "DA at {voltage_v:g} V", voltage_v=float(key[3:]))
        measured = {k: round(v, 6) if isinstance(v, float) else v for k, v in measured.items()}
        return self._commit(key, 1, {"name": key, "title": title, "passed": bool(passed),
                                     "measured": measured, "message": message,
                                     "summary": step_summary(key, measured)})

    def _steps(self) -> Steps:
        if self.liquid:
            yield from self._liquid_steps()
            self._finish()
            return
        plan: list[tuple[str, Callable[[], Steps]]] = [("link", self._link),
                                                       ("watchdog", self._watchdog)]
        plan += [(k, partial(self._hand_turn, k)) for k in HAND_TURNS]
        plan += [(_da_key(v), partial(self._da, v)) for v in self.options.da_points_v]
        plan.append(("motor", self._motor))
        if self._has_scale():
            plan += [("scale_zero", self._scale_zero), ("scale_mass", self._scale_mass),
                     ("scale_tare", self._scale_tare)]
        for key, run in plan:
            if not self._is_done(key):
                yield from run()
        self.ctx.stop_motor()
        self._finish()

    # -- link ------------------------------------------------------------------------
    def _link(self) -> Steps:
        reading = Msg("link: reading the PLC and the scale")
        self._set_step(reading)
        yield from self._wait(0.5, reading)
        try:
            first = self.io.identity()
            t0 = self.ctx.now_s
            yield from self._wait(1.0, Msg("link: is the PLC clock running?"))
            second = self.io.identity()
        except DeviceError as exc:
            self._step("link", False, {}, Msg("the PLC did not answer: {exc}", exc=exc))
            return
        elapsed_ms = (self.ctx.now_s - t0) * 1000.0
        advance = (second["plc_clock_ms"] - first["plc_clock_ms"]) % 2**32
        problems = []
        if second["program_version"] != second["expected_version"]:
            problems.append(Msg("program version {version}, needs {expected}",
                                version=second["program_version"],
                                expected=second["expected_version"]))
        configured = self.io.configured_watchdog_ms
        if second["watchdog_ms"] != configured:
            problems.append(Msg("D104 holds {watchdog_ms} ms, configured {configured_ms} ms",
                                watchdog_ms=second["watchdog_ms"], configured_ms=configured))
        if abs(advance - elapsed_ms) > CLOCK_TOLERANCE * elapsed_ms:
            problems.append(Msg("the PLC clock advanced {advance_ms} ms in {elapsed_ms:.0f} ms",
                                advance_ms=advance, elapsed_ms=elapsed_ms))
        scale_reply = None
        if self._has_scale():
            request = self.ctx.request_weight()
            while request is not None and not request.done:
                yield
            if request is None or request.error is not None:
                problems.append(Msg("the scale did not answer ({error})",
                                    error=request.error if request else ""))
            else:
                scale_reply = f"{request.result.mass_g:g} g"
        measured = {"program_version": second["program_version"],
                    "expected_version": second["expected_version"],
                    "watchdog_ms": second["watchdog_ms"], "configured_watchdog_ms": configured,
                    "plc_clock_advance_ms": advance, "engine_elapsed_ms": round(elapsed_ms, 1),
                    "scale": second["scale"], "scale_reply": scale_reply}
        self._step("link", not problems, measured, joined(problems) or Msg("ok"))

    # -- watchdog ----------------------------------------------------------------------
    def _watchdog(self) -> Steps:
        o, io, ctx = self.options, self.io, self.ctx
        configured = io.configured_watchdog_ms
        ctx.command_voltage(o.watchdog_test_v)
        yield from self._wait(1.0, Msg("watchdog: DA at {voltage_v:g} V",
                                       voltage_v=o.watchdog_test_v))
        before_v = io.da_applied_v
        io.hold_heartbeat(True)
        held_s = ctx.now_s
        limit_s = held_s + (configured + o.watchdog_tolerance_ms + 1000.0) / 1000.0
        self._set_step(Msg("watchdog: heartbeat stopped, waiting for the PLC to trip"), limit_s)
        while not io.tripped and ctx.now_s < limit_s:
            yield
        tripped, seen_s = io.tripped, ctx.now_s
        after_v = io.da_applied_v
        try:
            ident = io.identity()
        except DeviceError as exc:
            ident = None
            problem = Msg("the PLC did not answer after the test: {exc}", exc=exc)
        io.rearm()
        ctx.command_voltage(0.0)
        end = ctx.now_s + 3.0
        self._set_step(Msg("watchdog: re-arming (mode stop, heartbeat)"), end)
        while not io.rearmed() and ctx.now_s < end:
            yield
        rearmed = io.rearmed()
        trip_ms = None
        if ident is not None and tripped:
            trip_ms = (ident["watchdog_trip_ms"] - ident["heartbeat_seen_ms"]) % 2**32
        problems = []
        if abs(before_v - o.watchdog_test_v) > 0.05:
            problems.append(Msg("the DA held {held_v:.2f} V, not {test_v:g} V",
                                held_v=before_v, test_v=o.watchdog_test_v))
        if not tripped:
            problems.append(Msg("the PLC did not trip within {limit_ms:.0f} ms: its watchdog "
                                "does not work; do not run this bench",
                                limit_ms=(limit_s - held_s) * 1000))
        elif ident is None:
            problems.append(problem)
        elif abs(trip_ms - configured) > o.watchdog_tolerance_ms:
            problems.append(Msg("tripped after {trip_ms} ms, configured {configured_ms} ms "
                                "(allowed ±{tolerance_ms:g} ms)", trip_ms=trip_ms,
                                configured_ms=configured, tolerance_ms=o.watchdog_tolerance_ms))
        if tripped and after_v != 0.0:
            problems.append(Msg("the DA read {after_v:.2f} V after the trip, not 0 V",
                                after_v=after_v))
        if not rearmed:
            problems.append(Msg("the trip did not re-arm (mode stop with a live heartbeat)"))
        self._step("watchdog", not problems, {
            "trip_ms": trip_ms, "configured_ms": configured,
            "tolerance_ms": o.watchdog_tolerance_ms,
            "pc_observed_ms": round((seen_s - held_s) * 1000.0, 1) if tripped else None,
            "da_before_v": before_v, "da_after_v": after_v, "rearmed": rearmed},
            joined(problems) or Msg("ok"))

    def _repeat(self, step: str, failure: str) -> Steps:
        """Ask to repeat a failed step (True) or to record the failure (False); ``step``
        names it, ``failure`` says what failed (``"<step>: <problems>"``)."""
        self._set_step(Msg("{step}: did not pass", step=step))
        kind, _ = yield from self._ask(InputRequest(
            ("repeat", "confirm"), Msg("{failure}. Repeat the step, or record it as failed",
                                       failure=failure)))
        return kind == "repeat"

    # -- DA --------------------------------------------------------------------------------
    def _da(self, voltage_v: float) -> Steps:
        o, ctx, io, key = self.options, self.ctx, self.io, _da_key(voltage_v)
        turns = voltage_v >= ctx.calibration.stop_voltage_v
        while True:
            ctx.command_voltage(voltage_v)
            da_step = Msg("DA at {voltage_v:g} V", voltage_v=voltage_v)
            yield from self._wait(1.5, da_step)
            box: dict[str, float] = {}

            def typed(kind: str, data: Mapping[str, Any], box: dict[str, float] = box
                      ) -> None:
                unknown = sorted(set(data) - {"value"})
                if unknown:
                    raise ValueError(Msg("reading has unknown field {name!r}; allowed: value",
                                         name=unknown[0]))
                box["v"] = opt.typed_number("value", data.get("value"), -1.0, 12.0, "V")

            simulated = io.voltmeter_v()
            proposed = {"unit": "V", "field": "value", "range": [-1.0, 12.0]}
            if simulated is not None:
                proposed.update(value=simulated, source="simulated voltmeter")
            prompt = Msg("The DA outputs {voltage_v:g} V (the motor turns): read the voltmeter "
                         "at the drive's control input and type the reading [V]",
                         voltage_v=voltage_v) if turns else \
                Msg("The DA outputs {voltage_v:g} V: read the voltmeter at the drive's "
                    "control input and type the reading [V]", voltage_v=voltage_v)
            yield from self._ask(InputRequest(("reading",), prompt, point_key=key,
                proposed=proposed), typed)
            readback, meter = io.da_applied_v, box["v"]
            problems = []
            if abs(meter - voltage_v) > o.da_tolerance_v:
                problems.append(Msg("voltmeter {meter_v:g} V, commanded {voltage_v:g} V",
                                    meter_v=meter, voltage_v=voltage_v))
            if abs(readback - voltage_v) > o.da_tolerance_v:
                problems.append(Msg("PLC read-back {readback_v:g} V", readback_v=readback))
            if not problems or not (yield from self._repeat(da_step, Msg(
                    "{step}: {problems} (allowed ±{tolerance_v:g} V)", step=da_step,
                    problems=joined(problems), tolerance_v=o.da_tolerance_v))):
                break
        ctx.command_voltage(0.0)
        self._step(key, not problems, {
            "commanded_v": voltage_v, "voltmeter_v": meter, "readback_v": readback,
            "error_v": round(meter - voltage_v, 6), "tolerance_v": o.da_tolerance_v},
            joined(problems) or Msg("ok"))
