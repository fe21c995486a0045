"""A ProcedureContext on the bare bench physics (no Modbus), for fast procedure tests.

Per cycle (``FakeContext.cycle``): measurements of the bench at ``now_s`` -> ``proc.step``
-> the commanded output (open-loop voltage, or :class:`EdgeController` on the Hall edge-
period speed) -> ``GranularBench.tick(dt)``. ``control.granular.GranularController`` at
100 ms on the *held* edge period limit-cycles between 0 and 5 V (the measurement is up to a
pulse period old: 1.4 s at 11 r/min), so the fake closes the loop once per fresh edge. The
shaft speed is what the PLC gives: the last edge period, decaying as
``15 / time since the last edge`` when an edge is overdue, ``None`` after 6 s without an
edge. The scale answers a request after a few cycles with the pan mass plus noise; it
reads unstable until the pan has been unchanged for ``scale_settle_s`` (so a reading
during a catch is never stable). ``end_catch`` diverts: the pan mass is frozen.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from app.config import MachineSection
from app.engine.procedures import apply_coefficients, join_log_records
from app.engine.procedures.base import ACTIVE_STATES
from control.calibration import PAPER_CALIBRATION, Calibration
from control.hall_control import HallReading
from control.rates import per_motor_flow_g_min
from devices.scale import ScaleReading
from devices.sim.physics import GranularBench, GranularBenchSettings

STALL_S = 6.0  # the PLC ladder's "no edge > 6 s" -> speed 0


class EdgeController:
    """Feed-forward (calibration inverse) + integral action once per fresh edge.

    Each fresh edge-period speed moves the integral by ``gain`` of the error converted to
    volts with the calibration slope: a sampled integral loop whose sample is the pulse
    period, so the measurement is never stale.
    """

    def __init__(self, calibration: Calibration, gain: float = 0.4) -> None:
        self.calibration, self.gain = calibration, gain
        self.target_rpm, self.ff_v, self.integral_v = 0.0, 0.0, 0.0

    def set_target_rpm(self, speed_rpm: float) -> None:
        reach = self.calibration.check_reachable_speed(speed_rpm)
        self.target_rpm, self.ff_v = reach.speed_rpm, reach.voltage_v

    def update(self, fresh: bool, speed_rpm: float | None, dt_s: float) -> float:
        vmax = self.calibration.max_voltage_v
        slope = self.calibration.speed.slope_rpm_per_v
        if fresh and speed_rpm is not None:
            self.integral_v += self.gain * (self.target_rpm - speed_rpm) / slope
        elif self.target_rpm > 0.0 and (speed_rpm or 0.0) < self.target_rpm:
            # No fresh edge and the (overdue-decayed) estimate is low: the shaft is surely
            # too slow -- keep integrating per target pulse period, so a stalled shaft
            # (no edges at all) is restarted instead of waiting forever for an edge.
            period_s = 15.0 / self.target_rpm
            self.integral_v += (self.gain * (self.target_rpm - (speed_rpm or 0.0)) / slope
                                * dt_s / period_s * 0.5)
            # anti-windup: the integral never pushes the output beyond the DA range
            self.integral_v = min(max(self.integral_v, -self.ff_v), vmax - self.ff_v)
        return min(max(self.ff_v + self.integral_v, 0.0), vmax)


@dataclass
class FakeWeight:
    """A scale request answered at cycle ``ready_cycle``."""

    ctx: FakeContext
    ready_cycle: int
    _result: ScaleReading | None = None
    _error: str | None = None
    _answered: bool = False

    def _answer(self) -> None:
        if self._answered or self.ctx.cycles < self.ready_cycle:
            return
        self._answered = True
        ctx = self.ctx
        if ctx.scale_mode == "error":
            self._error = "scale: S: no reply within 0.5 s"
            return
        stable = (ctx.scale_mode != "unstable"
                  and ctx.now_s - ctx.pan_changed_s >= ctx.scale_settle_s)
        noise = ctx.scale_noise_g if stable else 3.0
        mass = round(ctx.bench.catch_g + ctx.scale_offset_g + noise * ctx.rng.normal(), 2)
        self._result = ScaleReading(mass, "g", mass, stable, b"S S %.2f g\r\n" % mass)

    @property
    def done(self) -> bool:
        self._answer()
        return self._answered

    @property
    def result(self) -> ScaleReading | None:
        self._answer()
        return self._result

    @property
    def error(self) -> str | None:
        self._answer()
        return self._error


class FakeContext:
    """Implements ``ProcedureContext`` on ``GranularBench`` (see the module doc)."""

    def __init__(self, store: Any = None, *, seed: int = 1,
                 settings: GranularBenchSettings | None = None,
                 calibration: Calibration = PAPER_CALIBRATION,
                 machine: MachineSection | None = None, scale_mode: str = "ok",
                 scale_capacity_g: float = 6200.0, scale_delay_cycles: int = 3,
                 scale_settle_s: float = 1.0, scale_noise_g: float = 0.05,
                 manual: bool = False, dt_s: float = 0.1, record: bool = False) -> None:
        self.store = store
        self.rng = np.random.default_rng(seed + 1000)
        self.bench = GranularBench(settings or GranularBenchSettings(hopper_kg=5000.0),
                                   rng=np.random.default_rng(seed))
        self.calibration = calibration
        self.machine = machine or MachineSection()
        self.bench.settings.gate_mm = self.machine.gate_mm
        self.controller = EdgeController(calibration)
        self._fresh = False
        self.scale_mode, self.scale_capacity_g = scale_mode, scale_capacity_g
        self.scale_delay_cycles, self.scale_settle_s = scale_delay_cycles, scale_settle_s
        self.scale_noise_g, self.scale_offset_g = scale_noise_g, 0.0
        self.manual, self.dt_s, self.record = manual, dt_s, record
        self.config_hash, self.calibration_version, self.seed = "cfg-test", None, seed
        self.now_s, self.cycles = 0.0, 0
        self.shaft_speed_rpm: float | None = None
        self.shaft_pulses_total = 0
        self.voltage_v = 0.0
        self.events: list[Any] = []
        self.rows: list[dict[str, Any]] = []
        self.frozen_g: float | None = 0.0  # pan mass while no catch runs (diverted)
        self.pan_changed_s = 0.0
        self.mode: tuple[Any, ...] = ("stop",)
        self.target_flow_g_min: float | None = None
        self.requests = 0
        self.catches = 0
        self._pending: list[str] = []  # log records since the last logged row

    # -- ProcedureContext ------------------------------------------------------------------

    @property
    def liquid(self) -> None:
        """The fake is a granular bench."""
        return None

    @property
    def true_shaft_speed_rpm(self) -> float | None:
        """The bench physics' shaft speed [r/min] (the simulator's truth)."""
        return float(self.bench.speed_rpm)

    @property
    def hall_reading(self) -> HallReading:
        """The bench's shaft registers as the PLC gives them (clock [ms], count, period
        and last edge time [0.1 ms])."""
        sh = self.bench.shaft
        return HallReading(round(self.now_s * 1000.0), sh.count, sh.period_raw, sh.edge_raw)

    def compute(self, fn: Any) -> Any:
        """Inline (the fake's clock stands still while it runs)."""
        out: dict[str, Any] = {"done": True, "value": None, "error": None}
        try:
            out["value"] = fn()
        except Exception as exc:
            out["error"] = str(exc)
        return type("Work", (), out)()

    @property
    def plant_model(self) -> dict[str, Any]:
        cal = self.calibration
        return {"rig": "granular", "gain_rpm_per_v": cal.speed.slope_rpm_per_v,
                "offset_rpm": cal.speed.intercept_rpm, "lag_s": 1.0,
                "dead_zone_v": cal.stop_voltage_v}

    def activate_plant_model(self, version: int) -> None:
        self.events.append(("plant_model_activated", version))

    def command_voltage(self, voltage_v: float) -> None:
        if not 0.0 <= voltage_v <= self.calibration.max_voltage_v:
            raise ValueError(f"voltage_v out of range: {voltage_v}")
        self.mode, self.target_flow_g_min = ("voltage", voltage_v), None

    def command_speed_rpm(self, speed_rpm: float) -> None:
        self.controller.set_target_rpm(speed_rpm)
        self._closed_loop(("speed", speed_rpm))
        self.target_flow_g_min = self.calibration.flow_for_speed_g_min(
            speed_rpm, self.machine.gate_mm)

    def command_auto(self, rate_kg_ha: float, fixed_speed_kmh: float) -> None:
        m = self.machine
        q = per_motor_flow_g_min(rate_kg_ha, fixed_speed_kmh, m.width_per_motor_m, m.motors,
                                 m.slip)
        self.controller.set_target_rpm(self.calibration.speed_for_flow_rpm(q, m.gate_mm))
        self._closed_loop(("auto", rate_kg_ha, fixed_speed_kmh))
        self.target_flow_g_min = q
        self.bench.set_ground_speed_kmh(fixed_speed_kmh)

    def _closed_loop(self, mode: tuple[Any, ...]) -> None:
        self.mode = mode

    def stop_motor(self) -> None:
        self.mode, self.target_flow_g_min = ("stop",), None

    def set_gate_mm(self, gate_mm: float) -> bool:
        self.machine = replace(self.machine, gate_mm=gate_mm)
        if self.manual:
            return False
        self.bench.settings.gate_mm = gate_mm
        return True

    def begin_catch(self) -> bool:
        if self.manual:
            return False
        self.bench.empty_catch()
        self.frozen_g = None
        self.catches += 1
        return True

    def end_catch(self) -> bool:
        if self.manual:
            return False
        self.frozen_g = self.bench.catch_g
        self.pan_changed_s = self.now_s
        return True

    def request_weight(self) -> FakeWeight | None:
        if self.scale_mode == "none":
            return None
        self.requests += 1
        return FakeWeight(self, self.cycles + self.scale_delay_cycles)

    def activate_calibration(self, version: int) -> None:
        row = self.store.activate_calibration(version)
        self.calibration = apply_coefficients(self.calibration, row.kind, row.coefficients,
                                              version=str(version))
        self.controller.calibration = self.calibration
        self.calibration_version = version

    def emit(self, event: Any) -> None:
        record = event.log_record()
        if record is not None:
            json.loads(record)
        self.events.append(event)
        if self.record and record is not None:
            self._pending.append(record)

    # -- the simulated cycle ---------------------------------------------------------------

    def _measure(self) -> None:
        shaft = self.bench.shaft
        self._fresh = shaft.count > self.shaft_pulses_total
        self.shaft_pulses_total = shaft.count
        if shaft.last_edge_s is None or shaft.period_s is None:
            self.shaft_speed_rpm = None
            return
        since = self.now_s - shaft.last_edge_s
        if since > STALL_S:
            self.shaft_speed_rpm = None
            return
        self.shaft_speed_rpm = 15.0 / max(shaft.period_s, since)

    def cycle(self, proc: Any) -> None:
        self._measure()
        proc.step(self)
        kind = self.mode[0]
        if kind == "voltage":
            u = self.mode[1]
        elif kind in ("speed", "auto"):
            u = self.controller.update(self._fresh, self.shaft_speed_rpm, self.dt_s)
        else:
            u = 0.0
        self.voltage_v = u
        before = self.bench.catch_g
        self.bench.tick(self.dt_s, u)
        if self.frozen_g is not None:
            self.bench.catch_g = self.frozen_g  # diverted: nothing lands in the pan
        if self.bench.catch_g != before:
            self.pan_changed_s = self.now_s + self.dt_s
        if self.record:
            flow = (self.calibration.flow_for_speed_g_min(self.shaft_speed_rpm,
                                                          self.machine.gate_mm)
                    if self.shaft_speed_rpm else 0.0)
            self.rows.append({"t_s": self.now_s, "flow_g_min": flow,
                              "target_flow_g_min": self.target_flow_g_min, "voltage_v": u,
                              "shaft_speed_rpm": self.shaft_speed_rpm,
                              "procedure_record": join_log_records(self._pending)})
            self._pending = []
        self.now_s = round(self.now_s + self.dt_s, 9)
        self.cycles += 1


Operator = Any


def auto_operator(weights: list[Any] | None = None, activate: bool = True,
                  override: str | None = None, tach: Any = None) -> Operator:
    """An operator answering the procedure's required inputs from canned answers."""

    def answer(proc: Any, ctx: FakeContext) -> None:
        req = proc.awaiting
        if req is None or not req.required:
            return
        if "activate" in req.accepts:
            proc.submit_input("activate", {"activate": activate})
        elif "override" in req.accepts:
            if override is None:
                raise AssertionError(f"unexpected override request: {req.prompt}")
            proc.submit_input("override", {"reason": override})
        elif "tachometer" in req.accepts:
            proc.submit_input("tachometer", {"speed_rpm": tach(proc, ctx)})
        elif req.accepts == ("weight",):
            if not weights:
                raise AssertionError(f"unexpected weight request: {req.prompt}")
            proc.submit_input("weight", weights.pop(0))
        elif "confirm" in req.accepts:
            if ctx.manual and "empty container" in req.prompt:
                ctx.bench.empty_catch()
                ctx.frozen_g = None
            elif ctx.manual and "remove the container" in req.prompt:
                ctx.frozen_g = ctx.bench.catch_g
                ctx.pan_changed_s = ctx.now_s
            proc.submit_input("confirm", {})
        else:
            raise AssertionError(f"unhandled input request {req}")

    return answer


def run(proc: Any, ctx: FakeContext, *, operator: Operator | None = None,
        max_s: float = 20000.0, until: Any = None) -> None:
    """Step ``proc`` until it ends (or ``until(proc, ctx)``), then shut it down if it ended.

    ``operator`` answers required inputs; without one a required input fails the test.
    """
    operator = operator or auto_operator()
    if proc.state == "idle":
        proc.startup(ctx)
    end = ctx.now_s + max_s
    while proc.state in ACTIVE_STATES:
        if until is not None and until(proc, ctx):
            return
        if proc.state == "waiting_input":
            operator(proc, ctx)
        ctx.cycle(proc)
        if ctx.now_s > end:
            raise AssertionError(f"procedure still {proc.state} after {max_s} s: "
                                 f"{proc.progress}")
    proc.shutdown(ctx, proc.state)
