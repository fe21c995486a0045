"""``identify``: the rig's plant from its own records (issue 15; control.identify).

Granular rig, open loop, every record from rest:

1. ``repetitions`` x a voltage-step record: 0 V, then ``step_fractions`` of the range from
   the calibration's stop voltage (+0.3 V clear of the dead zone) to its maximum, each
   held ``hold_s``, then 0 V until the shaft rests. The gain, offset and lag (and the
   output latency) are fitted to the Hall edges of all of them
   (:func:`control.identify.fit_motor`).
2. With ``dead_zone``: a slow ramp down through the stop voltage (from ``ramp_above_v``
   above the calibration's stop voltage to ``ramp_below_v`` below it, at
   ``ramp_rate_v_s``) and one up from rest: the stop and start voltages
   (:func:`control.identify.stop_voltage`, :func:`~control.identify.start_voltage`).

Each record is a stored point (``steps`` #1.., ``ramp-down``, ``ramp-up``): an aborted run
resumes at the first missing record. Times are the PLC's clock (its edge-time register,
0.1 ms): a record holds the voltage commanded at each fresh read and each edge with its
pulse count. Before each record the motor is held at 0 V until no edge came for
``standstill_s``. The fit runs off the loop thread (``ctx.compute``). The model is then
saved as a plant-model version (:mod:`app.engine.plant_models`), shown as a diff against
what the controller assumes, and made live only on an ``activate`` input.

Liquid rig: one record of pump-command steps, K, T and tau of the line
(:mod:`app.engine.procedures.identify_liquid`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from app.bounds import bounded
from app.engine.procedures import _options as opt
from app.engine.procedures.base import ProcedureContext, ProcedureFailed, Steps
from app.engine.procedures.identify_liquid import LiquidIdentify
from app.engine.procedures.plant_save import save_and_activate_plant
from app.engine.procedures.procedure import Procedure
from control import identify as ident
from control.text import Msg

__all__ = ["Identify", "IdentifyOptions", "fit_granular"]

#: Step voltages stay this far above the calibrated stop voltage [V] (clear of a dead
#: zone a little off its calibration, so every step is "motor on").
STEP_MARGIN_V = 0.3
_U32 = 2**32


#: The records' names as the step texts show them (``steps`` has its repetition).
_RECORD_LABELS = {"ramp-up": Msg("ramp-up"), "ramp-down": Msg("ramp-down")}


@dataclass(frozen=True)
class IdentifyOptions(opt.ProcedureOptions):
    """Options of ``identify``; units in the names."""

    step_fractions: tuple[float, ...] = bounded((0.4, 0.85, 0.3, 1.0, 0.15), 0.0, 1.0)
    hold_s: float = bounded(6.0, 2.0, 120.0, "s")
    repetitions: int = bounded(2, 1, 10, integer=True)
    standstill_s: float = bounded(3.0, 1.0, 60.0, "s")
    dead_zone: bool = True
    ramp_rate_v_s: float = bounded(0.01, 0.001, 0.1, "V/s")
    ramp_above_v: float = bounded(0.5, 0.1, 3.0, "V")
    ramp_below_v: float = bounded(0.4, 0.05, 3.0, "V")
    r2_min: float = bounded(0.99, 0.0, 1.0)
    #: Liquid rig: pump command steps [fractions of the pump's maximum] and their hold.
    flow_fractions: tuple[float, ...] = bounded((0.3, 0.6, 0.8), 0.05, 1.0)
    flow_hold_s: float = bounded(40.0, 5.0, 600.0, "s")

    def __post_init__(self) -> None:
        opt.check_bounded(self)
        opt.set_field(self, "step_fractions", opt.bounded_numbers(
            self, "step_fractions", min_len=2, max_len=12, distinct=False))
        opt.set_field(self, "flow_fractions", opt.bounded_numbers(
            self, "flow_fractions", min_len=1, max_len=12, distinct=False))
        if not isinstance(self.dead_zone, bool):
            raise ValueError(Msg("dead_zone must be true or false, got {dead_zone!r}",
                                 dead_zone=self.dead_zone))


class Recorder:
    """One record on the PLC clock: commands at each fresh read, edges with counts."""

    def __init__(self) -> None:
        self.clock0: int | None = None
        self.count0 = 0
        self.last_clock: int | None = None
        self.last_count = 0
        self.command_t_s: list[float] = []
        self.command_v: list[float] = []
        self.edge_t_s: list[float] = []
        self.edge_count: list[int] = []

    def fresh(self, ctx: ProcedureContext) -> float | None:
        """Record time [s] of this cycle's read if it is a new one (else None)."""
        r = ctx.hall_reading
        if r is None or r.clock_ms == self.last_clock:
            return None
        if self.clock0 is None:
            self.clock0, self.count0 = r.clock_ms, r.count
        self.last_clock = r.clock_ms
        count = (r.count - self.count0) % _U32
        if count != self.last_count:
            # The edge register is on the same clock in 0.1 ms ticks.
            t_edge = ((r.edge_raw - 10 * self.clock0) % _U32) * 1e-4
            if not self.edge_t_s or t_edge > self.edge_t_s[-1]:
                self.edge_t_s.append(t_edge)
                self.edge_count.append(count)
            self.last_count = count
        return ((r.clock_ms - self.clock0) % _U32) * 1e-3

    def command(self, t_s: float, voltage_v: float) -> None:
        self.command_t_s.append(round(t_s, 4))
        self.command_v.append(round(voltage_v, 6))

    def to_dict(self) -> dict[str, Any]:
        """Point data: held segments only (a ramp changes every cycle, a step rarely)."""
        keep = [i for i in range(len(self.command_v))
                if i == 0 or self.command_v[i] != self.command_v[i - 1]]
        return {"command_t_s": [self.command_t_s[i] for i in keep],
                "command_v": [self.command_v[i] for i in keep],
                "edge_t_s": self.edge_t_s, "edge_count": self.edge_count}


def _record(data: dict[str, Any]) -> ident.MotorRecord:
    return ident.MotorRecord(*(data[k] for k in ("command_t_s", "command_v", "edge_t_s",
                                                  "edge_count")))


def fit_granular(points: dict[str, dict[str, Any]], on_voltage_v: float) -> dict[str, Any]:
    """The fit of stored records (``steps:<n>``, ``ramp-down``, ``ramp-up``): the summary's
    model keys -- ``gain`` [r/min/V], ``offset_rpm``, ``lag_s``, ``delay_s`` (output
    latency), ``dead_zone_v`` (the stop voltage), ``start_voltage_v``, ``r2``,
    ``residual_rms_rpm``, ``intervals``, ``residuals_rpm`` (per interval), ``ci`` (95 %
    half-widths, same names). Pure (runs on the compute thread)."""
    steps = [_record(p) for k, p in sorted(points.items()) if k.startswith("steps")]
    fit = ident.fit_motor(steps, on_voltage_v=on_voltage_v)
    out: dict[str, Any] = {
        "rig": "granular", "gain": fit.gain_rpm_per_v, "offset_rpm": fit.offset_rpm,
        "lag_s": fit.lag_s, "delay_s": fit.delay_s, "r2": fit.r2,
        "residual_rms_rpm": fit.residual_rms_rpm, "intervals": fit.intervals,
        "residuals_rpm": [round(x, 5) for x in fit.residuals_rpm],
        "ci": {"gain": fit.ci["gain_rpm_per_v"], "offset_rpm": fit.ci["offset_rpm"],
               "lag_s": fit.ci["lag_s"]},
        "dead_zone_v": None, "start_voltage_v": None}
    if "ramp-down" in points:
        stop = ident.stop_voltage(_record(points["ramp-down"]), fit)
        out["dead_zone_v"] = stop.voltage_v
        out["ci"]["dead_zone_v"] = stop.half_width_v
    if "ramp-up" in points:
        start = ident.start_voltage(_record(points["ramp-up"]), fit)
        out["start_voltage_v"] = start.voltage_v
        out["ci"]["start_voltage_v"] = start.half_width_v
    return out


class Identify(LiquidIdentify, Procedure):
    """Plant identification (see the module doc). ``Identify(store, run_id, options)``."""

    name = "identify"
    options_type = IdentifyOptions
    options: IdentifyOptions

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._model: dict[str, Any] | None = None

    # -- plan ------------------------------------------------------------------------
    def _liquid(self) -> bool:
        return self._ctx is not None and self.ctx.liquid is not None

    def _expected(self) -> list[tuple[str, int]]:
        if self._liquid():
            return [("flow-steps", 1)]
        keys = [("steps", r) for r in range(1, self.options.repetitions + 1)]
        if self.options.dead_zone:
            keys += [("ramp-down", 1), ("ramp-up", 1)]
        return keys

    def _check(self, ctx: ProcedureContext) -> None:
        if ctx.liquid is not None:
            return
        cal = ctx.calibration
        low = cal.stop_voltage_v + STEP_MARGIN_V
        if low >= cal.max_voltage_v:
            raise ValueError(Msg("the calibration's stop voltage {stop_voltage_v:g} V leaves "
                                 "no step range below the maximum {max_voltage_v:g} V",
                                 stop_voltage_v=cal.stop_voltage_v,
                                 max_voltage_v=cal.max_voltage_v))
        top = cal.stop_voltage_v + self.options.ramp_above_v
        if self.options.dead_zone and top > cal.max_voltage_v:
            raise ValueError(Msg("ramp_above_v must be <= {limit_v:g} V (the stop voltage "
                                 "{stop_voltage_v:g} V plus it must stay within the drive's "
                                 "{max_voltage_v:g} V), got {ramp_above_v:g} V",
                                 limit_v=cal.max_voltage_v - cal.stop_voltage_v,
                                 stop_voltage_v=cal.stop_voltage_v,
                                 max_voltage_v=cal.max_voltage_v,
                                 ramp_above_v=self.options.ramp_above_v))

    def step_voltages_v(self) -> list[float]:
        """The step record's voltages [V] from the calibration's range."""
        cal = self.ctx.calibration
        low = cal.stop_voltage_v + STEP_MARGIN_V
        return [round(low + f * (cal.max_voltage_v - low), 4)
                for f in self.options.step_fractions]

    def summary(self) -> dict[str, Any]:
        # The per-interval residuals go with the stored model, not into the summary.
        base = ({k: v for k, v in self._model.items() if not k.startswith("residuals_")}
                if self._model is not None else {"rig": "granular"})
        return {**base, "r2_min": self.options.r2_min, "records": len(self.points),
                **self._saved}

    def passed(self) -> bool:
        m = self._model
        if m is None or m["r2"] < self.options.r2_min:
            return False
        return m["rig"] == "liquid" or not self.options.dead_zone or \
            m.get("dead_zone_v") is not None

    # -- steps -----------------------------------------------------------------------
    def _steps(self) -> Steps:
        if self._liquid():
            yield from self._liquid_steps()
            yield from self._save()
            self._finish()
            return
        o = self.options
        for rep in range(1, o.repetitions + 1):
            if not self._is_done("steps", rep):
                plan = [(0.5, 0.0)] + [(o.hold_s, v) for v in self.step_voltages_v()]
                yield from self._record("steps", rep, plan, rest_after=True)
        if o.dead_zone:
            cal = self.ctx.calibration
            top = cal.stop_voltage_v + o.ramp_above_v
            bottom = max(0.0, cal.stop_voltage_v - o.ramp_below_v)
            if not self._is_done("ramp-down"):
                yield from self._record("ramp-down", 1, [(0.5, 0.0), (o.hold_s, top)],
                                        ramp=(top, bottom), rest_after=True)
            if not self._is_done("ramp-up"):
                yield from self._record("ramp-up", 1, [(0.5, bottom)], ramp=(bottom, top),
                                        rest_after=False)
        self.ctx.stop_motor()
        yield from self._fit()
        yield from self._save()
        self._finish()

    def _standstill(self) -> Steps:
        """0 V until no edge came for ``standstill_s`` (the records start from rest)."""
        yield from self._wait_at_rest(self.options.standstill_s,
                                      Msg("motor at 0 V: waiting for the shaft to rest"))

    def _record(self, key: str, rep: int, plan: list[tuple[float, float]], *,
                ramp: tuple[float, float] | None = None, rest_after: bool) -> Steps:
        """Run ``plan`` [(hold_s, voltage_v)], then the ramp (from, to) at the ramp rate,
        then (``rest_after``) 0 V until the shaft rests; commit the record."""
        o = self.options
        yield from self._standstill()
        rec = Recorder()
        label = _RECORD_LABELS[key] if key != "steps" else Msg("steps #{repetition}",
                                                                repetition=rep)
        t_plan = sum(h for h, _ in plan)
        ramp_s = 0.0 if ramp is None else abs(ramp[1] - ramp[0]) / o.ramp_rate_v_s
        rest_since: float | None = None  # set when the plan ends: the 0 V rest runs
        first_edge_s: float | None = None
        while True:
            t = rec.fresh(self.ctx)
            if t is None:
                yield
                continue
            if key == "ramp-up" and first_edge_s is None and rec.edge_t_s:
                first_edge_s = t
            if t < t_plan:
                acc, volts = 0.0, plan[-1][1]
                for hold, vv in plan:
                    if t < acc + hold:
                        volts = vv
                        break
                    acc += hold
                self._set_step(Msg("{record}: {voltage_v:.2f} V", record=label,
                                   voltage_v=volts))
            elif ramp is not None and t < t_plan + ramp_s and (
                    first_edge_s is None or t < first_edge_s + 2.0):
                a, b = ramp
                volts = a + (b - a) * (t - t_plan) / ramp_s
                self._set_step(Msg("{record}: ramp {from_v:.2f} -> {to_v:.2f} V",
                                   record=label, from_v=a, to_v=b))
            elif ramp is not None and key == "ramp-down" and t < t_plan + ramp_s + o.hold_s:
                volts = ramp[1]  # hold the bottom: the shaft must stop there
            else:
                volts = 0.0
                if not rest_after:
                    break
                if rest_since is None:
                    rest_since = t
                    self._set_step(Msg("{record}: 0 V, shaft coming to rest", record=label))
                if rec.edge_t_s and rec.edge_t_s[-1] > rest_since:
                    rest_since = rec.edge_t_s[-1]
                if t - rest_since >= o.standstill_s:
                    break
            rec.command(t, volts)
            self.ctx.command_voltage(volts)
            yield
        self.ctx.stop_motor()
        data = rec.to_dict()
        self._check_record(key, data, t_plan + ramp_s)
        self._commit(key, rep, {"type": key, **data})

    def _check_record(self, key: str, data: dict[str, Any], ramp_end_s: float) -> None:
        """Fail (naming the option to change) when a record cannot carry its fit."""
        edges = data["edge_t_s"]
        if key == "ramp-up" and not edges:
            raise ProcedureFailed(Msg("ramp-up: the motor never started up to the stop voltage "
                                      "+ ramp_above_v; raise ramp_above_v"))
        if key == "ramp-down":
            # The shaft coasts less than a quarter turn after the crossing: more than one
            # edge a second after the ramp's end means it kept turning at the bottom.
            late = [t for t in edges if t > ramp_end_s + 1.0]
            if len(edges) < 2:
                raise ProcedureFailed(Msg("ramp-down: the motor did not turn at the ramp's "
                                          "top; raise ramp_above_v"))
            if len(late) > 1:
                raise ProcedureFailed(Msg("ramp-down: the shaft still turned at the ramp's "
                                          "bottom; raise ramp_below_v"))
        if key == "steps" and len(edges) < 9:
            raise ProcedureFailed(Msg("steps: only {edges_len} shaft edges were seen; is the "
                                      "motor turning?",
                                      edges_len=len(edges)))

    def _fit(self) -> Steps:
        points = {(f"{k}:{r}" if k == "steps" else k): d for (k, r), d in self._done.items()}
        on_v = self.ctx.calibration.stop_voltage_v + 0.5 * STEP_MARGIN_V
        self._set_step(Msg("fitting the model"))
        req = self.ctx.compute(lambda: fit_granular(points, on_v))
        while not req.done:
            yield
        if req.error is not None:
            raise ProcedureFailed(Msg("the fit failed: {error}", error=req.error))
        self._model = req.value

    def _save(self) -> Steps:
        m = self._model
        assert m is not None
        problems: list[str] = [] if m["r2"] >= self.options.r2_min else [
            Msg("R² {r2:.5f} is below the required {r2_min:g}", r2=m["r2"],
                r2_min=self.options.r2_min)]
        if m["rig"] == "liquid":
            coefficients = {k: m[k] for k in ("rig", "gain", "lag_s", "delay_s")}
            data = {"ci": m["ci"], "r2": m["r2"], "samples": m["samples"],
                    "residual_rms_m3_h": m["residual_rms_m3_h"],
                    "residuals_m3_h": m["residuals_m3_h"]}
            self._saved = yield from save_and_activate_plant(self, coefficients, data,
                                                             m["r2"], problems, m["ci"])
            return
        coefficients = {"gain_rpm_per_v": m["gain"],
                        **{k: m[k] for k in ("rig", "offset_rpm", "lag_s", "dead_zone_v",
                                             "start_voltage_v", "delay_s")}}
        data = {"ci": m["ci"], "r2": m["r2"], "residual_rms_rpm": m["residual_rms_rpm"],
                "intervals": m["intervals"], "residuals_rpm": m["residuals_rpm"]}
        self._saved = yield from save_and_activate_plant(self, coefficients, data, m["r2"],
                                                         problems,
                                                         {**m["ci"], "gain_rpm_per_v":
                                                          m["ci"]["gain"]})
