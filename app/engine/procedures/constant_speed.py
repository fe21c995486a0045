"""``constant-speed``: the constant-speed bench test (G §5.2), precision θ (G17).

The controller runs in auto mode with a fixed simulated ground speed (default 1-6 km/h)
fed to it; for each per-motor target flow (default 251, 719, 1110 g/min) the target rate
is chosen so that G2 gives that flow at that speed:
``Q = 0.6 * q * N / (k_v * V * B * N)`` (``control.rates.rate_kg_ha`` with the total flow
``q * N``), i.e. the rate falls as the speed rises and the flow stays ``q``. Gate 10 mm.
Each run is a timed catch (default 60 s exactly: no edge alignment, the Hall count plays
no part here) then the weight; ``θ = (1 - |G1 - G2| / G2) * 100`` with G1 the weighed
mass and G2 = target × catch minutes.

Order: target-major, then speed, then repetition (default 3); settling only when the
setting changes. Statistics (decision): per setting (speed, target) the mean, SD and CV
of the discharge rate (weighed / catch minutes, i.e. the mass of a 1-min catch) over the
repetitions -- the "stability of the total discharge" NY/T 1003 judges; ``cv_pct`` in the
summary is the largest of them (the worst setting decides). Pass: every θ >=
``theta_min_pct`` (95 %) and every setting's CV <= ``cv_max_pct`` (7.8 %, the NY/T 1003
default, editable) with at least ``min_repetitions`` runs (``control.accuracy``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from app.bounds import bounded
from app.engine.procedures import _options as opt
from app.engine.procedures.base import ProcedureContext, Steps
from app.engine.procedures.catch import CatchOptions, CatchResult, catch_and_weigh
from app.engine.procedures.procedure import Procedure
from control.accuracy import AccuracyLimits, evaluate, repetition_stats
from control.calibration import OutOfRange
from control.rates import rate_kg_ha
from control.text import Msg

__all__ = ["ConstantSpeed", "ConstantSpeedOptions", "summarize_constant_speed"]


@dataclass(frozen=True)
class ConstantSpeedOptions(CatchOptions):
    """Options of ``constant-speed`` (plus the catch options); units in the names.

    ``cv_max_pct`` 7.8 % is the NY/T 1003 default; ``theta_min_pct`` 95 % ours.
    """

    speeds_kmh: tuple[float, ...] = bounded((1.0, 2.0, 3.0, 4.0, 5.0, 6.0), 0.1, 30.0, "km/h")
    targets_g_min: tuple[float, ...] = bounded((251.0, 719.0, 1110.0), 1.0, 100000.0, "g/min")
    gate_mm: float = bounded(10.0, 1.0, 100.0, "mm")
    repetitions: int = bounded(3, 1, 100, integer=True)
    theta_min_pct: float = bounded(95.0, 0.0, 100.0, "%")
    cv_max_pct: float = bounded(7.8, 0.0, 100.0, "%")
    min_repetitions: int = bounded(2, 1, 100, integer=True)
    align_to_edges: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        opt.check_bounded(self)
        opt.set_field(self, "speeds_kmh", opt.bounded_numbers(self, "speeds_kmh"))
        opt.set_field(self, "targets_g_min", opt.bounded_numbers(self, "targets_g_min"))

    def limits(self) -> AccuracyLimits:
        return AccuracyLimits(self.theta_min_pct, self.cv_max_pct, self.min_repetitions)

    def settings(self) -> list[tuple[float, float]]:
        """(target g/min, speed km/h) pairs in run order."""
        return [(q, v) for q in self.targets_g_min for v in self.speeds_kmh]


def _key(speed_kmh: float, target_g_min: float) -> str:
    return f"cs:v{speed_kmh:g}:q{target_g_min:g}"


def summarize_constant_speed(points: list[dict[str, Any]], options: ConstantSpeedOptions
                             ) -> dict[str, Any]:
    """Keys: ``points`` [{speed_kmh, target_g, weighed_g, theta_pct, repetition}],
    ``theta_mean_pct``, ``theta_min_pct``, ``theta_max_pct``, ``cv_pct`` (worst setting),
    ``settings`` [{speed_kmh, target_g_min, n, mean_g_min, sd_g_min, cv_pct,
    theta_mean_pct}], ``passed``, ``reasons``, ``limits`` (None statistics without points)."""
    pts = [p for p in points if p.get("type") == "constant_speed"]
    rows = [{"speed_kmh": p["speed_kmh"], "target_g_min": p["target_g_min"],
             "target_g": p["target_g"], "weighed_g": p["weighed_g"],
             "theta_pct": p["theta_pct"], "repetition": p["repetition"]} for p in pts]
    thetas = [p["theta_pct"] for p in pts]
    limits = options.limits()
    settings, reasons, worst_cv = [], [], None
    for q, v in options.settings():
        runs = [p for p in pts if p["speed_kmh"] == v and p["target_g_min"] == q]
        if not runs:
            continue
        stats = repetition_stats([p["flow_g_min"] for p in runs])
        th = [p["theta_pct"] for p in runs]
        settings.append({"speed_kmh": v, "target_g_min": q, "n": stats.n,
                         "mean_g_min": stats.mean, "sd_g_min": stats.sd, "cv_pct": stats.cv_pct,
                         "theta_mean_pct": sum(th) / len(th)})
        worst_cv = stats.cv_pct if worst_cv is None else max(worst_cv, stats.cv_pct)
        ok, why = evaluate(th, limits, masses_g=[p["flow_g_min"] for p in runs])
        reasons += [Msg("{speed_kmh:g} km/h, {target_g_min:g} g/min: {reason}",
                        speed_kmh=v, target_g_min=q, reason=r) for r in why]
    expected = len(options.settings()) * options.repetitions
    if len(pts) < expected:
        reasons.append(Msg("{missing} of {expected} run(s) missing",
                           missing=expected - len(pts), expected=expected))
    return {"points": rows,
            "theta_mean_pct": sum(thetas) / len(thetas) if thetas else None,
            "theta_min_pct": min(thetas) if thetas else None,
            "theta_max_pct": max(thetas) if thetas else None,
            "cv_pct": worst_cv, "settings": settings, "passed": not reasons and bool(pts),
            "reasons": reasons,
            "limits": {"theta_min_pct": limits.theta_min_pct, "cv_max_pct": limits.cv_max_pct,
                       "cv_max_source": Msg("NY/T 1003 default (editable)"),
                       "min_repetitions": limits.min_repetitions}}


class ConstantSpeed(Procedure):
    """Constant-speed bench test (see the module doc).

    ``ConstantSpeed(store, run_id, options=None)``; ``None`` resumes the run's options.
    """

    name = "constant-speed"
    options_type = ConstantSpeedOptions
    options: ConstantSpeedOptions

    def _expected(self) -> list[tuple[str, int]]:
        return [(_key(v, q), r) for q, v in self.options.settings()
                for r in range(1, self.options.repetitions + 1)]

    def _check(self, ctx: ProcedureContext) -> None:
        o = self.options
        slow = [v for v in o.speeds_kmh if v < ctx.machine.min_speed_kmh]
        if slow:  # auto mode stops the meter below the machine's minimum speed
            raise ValueError(Msg("speeds_kmh values must be >= machine.min_speed_kmh = "
                                 "{min_speed_kmh:g} km/h, got {speed_kmh:g} km/h",
                                 min_speed_kmh=ctx.machine.min_speed_kmh, speed_kmh=slow[0]))
        for q in o.targets_g_min:
            try:
                ctx.calibration.check_reachable_flow(q, o.gate_mm, motors=ctx.machine.motors)
            except OutOfRange as exc:
                raise ValueError(Msg("targets_g_min: {exc}", exc=exc)) from None

    def summary(self) -> dict[str, Any]:
        return summarize_constant_speed(self.points, self.options)

    def passed(self) -> bool:
        return bool(self.summary()["passed"])

    def _steps(self) -> Steps:
        o = self.options
        yield from self._set_gate(o.gate_mm)
        last: tuple[float, float] | None = None
        total = len(self._expected())
        for i, (key, rep) in enumerate(self._expected()):
            if self._is_done(key, rep):
                continue
            q, v = o.settings()[i // o.repetitions]
            m = self.ctx.machine
            rate = rate_kg_ha(q * m.motors, v, m.width_per_motor_m, m.motors, m.slip)

            def command(rate: float = rate, v: float = v) -> None:
                self.ctx.command_auto(rate, v)

            def target_g(result: CatchResult, q: float = q) -> float:
                return q * result.catch_s / 60.0

            def build(result: CatchResult, check: Any, q: float = q, v: float = v,
                      rate: float = rate, rep: int = rep) -> dict[str, Any]:
                return {"type": "constant_speed", "speed_kmh": v, "target_g_min": q,
                        "rate_kg_ha": rate, "repetition": rep, "gate_mm": o.gate_mm,
                        "target_g": check.expected_g, "theta_pct": check.theta_pct,
                        "flow_g_min": check.mass_g / (result.catch_s / 60.0)}

            target_rpm = self.ctx.calibration.speed_for_flow_rpm(q, o.gate_mm)
            yield from catch_and_weigh(
                self, key=key, repetition=rep,
                what=Msg("run {run}/{total} ({speed_kmh:g} km/h, {target_g_min:g} g/min, "
                         "#{repetition})", run=i + 1, total=total, speed_kmh=v,
                         target_g_min=q, repetition=rep), command=command,
                target_rpm=target_rpm, options=o, settle=(q, v) != last, expected_g=target_g,
                build=build)
            last = (q, v)
        self.ctx.stop_motor()
        self._finish()
