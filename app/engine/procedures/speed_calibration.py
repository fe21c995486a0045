"""``calibrate-speed``: the n(Vc) regression (G3) and the motor's stop threshold.

Steps: for each control voltage (default G Table 1, 5.0 down to 1.5 V) hold it open
loop until the shaft speed is steady (±1 % over max(3 s, 2 edge periods), timeout 30 s:
the point is then flagged ``settled: false``), then measure. Speed (decision): the mean
of the Hall **edge periods** over a window of at least ``measure_s`` and
``measure_min_edges`` edges (harmonic mean of the fresh edge-period speeds, exact to the
PLC's 0.1 ms edge timing); the G5 pulse count over the same window (resolution
``15 / t`` r/min) is stored beside it as a cross-check. With
``speed_source="tachometer"`` the operator types the reading instead (Hall kept too).

Then the stop search: descend from ``stop_search_start_v`` in ``stop_search_step_v``
steps; at each, wait ``stop_settle_s`` and watch ``stop_timeout_s`` for a pulse; the
stop voltage is the lowest voltage that still turned the motor (running down from
above, i.e. the keep-turning threshold the controller needs). The fit
(``fit_speed_voltage``, points with a non-zero speed) needs an override with a reason
when R² < ``r2_min`` or a point is an outlier: |externally studentised residual| >
threshold *and* |residual| > ``outlier_min_rpm`` (see ``calibration_save.flag_outliers``).
The result is saved as a new calibration version and activated only after a confirmed
diff.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from app.bounds import bounded
from app.engine.procedures import _options as opt
from app.engine.procedures._text import joined
from app.engine.procedures.base import InputRequest, ProcedureContext, ProcedureFailed, Steps
from app.engine.procedures.calibration_save import (
    SPEED_KIND,
    apply_coefficients,
    fit_plot,
    flag_outliers,
    save_and_activate,
)
from app.engine.procedures.measure import PulseWindow, SettleDetector
from app.engine.procedures.procedure import Procedure
from control.calibration import G_TABLE1_VOLTAGE_V, SpeedFit, fit_speed_voltage
from control.text import Msg

__all__ = ["CalibrateSpeed", "CalibrateSpeedOptions", "summarize_speed"]


@dataclass(frozen=True)
class CalibrateSpeedOptions(opt.ProcedureOptions):
    """Options of ``calibrate-speed``; units in the names (V, s, %, r/min)."""

    voltages_v: tuple[float, ...] = bounded(tuple(float(x) for x in G_TABLE1_VOLTAGE_V),
                                            0.1, 10.0, "V")
    speed_source: Literal["hall", "tachometer"] = "hall"
    settle_band_pct: float = bounded(1.0, 0.1, 20.0, "%")
    settle_window_s: float = bounded(3.0, 0.5, 60.0, "s")
    settle_min_s: float = bounded(2.0, 0.0, 60.0, "s")
    #: At least settle_min_s (checked in __post_init__).
    settle_timeout_s: float = bounded(30.0, 1.0, 600.0, "s")
    measure_s: float = bounded(10.0, 1.0, 600.0, "s")
    measure_min_edges: int = bounded(3, 1, 1000, integer=True)
    #: At least measure_s (checked in __post_init__).
    measure_max_s: float = bounded(60.0, 1.0, 3600.0, "s")
    r2_min: float = bounded(0.995, 0.0, 1.0)
    outlier_threshold: float = bounded(2.5, 1.0, 10.0)
    outlier_min_rpm: float = bounded(0.5, 0.0, 100.0, "r/min")
    stop_search: bool = True
    stop_search_start_v: float = bounded(1.8, 0.1, 10.0, "V")
    stop_search_step_v: float = bounded(0.05, 0.005, 1.0, "V")
    #: At most stop_search_start_v (checked in __post_init__).
    stop_search_floor_v: float = bounded(0.5, 0.0, 10.0, "V")
    stop_settle_s: float = bounded(3.0, 0.0, 60.0, "s")
    stop_timeout_s: float = bounded(10.0, 0.5, 600.0, "s")
    #: Per-motor flow [g/min] at which the activation diff shows what the change means.
    compare_at_flow_g_min: float = bounded(719.0, 1.0, 100000.0, "g/min")

    def __post_init__(self) -> None:
        opt.check_bounded(self)
        opt.set_field(self, "voltages_v", opt.bounded_numbers(self, "voltages_v", min_len=3))
        opt.one_of("speed_source", self.speed_source, ("hall", "tachometer"))
        opt.number("settle_timeout_s", self.settle_timeout_s, max(1.0, self.settle_min_s),
                   600.0, "s")
        opt.number("measure_max_s", self.measure_max_s, self.measure_s, 3600.0, "s")
        if not isinstance(self.stop_search, bool):
            raise ValueError(Msg("stop_search must be true or false, got {stop_search!r}",
                                 stop_search=self.stop_search))
        opt.number("stop_search_floor_v", self.stop_search_floor_v, 0.0,
                   self.stop_search_start_v, "V")

    def ladder_v(self) -> list[float]:
        """Stop-search voltages [V], descending from the start to the floor."""
        n = int((self.stop_search_start_v - self.stop_search_floor_v)
                / self.stop_search_step_v + 1e-9)
        return [round(self.stop_search_start_v - k * self.stop_search_step_v, 6)
                for k in range(n + 1)]


def _vc_key(voltage_v: float) -> str:
    return f"vc:{voltage_v:.3f}"


def _stop_key(voltage_v: float) -> str:
    return f"stop:{voltage_v:.3f}"


def summarize_speed(points: list[dict[str, Any]], options: CalibrateSpeedOptions
                    ) -> tuple[dict[str, Any], SpeedFit | None, list[str]]:
    """Summary dict, fit (None if not computable) and fit problems from stored points.

    Summary keys: ``slope`` [r/min/V], ``intercept`` [r/min], ``r2``, ``stop_voltage_v``
    [V] (None without a stop search), ``points`` (voltage_v, speed_rpm, fitted_rpm,
    residual_rpm, outlier, settled, source), ``residuals`` [r/min], ``outliers`` (their
    voltages), ``stop_search`` (voltage_v, turned), ``r2_min``, ``problems``.
    """
    speed = [p for p in points if p.get("type") == "speed"]
    used = [p for p in speed if p["speed_rpm"] > 0.0]
    fit, fitted = None, {}
    problems: list[str] = []
    if len(used) >= 3:
        try:
            fit = fit_speed_voltage([p["voltage_v"] for p in used], [p["speed_rpm"] for p in used],
                                    outlier_threshold=options.outlier_threshold)
        except ValueError as exc:
            problems.append(Msg("fit impossible: {exc}", exc=exc))
    else:
        problems.append(Msg("fit needs >= 3 points with a turning motor, got {points}",
                            points=len(used)))
    outliers: list[float] = []
    if fit is not None and fit.fit is not None:
        _, flags = flag_outliers(fit.fit, options.outlier_threshold, options.outlier_min_rpm)
        for i, p in enumerate(used):
            resid, flagged = fit.fit.residuals[i], flags[i]
            fitted[p["voltage_v"]] = (p["speed_rpm"] - resid, resid, flagged)
            if flagged:
                outliers.append(p["voltage_v"])
        if fit.r2 < options.r2_min:
            problems.append(Msg("R² {r2:.5f} is below the required {r2_min:g}", r2=fit.r2,
                                r2_min=options.r2_min))
        if outliers:
            problems.append(Msg("outlier(s) at {points}",
                                points=", ".join(f"{v:g} V" for v in outliers)))
    rows = []
    for p in speed:
        f = fitted.get(p["voltage_v"])
        rows.append({"voltage_v": p["voltage_v"], "speed_rpm": p["speed_rpm"],
                     "fitted_rpm": f[0] if f else None, "residual_rpm": f[1] if f else None,
                     "outlier": bool(f and f[2]), "settled": p["settled"], "source": p["source"]})
    stops = [p for p in points if p.get("type") == "stop"]
    turned = [p["voltage_v"] for p in stops if p["turned"]]
    return ({"slope": fit.slope_rpm_per_v if fit else None,
             "intercept": fit.intercept_rpm if fit else None,
             "r2": fit.r2 if fit else None,
             "stop_voltage_v": min(turned) if turned else None,
             "points": rows,
             "residuals": [r["residual_rpm"] for r in rows if r["residual_rpm"] is not None],
             "outliers": outliers,
             "stop_search": [{"voltage_v": p["voltage_v"], "turned": p["turned"]} for p in stops],
             "r2_min": options.r2_min, "problems": problems}, fit, problems)


class CalibrateSpeed(Procedure):
    """n(Vc) calibration and stop-threshold search (see the module doc).

    ``CalibrateSpeed(store, run_id, options=None)``; ``options=None`` resumes with the
    run's stored options.
    """

    name = "calibrate-speed"
    options_type = CalibrateSpeedOptions
    options: CalibrateSpeedOptions

    def _expected(self) -> list[tuple[str, int]]:
        keys = [(_vc_key(v), 1) for v in self.options.voltages_v]
        if self.options.stop_search:
            for v in self.options.ladder_v():
                keys.append((_stop_key(v), 1))
                done = self._done.get((_stop_key(v), 1))
                if done is None or not done["turned"]:
                    break
        return keys

    def _check(self, ctx: ProcedureContext) -> None:
        vmax = ctx.calibration.max_voltage_v
        o = self.options
        high = [v for v in o.voltages_v if v > vmax]
        if high:
            raise ValueError(Msg("voltages_v must be within [0.1, {vmax:g}] V (the drive's "
                                 "maximum), got {voltage_v:g} V",
                                 vmax=vmax, voltage_v=high[0]))
        if o.stop_search and o.stop_search_start_v > vmax:
            raise ValueError(Msg("stop_search_start_v must be <= {vmax:g} V, got "
                                 "{stop_search_start_v:g} V",
                                 vmax=vmax, stop_search_start_v=o.stop_search_start_v))

    def summary(self) -> dict[str, Any]:
        s = summarize_speed(self.points, self.options)[0]
        return {**s, **self._saved}

    def passed(self) -> bool:
        _, fit, problems = summarize_speed(self.points, self.options)
        return fit is not None and not problems

    def _steps(self) -> Steps:
        for v in self.options.voltages_v:
            if not self._is_done(_vc_key(v)):
                yield from self._speed_point(v)
        if self.options.stop_search:
            yield from self._stop_search()
        yield from self._save()
        self._finish()

    def _speed_point(self, voltage_v: float) -> Steps:
        o, key, what = self.options, _vc_key(voltage_v), f"{voltage_v:.2f} V"
        self.ctx.command_voltage(voltage_v)
        detector = SettleDetector(o.settle_band_pct, o.settle_window_s)
        t0 = self.ctx.now_s
        timeout = t0 + o.settle_timeout_s
        self._set_step(Msg("{what}: settling", what=what), timeout)
        settled = False
        while True:
            c = self.ctx
            if detector.update(c.now_s, c.shaft_speed_rpm, c.shaft_pulses_total) \
                    and c.now_s - t0 >= o.settle_min_s:
                settled = True
                break
            if c.now_s >= timeout:
                note = Msg("speed not steady within {timeout_s:g} s (flagged unsettled)",
                           timeout_s=o.settle_timeout_s)
                self._emit("warning", Msg("{what}: {note}", what=what, note=note))
                break
            yield
        settle_s = self.ctx.now_s - t0
        window = PulseWindow(self.ctx.now_s, self.ctx.shaft_pulses_total)
        end, hard_end = window.t0_s + o.measure_s, window.t0_s + o.measure_max_s
        self._set_step(Msg("{what}: measuring", what=what), end, 0.5)
        while True:
            yield
            c = self.ctx
            window.update(c.now_s, c.shaft_speed_rpm, c.shaft_pulses_total)
            if (c.now_s >= end and window.edges >= o.measure_min_edges) or c.now_s >= hard_end:
                break
        edge = window.edge_speed_rpm
        hall = edge if edge is not None else window.count_speed_rpm
        base = {"type": "speed", "voltage_v": voltage_v, "hall_speed_rpm": hall,
                "count_speed_rpm": window.count_speed_rpm, "pulses": window.count,
                "edges": window.edges, "window_s": window.elapsed_s,
                "count_resolution_rpm": 15.0 / window.elapsed_s, "settled": settled,
                "settle_s": settle_s, "t_start_s": window.t0_s, "t_end_s": window.t_s}
        if o.speed_source == "hall":
            self._commit(key, 1, {**base, "speed_rpm": hall, "source": "hall"})
            return

        def typed(kind: str, data: Any) -> dict[str, Any]:
            unknown = sorted(set(data) - {"speed_rpm"})
            if unknown:
                raise ValueError(Msg("tachometer input has unknown field {name!r}; allowed: "
                                     "speed_rpm",
                                     name=unknown[0]))
            n = opt.typed_number("speed_rpm", data.get("speed_rpm"), 0.0, 1000.0, "r/min")
            return self._commit(key, 1, {**base, "speed_rpm": n, "source": "tachometer"})

        self._set_step(Msg("{what}: type the tachometer reading", what=what))
        yield from self._ask(InputRequest(
            ("tachometer",), Msg("{what}: read the shaft speed with the tachometer and type "
                                 "it (Hall says {hall_rpm:.2f} r/min)", what=what, hall_rpm=hall),
            True, key, 1), typed)

    def _stop_search(self) -> Steps:
        o = self.options
        spun_up = False
        for i, v in enumerate(o.ladder_v()):
            key = _stop_key(v)
            done = self._done.get((key, 1))
            if done is not None:
                if not done["turned"]:
                    return
                continue
            if i > 0 and not spun_up:
                # Resuming mid-search from rest: run down from the start voltage again so
                # the remaining steps approach the threshold from a turning motor.
                self.ctx.command_voltage(o.stop_search_start_v)
                yield from self._wait(o.stop_settle_s,
                                      Msg("stop search: spinning up to resume"))
            spun_up = True
            self.ctx.command_voltage(v)
            yield from self._wait(o.stop_settle_s,
                                  Msg("stop search {voltage_v:.2f} V: settling", voltage_v=v))
            p0, t0 = self.ctx.shaft_pulses_total, self.ctx.now_s
            end = t0 + o.stop_timeout_s
            self._set_step(Msg("stop search {voltage_v:.2f} V: watching for a pulse",
                               voltage_v=v), end)
            turned = False
            while self.ctx.now_s < end - 1e-9:
                yield
                if self.ctx.shaft_pulses_total > p0:
                    turned = True
                    break
            self._commit(key, 1, {"type": "stop", "voltage_v": v, "turned": turned,
                                  "pulses": self.ctx.shaft_pulses_total - p0,
                                  "watch_s": self.ctx.now_s - t0})
            if not turned:
                if i == 0:
                    raise ProcedureFailed(
                        Msg("the motor does not turn at stop_search_start_v = {voltage_v:g} V: "
                            "check the drive or raise stop_search_start_v",
                            voltage_v=v))
                return
        self._emit("warning", Msg("the motor still turns at stop_search_floor_v = "
                                  "{floor_v:g} V; stop voltage set to the floor",
                                  floor_v=o.stop_search_floor_v))

    def _save(self) -> Steps:
        summary, fit, problems = summarize_speed(self.points, self.options)
        self.ctx.stop_motor()
        if fit is None:
            raise ProcedureFailed(joined(problems))
        cal = self.ctx.calibration
        stop = summary["stop_voltage_v"] if self.options.stop_search else cal.stop_voltage_v
        coefficients = {"slope_rpm_per_v": fit.slope_rpm_per_v,
                        "intercept_rpm": fit.intercept_rpm, "r2": fit.r2,
                        "stop_voltage_v": stop}
        try:
            new = apply_coefficients(cal, SPEED_KIND, coefficients)
        except ValueError as exc:
            raise ProcedureFailed(Msg("the new speed calibration is not usable: {exc}", exc=exc)) from None
        lf = fit.fit
        data = {"points": self.points, "residuals": summary["residuals"],
                "std_errors": list(lf.std_errors) if lf else None,
                "outliers": summary["outliers"], "problems": problems}
        self._saved = yield from save_and_activate(
            self, kind=SPEED_KIND, coefficients=coefficients, data=data, r2=fit.r2,
            problems=problems, new=new, at_flow_g_min=self.options.compare_at_flow_g_min,
            gate_mm=self._configured_gate_mm(),
            plot=fit_plot(summary["points"], x=("voltage_v", Msg("control voltage Vc"), "V"),
                          y=("speed_rpm", Msg("shaft speed n"), "r/min"), fitted="fitted_rpm",
                          residual="residual_rpm", r2=fit.r2))
