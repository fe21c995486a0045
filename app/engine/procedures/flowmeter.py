"""``flowmeter-accuracy``: Hall-derived mass against the weighed catch (G Table 3).

Gate fixed (default 10 mm). For each shaft speed (default 3, 11, 19, 27, 35, 43, 50,
58 r/min) and repetition: a timed catch (default 1 min, edge-aligned) at the closed-loop
speed target; "measured" = the mass the Hall sensor implies: pulses in the catch -> mean
speed by G5 (``15 m / t``) -> flow by G4 with the active calibration -> times the catch
minutes; "weighed" = the catch on the scale (or typed). Error [%] =
``|measured - weighed| / weighed * 100`` (computed, not the paper's printed column).

Reachability (decision): a speed below the calibration's minimum (3 r/min needs 1.48 V,
below the 1.5 V stop) is replaced by the calibration's minimum speed, one above its
maximum by the maximum; a speed the calibration accepts but the bench cannot hold (the
motor saturates at the maximum voltage, e.g. 58 r/min on a bench with a lower n(Vc) gain)
runs at the maximum voltage instead. Each such point says so in its ``note``.
Pass (our default, not from the paper, whose worst row is 1.57 %): every error <=
``error_limit_pct`` (3 %).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from app.bounds import bounded
from app.engine.procedures import _options as opt
from app.engine.procedures._text import joined, stored
from app.engine.procedures.base import ProcedureContext, Steps
from app.engine.procedures.catch import CatchOptions, CatchResult, catch_and_weigh
from app.engine.procedures.procedure import Procedure
from control.accuracy import G_TABLE3_GATE_MM, G_TABLE3_SPEED_RPM
from control.calibration import OutOfRange
from control.text import Msg

__all__ = ["FlowmeterAccuracy", "FlowmeterAccuracyOptions", "summarize_flowmeter"]


@dataclass(frozen=True)
class FlowmeterAccuracyOptions(CatchOptions):
    """Options of ``flowmeter-accuracy`` (plus the catch options); units in the names."""

    speeds_rpm: tuple[float, ...] = bounded(tuple(float(x) for x in G_TABLE3_SPEED_RPM), 0.1, 1000.0, "r/min")
    gate_mm: float = bounded(G_TABLE3_GATE_MM, 1.0, 100.0, "mm")
    repetitions: int = bounded(1, 1, 100, integer=True)
    error_limit_pct: float = bounded(3.0, 0.0, 100.0, "%")

    def __post_init__(self) -> None:
        super().__post_init__()
        opt.check_bounded(self)
        opt.set_field(self, "speeds_rpm", opt.bounded_numbers(self, "speeds_rpm"))


def _key(speed_rpm: float) -> str:
    return f"n:{speed_rpm:g}"


def _per_speed(pts: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Repetition statistics of each speed: the weighed discharge ``q = 60 m / t``
    [g/min] of its catches -- ``n``, mean, SD (sample, n - 1; ``None`` below 2) and CV
    [%] -- and the mean error [%]."""
    out = []
    for speed in dict.fromkeys(p["speed"] for p in pts):
        group = [p for p in pts if p["speed"] == speed]
        flows = [p["weighed_g"] * 60.0 / p["catch_s"] for p in group]
        mean = sum(flows) / len(flows)
        sd = None if len(flows) < 2 else \
            (sum((q - mean) ** 2 for q in flows) / (len(flows) - 1)) ** 0.5
        out.append({"speed": speed, "n": len(flows), "flow_mean_g_min": mean,
                    "flow_sd_g_min": sd,
                    "flow_cv_pct": None if sd is None or mean == 0 else sd / mean * 100.0,
                    "error_mean_pct": sum(p["error_pct"] for p in group) / len(group)})
    return out


def summarize_flowmeter(points: list[dict[str, Any]], options: FlowmeterAccuracyOptions
                        ) -> dict[str, Any]:
    """Keys: ``points`` [{speed, speed_rpm, repetition, measured_g, weighed_g, error_pct,
    note}], ``speeds`` (per speed: n, mean / SD / CV of the weighed discharge [g/min, %]
    and the mean error, see ``_per_speed``), ``error_max_pct``, ``error_min_pct``, ``error_mean_pct`` (None without points),
    ``error_limit_pct``, ``passed`` (every error within the limit, all points done)."""
    pts = [p for p in points if p.get("type") == "flowmeter"]
    errors = [p["error_pct"] for p in pts]
    rows = [{"speed": p["speed"], "speed_rpm": p["speed_rpm"], "repetition": p["repetition"],
             "measured_g": p["measured_g"], "weighed_g": p["weighed_g"],
             "error_pct": p["error_pct"], "note": stored(p, "note")} for p in pts]
    complete = len(pts) == len(options.speeds_rpm) * options.repetitions
    return {"points": rows, "speeds": _per_speed(pts),
            "error_max_pct": max(errors) if errors else None,
            "error_min_pct": min(errors) if errors else None,
            "error_mean_pct": sum(errors) / len(errors) if errors else None,
            "error_limit_pct": options.error_limit_pct,
            "passed": bool(complete and all(e <= options.error_limit_pct for e in errors))}


class FlowmeterAccuracy(Procedure):
    """Flowmeter accuracy test (see the module doc).

    ``FlowmeterAccuracy(store, run_id, options=None)``; ``None`` resumes the run's options.
    """

    name = "flowmeter-accuracy"
    options_type = FlowmeterAccuracyOptions
    options: FlowmeterAccuracyOptions

    def _expected(self) -> list[tuple[str, int]]:
        return [(_key(n), r) for n in self.options.speeds_rpm
                for r in range(1, self.options.repetitions + 1)]

    def _check(self, ctx: ProcedureContext) -> None:
        cal = ctx.calibration
        self._plan: dict[float, tuple[float, str | None]] = {}
        for n in self.options.speeds_rpm:
            try:
                self._plan[n] = (cal.check_reachable_speed(n).speed_rpm, None)
            except OutOfRange as exc:
                low = exc.limit_name == "min"
                used = cal.min_speed_rpm if low else cal.max_speed_rpm
                args = {"speed_rpm": n, "needed_v": exc.needed_voltage_v,
                        "limit_v": exc.limit_voltage_v, "used_rpm": used}
                self._plan[n] = (used, Msg(
                    "{speed_rpm:g} r/min needs {needed_v:.2f} V, below the stop voltage "
                    "{limit_v:g} V; ran at {used_rpm:.2f} r/min, the lowest reachable", **args)
                    if low else Msg(
                    "{speed_rpm:g} r/min needs {needed_v:.2f} V, above the maximum voltage "
                    "{limit_v:g} V; ran at {used_rpm:.2f} r/min, the highest reachable", **args))

    def summary(self) -> dict[str, Any]:
        return summarize_flowmeter(self.points, self.options)

    def passed(self) -> bool:
        return bool(self.summary()["passed"])

    def _steps(self) -> Steps:
        o = self.options
        yield from self._set_gate(o.gate_mm)
        last: float | None = None
        saturated: set[float] = set()  # targets the motor could not reach: run at max V
        total = len(self._expected())
        for i, (key, rep) in enumerate(self._expected()):
            if self._is_done(key, rep):
                continue
            speed = o.speeds_rpm[i // o.repetitions]
            target, note = self._plan[speed]

            at_max = target in saturated and target == last  # repeat of a saturated run

            def command(n: float = target, at_max: bool = at_max) -> None:
                if at_max:
                    self.ctx.command_voltage(self.ctx.calibration.max_voltage_v)
                else:
                    self.ctx.command_speed_rpm(n)

            def measured(result: CatchResult) -> float:
                flow = self.ctx.calibration.flow_for_speed_g_min(result.speed_rpm, o.gate_mm)
                return flow * result.catch_s / 60.0

            def build(result: CatchResult, check: Any, speed: float = speed,
                      target: float = target, note: str | None = note,
                      rep: int = rep) -> dict[str, Any]:
                notes = [x for x in (note, result.note) if x]
                if target in saturated and result.note is None:
                    notes.append(Msg("ran at the maximum voltage: {target_rpm:.2f} r/min is "
                                     "not reachable on this bench", target_rpm=target))
                measured_g = check.expected_g
                return {"type": "flowmeter", "speed": speed, "speed_target_rpm": target,
                        "repetition": rep, "gate_mm": o.gate_mm,
                        "speed_resolution_rpm": 15.0 / result.catch_s,
                        "measured_g": measured_g, "error_pct": check.error_pct,
                        "note": joined(notes) or None}

            data = yield from catch_and_weigh(
                self, key=key, repetition=rep, what=Msg("run {run}/{total} ({speed_rpm:g} r/min)", run=i + 1, total=total,
                                                  speed_rpm=speed),
                command=command, target_rpm=target, options=o, settle=target != last,
                expected_g=measured, build=build)
            if data["saturated"] or target in saturated:
                saturated.add(target)
            last = target
        self.ctx.stop_motor()
        self._finish()
