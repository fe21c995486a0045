"""Activate requests as the calibration procedures send them (``proposed`` = the diff
with its ``fit``), built with the engine's own summary, diff and fit functions from fixed
points: a speed fit with one outlier, a discharge fit over three gates; a fake link
showing the calibration waiting for one; a constant-speed ``point`` event."""

from __future__ import annotations

from typing import Any

from app.engine.procedures import CalibrateDischargeOptions, CalibrateSpeedOptions
from app.engine.procedures.calibration_save import apply_coefficients, calibration_diff, fit_plot
from app.engine.procedures.discharge_calibration import summarize_discharge
from app.engine.procedures.speed_calibration import summarize_speed
from control.calibration import PAPER_CALIBRATION
from tests.app.tui.procedure_fakes import EXPECTED_G, RUN_ID, ProcedureFakeLink, procedure_info

#: Measured minus 15.47 Vc - 20.3 [r/min] at 5.0 ... 1.5 V; the 3 V point is 2.4 off.
SPEED_NOISE = (0.31, -0.22, 0.12, -0.35, 2.4, 0.05, -0.18, 0.27)
#: Measured minus 1.02 x the paper's G4 [g/min], gate-major (10, 20, 30 mm) x 6 speeds.
DISCHARGE_NOISE = (4.1, -3.2, 6.0, -5.5, 2.2, -1.0, -2.7, 3.9, -6.4, 1.8, 5.2, -0.6,
                   3.0, -4.4, 0.9, 6.7, -3.8, -1.5)


def _request(version: int, diff: dict[str, Any]) -> dict[str, Any]:
    diff["version"] = version
    return {"accepts": ["activate"], "prompt": f"Calibration saved as version {version} "
            "(not active). Compare old and new, then activate it or keep the current one",
            "required": True, "point_key": None, "repetition": None, "expected_g": None,
            "proposed": diff}


def speed_request() -> dict[str, Any]:
    options = CalibrateSpeedOptions(stop_search=False)
    points = [{"type": "speed", "voltage_v": v, "speed_rpm": 15.47 * v - 20.3 + e,
               "settled": True, "source": "hall"}
              for v, e in zip(options.voltages_v, SPEED_NOISE, strict=True)]
    summary, fit, _ = summarize_speed(points, options)
    assert fit is not None
    new = apply_coefficients(PAPER_CALIBRATION, "speed", {
        "slope_rpm_per_v": fit.slope_rpm_per_v, "intercept_rpm": fit.intercept_rpm,
        "r2": fit.r2, "stop_voltage_v": PAPER_CALIBRATION.stop_voltage_v})
    diff = calibration_diff(PAPER_CALIBRATION, new, 719.0, 10.0)
    diff["fit"] = fit_plot(summary["points"], x=("voltage_v", "control voltage Vc", "V"),
                           y=("speed_rpm", "shaft speed n", "r/min"), fitted="fitted_rpm",
                           residual="residual_rpm", r2=fit.r2)
    return _request(5, diff)


def discharge_request() -> dict[str, Any]:
    options = CalibrateDischargeOptions()
    g4 = PAPER_CALIBRATION.discharge
    grid = [(g, n) for g in options.gates_mm for n in options.speeds_rpm]
    points = [{"type": "discharge", "gate_mm": g, "speed_target_rpm": n, "speed_rpm": n,
               "flow_g_min": 1.02 * (g4.c0_g_min + g4.cn_g_min_per_rpm * n
                                     + g4.cl_g_min_per_mm * g) + e}
              for (g, n), e in zip(grid, DISCHARGE_NOISE, strict=True)]
    summary, fit, _ = summarize_discharge(points, options)
    assert fit is not None
    new = apply_coefficients(PAPER_CALIBRATION, "discharge", {
        "c0_g_min": fit.c0_g_min, "cn_g_min_per_rpm": fit.cn_g_min_per_rpm,
        "cl_g_min_per_mm": fit.cl_g_min_per_mm, "r2": fit.r2})
    diff = calibration_diff(PAPER_CALIBRATION, new, 719.0, 10.0)
    diff["fit"] = fit_plot(summary["points"], x=("speed_rpm", "shaft speed n", "r/min"),
                           y=("flow_g_min", "discharge q", "g/min"), fitted="fitted_g_min",
                           residual="residual_g_min", r2=fit.r2,
                           group=("gate_mm", "gate L", "mm"))
    return _request(6, diff)


def calibration_link(request: dict[str, Any]) -> ProcedureFakeLink:
    """A fake link whose telemetry shows the calibration waiting for ``request``."""
    version = request["proposed"]["version"]
    name = "calibrate-discharge" if request["proposed"]["fit"].get("group") else \
        "calibrate-speed"
    return ProcedureFakeLink(request, info=procedure_info(
        request, name=name, step=f"calibration version {version} saved: activate it?",
        points_done=1, points_total=1, fraction=1.0))


def point_event(repetition: int, theta: float) -> dict[str, Any]:
    """The ``procedure`` event of a constant-speed point with ``theta`` [%]."""
    weighed = EXPECTED_G * (2.0 - theta / 100.0)  # θ = (1 - |G1 - G2| / G2) 100
    return {"run_id": RUN_ID, "procedure": "constant-speed", "kind": "point",
            "state": "running", "message": f"point #{repetition} stored", "data": {
                "point_key": "cs:v3:q719", "repetition": repetition, "data": {
                    "type": "constant_speed", "speed_kmh": 3.0, "target_g_min": 719.0,
                    "weighed_g": weighed, "expected_g": EXPECTED_G, "theta_pct": theta,
                    "weight_source": "typed"}}}
