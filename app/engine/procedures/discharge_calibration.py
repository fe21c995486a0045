"""``calibrate-discharge``: the q(n, L) regression (G4) from timed catches.

Grid: shaft speeds (default the paper's test points 11, 19, 27, 35, 43, 50 r/min) x gate
widths (default 10, 20, 30 mm), gate-major so the gate changes as rarely as possible.
A gate change stops the motor and asks the operator to set the gate and confirm (on the
simulated bench too; see ``Procedure._set_gate``). Each point
is a timed catch (default 60 s, edge-aligned, see ``catch``) at the closed-loop speed
target, then the weight (scale or typed); flow [g/min] = weighed mass / catch minutes.

The regressor is the *measured* mean shaft speed of the catch (G5 count over the
edge-aligned window), not the target: it is what G4 relates the flow to. The fit
(``fit_discharge``) reports R², coefficient standard errors and residuals; saving needs
an override when R² < ``r2_min`` or a point is an outlier (|externally studentised
residual| > threshold and |residual| > ``outlier_min_g_min``). Saved as a new calibration version,
activated after a confirmed diff.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from app.bounds import bounded
from app.engine.procedures import _options as opt
from app.engine.procedures._text import joined
from app.engine.procedures.base import ProcedureContext, ProcedureFailed, Steps
from app.engine.procedures.calibration_save import (
    DISCHARGE_KIND,
    apply_coefficients,
    fit_plot,
    flag_outliers,
    save_and_activate,
)
from app.engine.procedures.catch import CatchOptions, catch_and_weigh
from app.engine.procedures.procedure import Procedure
from control.calibration import DischargeFit, OutOfRange, fit_discharge
from control.text import Msg

__all__ = ["CalibrateDischarge", "CalibrateDischargeOptions", "summarize_discharge"]


@dataclass(frozen=True)
class CalibrateDischargeOptions(CatchOptions):
    """Options of ``calibrate-discharge`` (plus the catch options); units in the names."""

    speeds_rpm: tuple[float, ...] = bounded((11.0, 19.0, 27.0, 35.0, 43.0, 50.0), 0.1, 1000.0, "r/min")
    gates_mm: tuple[float, ...] = bounded((10.0, 20.0, 30.0), 1.0, 100.0, "mm")
    r2_min: float = bounded(0.995, 0.0, 1.0)
    outlier_threshold: float = bounded(2.5, 1.0, 10.0)
    outlier_min_g_min: float = bounded(10.0, 0.0, 10000.0, "g/min")
    compare_at_flow_g_min: float = bounded(719.0, 1.0, 100000.0, "g/min")

    def __post_init__(self) -> None:
        super().__post_init__()
        opt.check_bounded(self)
        opt.set_field(self, "speeds_rpm", opt.bounded_numbers(self, "speeds_rpm", min_len=2))
        opt.set_field(self, "gates_mm", opt.bounded_numbers(self, "gates_mm", min_len=2))


def _key(gate_mm: float, speed_rpm: float) -> str:
    return f"q:L{gate_mm:g}:n{speed_rpm:g}"


def summarize_discharge(points: list[dict[str, Any]], options: CalibrateDischargeOptions
                        ) -> tuple[dict[str, Any], DischargeFit | None, list[str]]:
    """Summary dict, fit (None if not computable) and fit problems from stored points.

    Keys: ``intercept`` [g/min], ``coef_n`` [g/min per r/min], ``coef_l`` [g/min per mm],
    ``r2``, ``std_errors`` {intercept, coef_n, coef_l}, ``points`` (gate_mm, speed_rpm,
    flow_g_min, fitted_g_min, residual_g_min, outlier), ``residuals``, ``outliers``
    (their point keys), ``r2_min``, ``problems``.
    """
    pts = [p for p in points if p.get("type") == "discharge"]
    fit = None
    problems: list[str] = []
    try:
        fit = fit_discharge([p["speed_rpm"] for p in pts], [p["gate_mm"] for p in pts],
                            [p["flow_g_min"] for p in pts],
                            outlier_threshold=options.outlier_threshold)
    except ValueError as exc:
        problems.append(Msg("fit impossible: {exc}", exc=exc))
    rows, outliers = [], []
    flags = (flag_outliers(fit.fit, options.outlier_threshold, options.outlier_min_g_min)[1]
             if fit is not None and fit.fit is not None else [])
    for i, p in enumerate(pts):
        row = {"gate_mm": p["gate_mm"], "speed_rpm": p["speed_rpm"],
               "flow_g_min": p["flow_g_min"], "fitted_g_min": None, "residual_g_min": None,
               "outlier": False}
        if fit is not None and fit.fit is not None:
            resid = fit.fit.residuals[i]
            flagged = flags[i]
            row.update(fitted_g_min=p["flow_g_min"] - resid, residual_g_min=resid,
                       outlier=flagged)
            if flagged:
                outliers.append(_key(p["gate_mm"], p["speed_target_rpm"]))
        rows.append(row)
    if fit is not None:
        if fit.r2 < options.r2_min:
            problems.append(Msg("R² {r2:.5f} is below the required {r2_min:g}", r2=fit.r2,
                                r2_min=options.r2_min))
        if outliers:
            problems.append(Msg("outlier(s) at {points}", points=", ".join(outliers)))
    se = fit.fit.std_errors if fit is not None and fit.fit is not None else None
    return ({"intercept": fit.c0_g_min if fit else None,
             "coef_n": fit.cn_g_min_per_rpm if fit else None,
             "coef_l": fit.cl_g_min_per_mm if fit else None,
             "r2": fit.r2 if fit else None,
             "std_errors": ({"intercept": se[0], "coef_n": se[1], "coef_l": se[2]}
                            if se else None),
             "points": rows,
             "residuals": [r["residual_g_min"] for r in rows if r["residual_g_min"] is not None],
             "outliers": outliers, "r2_min": options.r2_min, "problems": problems},
            fit, problems)


class CalibrateDischarge(Procedure):
    """G4 calibration from a speed x gate grid of catches (see the module doc).

    ``CalibrateDischarge(store, run_id, options=None)``; ``None`` resumes the run's options.
    """

    name = "calibrate-discharge"
    options_type = CalibrateDischargeOptions
    options: CalibrateDischargeOptions

    def _grid(self) -> list[tuple[float, float]]:
        return [(g, n) for g in self.options.gates_mm for n in self.options.speeds_rpm]

    def _expected(self) -> list[tuple[str, int]]:
        return [(_key(g, n), 1) for g, n in self._grid()]

    def _check(self, ctx: ProcedureContext) -> None:
        for n in self.options.speeds_rpm:
            try:
                ctx.calibration.check_reachable_speed(
                    n, what=Msg("speeds_rpm value {speed_rpm:g} r/min", speed_rpm=n))
            except OutOfRange as exc:
                raise ValueError(Msg("speeds_rpm: {exc}", exc=exc)) from None

    def summary(self) -> dict[str, Any]:
        return {**summarize_discharge(self.points, self.options)[0], **self._saved}

    def passed(self) -> bool:
        _, fit, problems = summarize_discharge(self.points, self.options)
        return fit is not None and not problems

    def _steps(self) -> Steps:
        grid = self._grid()
        todo = [(i, g, n) for i, (g, n) in enumerate(grid) if not self._is_done(_key(g, n))]
        replace = False
        while True:
            last_target: float | None = None
            for i, gate, speed in todo:
                if gate != self.ctx.machine.gate_mm:
                    yield from self._set_gate(gate)
                    last_target = None
                yield from self._point(i, len(grid), gate, speed, speed != last_target,
                                       replace)
                last_target = speed
            self.ctx.stop_motor()
            repeat = yield from self._save()
            if not repeat:
                break
            # the operator chose to catch and weigh the outliers again, not to override
            todo = [(i, g, n) for i, (g, n) in enumerate(grid) if _key(g, n) in repeat]
            replace = True
            self._emit("warning", Msg("repeating {points}", points=", ".join(repeat)))
        self._finish()

    def _point(self, i: int, total: int, gate: float, speed: float, settle: bool,
               replace: bool) -> Steps:
        """Catch and weigh grid point ``i`` (``replace``: a repeat of a stored one)."""

        def command() -> None:
            self.ctx.command_speed_rpm(speed)

        def build(result: Any, check: Any) -> dict[str, Any]:
            return {"type": "discharge", "gate_mm": gate, "speed_target_rpm": speed,
                    "flow_g_min": check.mass_g / (result.catch_s / 60.0)}

        def expected(result: Any) -> float | None:
            cal = self.ctx.calibration
            return cal.flow_for_speed_g_min(result.speed_rpm, gate) * result.catch_s / 60.0

        yield from catch_and_weigh(
            self, key=_key(gate, speed), repetition=1, what=Msg("point {point}/{total} "
            "({speed_rpm:g} r/min, gate {gate_mm:g} mm)", point=i + 1, total=total,
                                                        speed_rpm=speed, gate_mm=gate), command=command, target_rpm=speed,
            options=self.options, settle=settle, expected_g=expected, build=build,
            replace=replace)

    def _save(self) -> Steps:
        """Fit, then save (override, activate); returns the point keys to repeat when
        the operator chose that for the outliers, else ``None``."""
        summary, fit, problems = summarize_discharge(self.points, self.options)
        if fit is None:
            raise ProcedureFailed(joined(problems))
        coefficients = {"c0_g_min": fit.c0_g_min, "cn_g_min_per_rpm": fit.cn_g_min_per_rpm,
                        "cl_g_min_per_mm": fit.cl_g_min_per_mm, "r2": fit.r2}
        cal = self.ctx.calibration
        try:
            new = apply_coefficients(cal, DISCHARGE_KIND, coefficients)
        except ValueError as exc:
            raise ProcedureFailed(Msg("the new discharge calibration is not usable: {exc}",
                                      exc=exc)) from None
        data = {"points": self.points, "residuals": summary["residuals"],
                "std_errors": summary["std_errors"], "outliers": summary["outliers"],
                "problems": problems}
        saved = yield from save_and_activate(
            self, kind=DISCHARGE_KIND, coefficients=coefficients, data=data, r2=fit.r2,
            problems=problems, new=new, at_flow_g_min=self.options.compare_at_flow_g_min,
            gate_mm=self._configured_gate_mm(),
            plot=fit_plot(summary["points"], x=("speed_rpm", Msg("shaft speed n"), "r/min"),
                          y=("flow_g_min", Msg("discharge q"), "g/min"), fitted="fitted_g_min",
                          residual="residual_g_min", r2=fit.r2,
                          group=("gate_mm", Msg("gate L"), "mm")),
            repeatable=list(summary["outliers"]))
        if "repeat" in saved:
            return list(saved["repeat"])
        self._saved = saved
        return None
