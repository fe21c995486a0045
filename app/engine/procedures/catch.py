"""The timed catch shared by the discharge, flowmeter and constant-speed procedures.

Sequence (one point): command the target, wait until the shaft speed is steady (or a
timeout: the point is then flagged ``settled: false``), begin the catch, count down
``catch_s``, end the catch. The motor keeps running through the catch window, so the
catch holds steady-state discharge only, as when a container is held under a running
meter; start and stop transients stay out of it.

Edge alignment (decision, ``align_to_edges``): the catch begins on the cycle an edge is
seen and ends on the first cycle with an edge after ``catch_s``, so the G5 count
``n = 15 m / t`` spans whole pulse intervals: its error is a cycle (0.1 s) in ``t`` instead
of a whole pulse in ``m`` (at 11 r/min one pulse is 2.3 % of a 60 s count). The catch is
then up to one pulse period longer than ``catch_s``; its measured length ``catch_s`` is
stored and used everywhere. Without alignment the catch lasts ``catch_s`` exactly.

Saturation: a target the calibration accepts may still be out of reach of the real
motor (a bench whose n(Vc) gain is lower): when the speed is steady below the target with
the voltage at the maximum, the target is replaced by the maximum voltage (open loop)
and the point notes it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from app.bounds import bounded
from app.engine.procedures import _options as opt
from app.engine.procedures.base import Steps
from app.engine.procedures.measure import PulseWindow, SettleDetector
from app.engine.procedures.weighing import WeightCheck, weigh
from control.text import Msg

if TYPE_CHECKING:
    from app.engine.procedures.procedure import Procedure

__all__ = ["CatchOptions", "CatchSettings", "CatchResult", "run_catch", "catch_and_weigh"]

#: Suffix of the point key under which a catch is committed before it is weighed.
CATCH_SUFFIX = ":catch"

#: Longest wait [s] for an edge to align the catch start/end (a stalled shaft has none).
_MAX_ALIGN_S = 30.0


@dataclass(frozen=True)
class CatchSettings:
    """Settling band [%], window [s], minimum and timeout [s]; catch length [s]."""

    settle_band_pct: float
    settle_window_s: float
    settle_min_s: float
    settle_timeout_s: float
    catch_s: float
    align_to_edges: bool


@dataclass(frozen=True)
class CatchOptions(opt.ProcedureOptions):
    """Options shared by the catch procedures: ``catch_s`` [s] per catch (1 min in the
    paper), settling band [%], window/minimum/timeout [s], edge alignment, and how long
    [s] to poll the scale for a stable reading before asking for a typed weight."""

    catch_s: float = bounded(60.0, 1.0, 3600.0, "s")
    settle_band_pct: float = bounded(1.0, 0.1, 20.0, "%")
    settle_window_s: float = bounded(3.0, 0.5, 60.0, "s")
    settle_min_s: float = bounded(2.0, 0.0, 60.0, "s")
    #: At least settle_min_s (checked in __post_init__).
    settle_timeout_s: float = bounded(20.0, 1.0, 600.0, "s")
    align_to_edges: bool = True
    scale_timeout_s: float = bounded(10.0, 0.5, 600.0, "s")
    #: False: ask for typed weights even when a scale is configured.
    use_scale: bool = True

    def __post_init__(self) -> None:
        opt.check_bounded(self)
        opt.number("settle_timeout_s", self.settle_timeout_s, max(1.0, self.settle_min_s),
                   600.0, "s")
        if not isinstance(self.align_to_edges, bool):
            raise ValueError(Msg("align_to_edges must be true or false, got {align_to_edges!r}",
                                 align_to_edges=self.align_to_edges))
        if not isinstance(self.use_scale, bool):
            raise ValueError(Msg("use_scale must be true or false, got {use_scale!r}",
                                 use_scale=self.use_scale))

    def catch_settings(self) -> CatchSettings:
        return CatchSettings(self.settle_band_pct, self.settle_window_s, self.settle_min_s,
                             self.settle_timeout_s, self.catch_s, self.align_to_edges)


@dataclass(frozen=True)
class CatchResult:
    """One catch: window ``t_start_s``..``t_end_s`` on the engine clock [s], its length
    ``catch_s`` [s], shaft ``pulses`` in it, the G5 count speed ``speed_rpm`` and the
    edge-period mean ``edge_speed_rpm`` [r/min], settling outcome and a ``note``."""

    t_start_s: float
    t_end_s: float
    catch_s: float
    pulses: int
    speed_rpm: float
    edge_speed_rpm: float | None
    settled: bool
    settle_s: float
    saturated: bool
    note: str | None

    def as_point(self) -> dict[str, Any]:
        return {"t_start_s": self.t_start_s, "t_end_s": self.t_end_s,
                "catch_s": self.catch_s, "pulses": self.pulses, "speed_rpm": self.speed_rpm,
                "edge_speed_rpm": self.edge_speed_rpm, "settled": self.settled,
                "settle_s": self.settle_s, "saturated": self.saturated, "note": self.note}

    @classmethod
    def from_point(cls, data: dict[str, Any]) -> CatchResult:
        return cls(**{k: data[k] for k in cls.__dataclass_fields__})


def _period_s(speed_rpm: float | None) -> float:
    return 15.0 / speed_rpm if speed_rpm else _MAX_ALIGN_S


def run_catch(proc: Procedure, *, what: str, command: Callable[[], None],
              target_rpm: float | None, settings: CatchSettings, settle: bool = True,
              key: str | None = None, repetition: int | None = None) -> Steps:
    """Run one catch (see the module doc); returns a :class:`CatchResult`.

    ``command`` applies the point's target to ``proc.ctx`` (called once, first);
    ``target_rpm`` [r/min] is the shaft speed it should reach (for the on-target and
    saturation checks; ``None`` skips them); ``settle=False`` skips settling when the
    target did not change since the previous catch.
    """
    s = settings
    command()
    t0 = proc.ctx.now_s
    settled, saturated, note = not settle, False, None
    if settle:
        detector = SettleDetector(s.settle_band_pct, s.settle_window_s)
        timeout_end = t0 + s.settle_timeout_s
        band = s.settle_band_pct / 100.0
        proc._set_step(Msg("{what}: settling", what=what), timeout_end)
        while True:
            c = proc.ctx
            steady = detector.update(c.now_s, c.shaft_speed_rpm, c.shaft_pulses_total)
            if steady and c.now_s - t0 >= s.settle_min_s:
                mean = detector.mean_rpm or 0.0
                at_max = c.voltage_v >= c.calibration.max_voltage_v - 1e-6
                if target_rpm is None or abs(mean - target_rpm) <= band * target_rpm:
                    settled = True
                    break
                if at_max and mean < target_rpm:
                    saturated = settled = True
                    c.command_voltage(c.calibration.max_voltage_v)
                    note = Msg("target {target_rpm:.2f} r/min not reachable on this bench: "
                               "{speed_rpm:.2f} r/min at {max_voltage_v:g} V (the highest "
                               "reachable) used instead", target_rpm=target_rpm,
                               speed_rpm=mean, max_voltage_v=c.calibration.max_voltage_v)
                    proc._emit("warning", Msg("{what}: {note}", what=what, note=note))
                    break
            if c.now_s >= timeout_end:
                note = Msg("speed not steady within {timeout_s:g} s (flagged unsettled)",
                           timeout_s=s.settle_timeout_s)
                proc._emit("warning", Msg("{what}: {note}", what=what, note=note))
                break
            yield
    settle_s = proc.ctx.now_s - t0
    if s.align_to_edges:
        yield from _until_edge(proc, Msg("{what}: waiting for a shaft edge to start the catch",
                                         what=what))
    if not proc.ctx.begin_catch():
        proc._catch_open = True
        yield from proc._confirm(Msg("{what}: place the empty container under the outlet; "
                                     "confirm the moment it is in place", what=what),
                                 key, repetition)
    proc._catch_open = True
    c = proc.ctx
    window = PulseWindow(c.now_s, c.shaft_pulses_total)
    end = c.now_s + s.catch_s
    fresh = False
    while c.now_s < end - 1e-9:
        proc._set_step(Msg("{what}: catching", what=what), end,
                       (c.now_s - window.t0_s) / s.catch_s * 0.9)
        yield
        c = proc.ctx
        fresh = window.update(c.now_s, c.shaft_speed_rpm, c.shaft_pulses_total)
    if s.align_to_edges and not fresh:
        limit = c.now_s + min(_MAX_ALIGN_S, 2.0 * _period_s(c.shaft_speed_rpm) + 1.0)
        proc._set_step(Msg("{what}: catching (ending on a shaft edge)", what=what), limit, 0.9)
        while not fresh and c.now_s < limit:
            yield
            c = proc.ctx
            fresh = window.update(c.now_s, c.shaft_speed_rpm, c.shaft_pulses_total)
    if not c.end_catch():
        # By hand the catch lasts until the operator confirms the container is out; the
        # count and the time run to that cycle.
        yield from proc._confirm(Msg("{what}: remove the container; confirm the moment it "
                                     "is out", what=what), key, repetition)
        c = proc.ctx
        window.update(c.now_s, c.shaft_speed_rpm, c.shaft_pulses_total)
    proc._catch_open = False
    return CatchResult(window.t0_s, window.t_s, window.elapsed_s, window.count,
                       window.count_speed_rpm, window.edge_speed_rpm, settled, settle_s,
                       saturated, note)


def _until_edge(proc: Procedure, step: str) -> Steps:
    """Yield until a cycle on which a new shaft edge arrived (bounded wait)."""
    c = proc.ctx
    last = c.shaft_pulses_total
    limit = c.now_s + min(_MAX_ALIGN_S, 2.0 * _period_s(c.shaft_speed_rpm) + 1.0)
    proc._set_step(step, limit)
    while True:
        yield
        c = proc.ctx
        if c.shaft_pulses_total > last or c.now_s >= limit:
            return


def catch_and_weigh(proc: Procedure, *, key: str, repetition: int, what: str,
                    command: Callable[[], None], target_rpm: float | None,
                    options: CatchOptions, settle: bool,
                    expected_g: Callable[[CatchResult], float | None],
                    build: Callable[[CatchResult, WeightCheck], dict[str, Any]],
                    replace: bool = False) -> Steps:
    """One catch point: :func:`run_catch`, then weigh and commit; returns the point data.

    The catch measurement is committed at once as point ``<key>:catch`` (``type:
    "catch"``); a run resumed between catch and weight re-weighs it (``weigh(reweigh=True)``)
    and repeats the catch only if it is gone.

    ``expected_g`` gives the mass [g] the catch should have (for the ±50 % check);
    ``build`` the point's own fields from the catch and the accepted weight; the catch
    window and the weight fields (``weighed_g``, ``weight_source``, ``weight_warning``,
    ``expected_g``) are added here. ``replace``: the point is a repeat of a stored one
    (an outlier caught again) and takes its place.
    """
    catch_key = key + CATCH_SUFFIX
    earlier = None if replace else proc._done.get((catch_key, repetition))
    while True:
        if earlier is not None:
            # Taken before an interruption and never weighed: weigh it now if it is still
            # there, otherwise it is repeated.
            result = CatchResult.from_point(earlier)
            proc._emit("warning", Msg("{what}: weighing the catch taken before the "
                                      "interruption", what=what))
        else:
            result = yield from run_catch(proc, what=what, command=command,
                                          target_rpm=target_rpm,
                                          settings=options.catch_settings(), settle=settle,
                                          key=key, repetition=repetition)
            # The measured catch is a value of its own: committed before the weighing.
            proc._commit(catch_key, repetition, {"type": "catch", **result.as_point()},
                         replace=True)
        expected = expected_g(result)

        def finish(check: WeightCheck, source: str, result: CatchResult = result,
                   expected: float | None = expected) -> dict[str, Any]:
            data = {**result.as_point(), **build(result, check), "weighed_g": check.mass_g,
                    "weight_source": source, "weight_warning": check.warning,
                    "expected_g": expected}
            return proc._commit(key, repetition, data, replace=replace)

        data = yield from weigh(proc, key=key, repetition=repetition, expected_g=expected,
                                finish=finish, timeout_s=options.scale_timeout_s, what=what,
                                reweigh=earlier is not None, use_scale=options.use_scale)
        if data is not None:
            return data
        earlier, settle = None, True  # the old catch is gone: catch again from the start
