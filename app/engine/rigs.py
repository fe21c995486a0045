"""Per-cycle I/O and control of each rig: read -> compute -> write.

The engine (app.engine.core) owns timing, modes, safety and records; a rig object
knows its devices and its controller. ``read`` and ``write`` raise only
:mod:`devices.errors` types (the engine counts them for the comms watchdog);
``safe`` commands the safe state (0 V and PLC mode stop / pump stop).

Granular targets (DOMAIN §1): manual kg/h totals and auto kg/ha rates become a
per-motor flow (G2, interpretation in control.rates), then a shaft speed (inverse G4)
and a voltage (inverse G3) through the *active calibration*. A target outside the
calibration's reachable range is refused with the reason when it is set; in auto mode,
where the ground speed moves the target, an unreachable target is held at the limit
and flagged (``target_limited``) with a TARGET_LIMITED alarm -- never silently.

Size: over the house's ~400 lines because one granular cycle -- read, the three
controllers' compute (predictive, PID, PLC-side), write and the safe state -- is one
object's state; the liquid rig is in app.engine.rig_liquid.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.config import Config, controller_kind
from app.engine.ipc_schema import (
    GranularTargetKind,
    GranularTelemetry,
    HallRegisters,
    SpeedSource,
)
from app.engine.plant_models import model_calibration
from control import hall_kernel as hk
from control import rates
from control.calibration import Calibration, OutOfRange
from control.granular import EdgeTriggeredUpdate, GranularController
from control.hall_control import HallController, HallReading
from control.pid import PIDGains
from control.sanity import RawRead, ReadingSanity, SanityLimits
from control.schedule import GainSchedule
from control.sensors import GroundSpeedEstimator, ShaftSpeedEstimator
from control.text import Msg, message_of, text_of
from devices.factory import DeviceSet
from devices.fx3u import ControlMode, PlcInputs
from devices.fx3u_params import to_fx3u_pid

#: Below this target speed the gains shrink with the speed (the Hall edge period, the
#: feedback, is up to 60/(4 n) s old): see control.granular.GranularController. Only the
#: edge-period controllers (kind "pid" / "segmented") use it.
DELAY_SCALING_RPM = 25.0


class CommandRefused(ValueError):
    """A command the engine will not carry out; the message says why."""


class ReadingRejected(Exception):
    """This cycle's register values are not measurements (control.sanity): nothing of
    the read was used; the message says which register and which limit."""


@dataclass
class GranularTarget:
    """What the operator (or a procedure) asked for. ``kind``: ``voltage_v`` (open loop,
    0..max V; a procedure may go below the stop voltage to find it), ``rate_kg_h``
    (manual total), ``auto`` (kg/ha following the ground speed), ``speed_rpm``
    (closed-loop shaft speed, procedures) or ``flow_g_min`` (closed-loop per-motor flow)."""

    kind: GranularTargetKind = "none"
    value: float = 0.0
    speed_source: SpeedSource = "sensors"
    fixed_speed_kmh: float = 0.0


@dataclass
class GranularState:
    speed_1_kmh: float = 0.0
    speed_2_kmh: float = 0.0
    speed_kmh: float = 0.0
    shaft_speed_rpm: float = 0.0
    shaft_period_s: float | None = None
    shaft_pulses: int = 0
    seconds_since_edge: float | None = None
    target_flow_g_min: float = 0.0
    target_speed_rpm: float = 0.0
    target_voltage_v: float = 0.0
    target_rate_kg_ha: float = 0.0
    target_rate_kg_h: float = 0.0
    flow_g_min: float = 0.0
    voltage_v: float = 0.0
    target_limited: Msg | None = None  # why the target is held at a limit
    plc_watchdog: bool = False
    pid: dict[str, float] = field(default_factory=dict)
    predicted_speed_rpm: float | None = None
    bias_rpm: float | None = None
    lag_s: float | None = None
    gain_error_pct: float | None = None
    segment: int | None = None
    control_mode: int = 0  # hall_kernel MODE_* of the last cycle
    true_shaft_speed_rpm: float | None = None
    true_flow_g_min: float | None = None
    wheel_counts: tuple[int, int] = (0, 0)  # raw free-running counts (commissioning)
    da_applied_v: float = 0.0  # what the PLC reports it applies (D212)


class GranularRig:
    """FX3U + Hall sensors + metering motor, PC-side or PLC-side control."""

    rig = "granular"

    def __init__(self, cfg: Config, devices: DeviceSet, calibration: Calibration,
                 schedule: GainSchedule | None, *, latency_scale: float = 1.0,
                 plant_model: dict[str, Any] | None = None) -> None:
        assert devices.plc is not None
        self.cfg = cfg
        #: Bench seconds per real second of I/O latency: a scaled simulator clock (``20``
        #: at 20x) makes a 10 ms exchange 0.2 s of bench time, and the sanity check's
        #: allowance for the exchange grows with it (1 in real time and on the stepped
        #: clock, where an exchange takes no bench time).
        self.latency_scale = float(latency_scale)
        self.devices = devices
        self.plc = devices.plc
        self.calibration = calibration
        self.schedule = schedule
        #: The active identified plant model (app.engine.plant_models): the predictive
        #: controller's model uses its n(Vc) line and dead zone; None: the calibration's.
        self.plant_model = plant_model
        self.shaft = ShaftSpeedEstimator()
        self.ground = GroundSpeedEstimator(cfg.machine.roller_diameter_m)
        self.controller = self._make_controller()
        self.target = GranularTarget()
        self.state = GranularState()
        self._plc_mode: ControlMode | None = None
        self._driving = False
        self._edges = EdgeTriggeredUpdate()
        self._reading: HallReading | None = None
        self._applied_v = 0.0
        self._observed = False  # the predictive controller saw this cycle's reading
        self.sanity = ReadingSanity(self._sanity_limits())
        self.rebased = False  # the last read re-based the counters (control.sanity)
        self._rejected = False  # this cycle's read was rejected (not observed)
        #: The PLC's program version was checked since the link (re)connected.
        self.program_ok = False
        #: Commissioning's watchdog test: no heartbeat is written while set.
        self.hold_heartbeat = False
        #: After a test trip: mode stop with a live heartbeat until the PLC re-armed.
        self.rearming = False
        #: What commissioning makes happen on purpose ("watchdog_trip", "hand_turn"): the
        #: safety checks do not take it for a fault (app.engine.safety).
        self.expect: set[str] = set()

    # configuration ------------------------------------------------------------------
    @property
    def predictive(self) -> bool:
        return isinstance(self.controller, HallController)

    def _make_controller(self) -> GranularController | HallController:
        c = self.cfg.controller
        kind = controller_kind(self.cfg)
        if kind == "predictive":
            if self.schedule is None or not self.schedule.predictive:
                raise CommandRefused(Msg("controller.kind: 'predictive' needs a schedule whose "
                                         "segments carry a correction gain"))
            return HallController(self.schedule,
                                  calibration=model_calibration(self.calibration,
                                                                self.plant_model),
                                  model_lag_s=c.model_lag_s, feedforward=c.feedforward)
        if kind == "segmented":
            if self.schedule is None:
                raise CommandRefused(Msg("controller.schedule_file: kind 'segmented' needs a "
                                         "schedule (a file or schedule_preset)"))
            gains: PIDGains | GainSchedule = self.schedule
        elif kind == "pid":
            gains = PIDGains(c.kp, c.ki_per_s, c.kd_s)
        else:
            raise CommandRefused(Msg("controller.kind: {kind!r} runs on the liquid rig only; "
                                     "the granular rig takes 'predictive', 'pid' or 'segmented'",
                                     kind=kind))
        return GranularController(gains, calibration=self.calibration,
                                  feedforward=c.feedforward,
                                  delay_scaling_rpm=DELAY_SCALING_RPM)

    def reconfigure(self, cfg: Config, calibration: Calibration,
                    schedule: GainSchedule | None) -> None:
        """New parameters, applied bumplessly (the PID keeps its integral state; the
        predictive observer keeps its trajectory when its model is unchanged)."""
        old = self.controller
        self.cfg, self.calibration, self.schedule = cfg, calibration, schedule
        new = self._make_controller()
        if isinstance(new, HallController):
            if isinstance(old, HallController) and np.array_equal(old.model, new.model):
                new.state, new.istate, new.hist = old.state, old.istate, old.hist
            if old.target_rpm is not None:
                new.set_target_rpm(old.target_rpm)
        elif isinstance(old, GranularController) and old.target_rpm is not None \
                and old.terms is not None:
            new.set_target_rpm(old.target_rpm)
            new.bumpless_start(old.terms.output, self.state.shaft_speed_rpm)
        self.controller = new
        self.ground.roller_diameter_m = cfg.machine.roller_diameter_m
        self.sanity.limits = self._sanity_limits()

    def _sanity_limits(self) -> SanityLimits:
        """The bench's physics for control.sanity, from the machine and calibration."""
        slack_s = min(SanityLimits.clock_slack_s * max(1.0, self.latency_scale), 60.0)
        return SanityLimits(roller_diameter_m=self.cfg.machine.roller_diameter_m,
                            max_da_v=self.calibration.max_voltage_v + 0.5,
                            clock_slack_s=slack_s)

    def reset(self) -> None:
        """Forget the controller's history (a new run starts from its feed-forward); the
        edge-update timer starts again too, so a run's first update integrates one
        cycle, not the time since the last run."""
        self.controller.reset()
        self._edges.reset()

    # targets -----------------------------------------------------------------------
    def flow_for_rate_kg_h(self, rate_kg_h: float) -> float:
        return rates.per_motor_flow_from_kg_h(rate_kg_h, self.cfg.machine.motors)

    def flow_for_rate_kg_ha(self, rate_kg_ha: float, speed_kmh: float) -> float:
        m = self.cfg.machine
        return rates.per_motor_flow_g_min(rate_kg_ha, speed_kmh, m.width_per_motor_m,
                                          motors=m.motors, slip=m.slip)

    def check_flow(self, flow_g_min: float) -> tuple[float, float]:
        """(speed r/min, voltage V) for a per-motor flow, or CommandRefused (why)."""
        m = self.cfg.machine
        try:
            r = self.calibration.check_reachable_flow(flow_g_min, m.gate_mm, motors=m.motors)
        except OutOfRange as exc:
            raise CommandRefused(text_of(exc)) from None
        return r.speed_rpm, r.voltage_v

    def set_target(self, target: GranularTarget) -> None:
        """Validate and take a target; raises CommandRefused with the reason."""
        if target.kind == "voltage_v":
            vmax = self.calibration.max_voltage_v
            if not 0.0 <= target.value <= vmax:
                raise CommandRefused(Msg("voltage_v must be within [0, {vmax:g}] V, got "
                                         "{value:g}",
                                         vmax=vmax, value=target.value))
        elif target.kind == "rate_kg_h":
            self.check_flow(self.flow_for_rate_kg_h(target.value))
        elif target.kind == "speed_rpm":
            try:
                self.calibration.check_reachable_speed(target.value)
            except OutOfRange as exc:
                raise CommandRefused(text_of(exc)) from None
        elif target.kind == "flow_g_min":
            self.check_flow(target.value)
        elif target.kind == "auto":
            if target.speed_source == "fixed" and target.fixed_speed_kmh >= \
                    self.cfg.machine.min_speed_kmh:
                self.check_flow(self.flow_for_rate_kg_ha(target.value, target.fixed_speed_kmh))
        else:
            raise CommandRefused(Msg("unknown target kind {kind!r}", kind=target.kind))
        self.target = target

    # cycle ---------------------------------------------------------------------------
    def read(self, now_s: float = 0.0) -> None:
        """Read the PLC; raises ReadingRejected (nothing used) when a register is not
        plausible against the last accepted read (control.sanity), at engine time
        ``now_s``."""
        r = self.plc.read_inputs()
        verdict = self.sanity.check(RawRead(
            r.plc_clock_ms, r.shaft_pulses, r.shaft_period_raw, r.shaft_edge_raw,
            r.wheel_pulses_1, r.wheel_pulses_2, r.da_applied_v), now_s)
        if not verdict.ok:
            # The controller does not see this read; the engine writes the output it
            # already has (heartbeat and DA held).
            self._rejected = True
            raise ReadingRejected(Msg("{name}: {reason}",
                                      name=self.plc.name, reason=verdict.reason))
        self.rebased = verdict.rebased
        if verdict.rebased:
            self._rebase(r)
        self._take_reading(r)
        s = self.state
        s.shaft_speed_rpm = self.shaft.update(r.shaft_pulses, r.shaft_period_s, r.plc_clock_ms)
        s.shaft_pulses = self.shaft.total_pulses
        s.shaft_period_s = r.shaft_period_s
        s.seconds_since_edge = self.shaft.seconds_since_edge
        g = self.ground.update(r.wheel_pulses_1, r.wheel_pulses_2, r.plc_clock_ms)
        s.speed_1_kmh, s.speed_2_kmh = g.speed_1_kmh, g.speed_2_kmh
        s.plc_watchdog = r.watchdog_tripped
        s.wheel_counts = (r.wheel_pulses_1, r.wheel_pulses_2)
        s.da_applied_v = r.da_applied_v
        if self.rearming and not r.watchdog_tripped:
            self.rearming = False
        gate = self.cfg.machine.gate_mm
        s.flow_g_min = (self.calibration.flow_for_speed_g_min(s.shaft_speed_rpm, gate)
                        if s.shaft_speed_rpm > 0 else 0.0)
        if self.cfg.controller.side == "plc" and self._plc_mode == ControlMode.PLC_PID:
            s.voltage_v = r.da_applied_v
        self._read_truth()

    def keepalive(self) -> None:
        """First exchange of every cycle: the heartbeat, so the PLC's watchdog sees the
        loop alive even when the rest of the cycle's exchanges fail (none while
        commissioning holds it to trip the watchdog on purpose)."""
        if not self.hold_heartbeat:
            self.plc.heartbeat()

    def verify_program(self) -> None:
        """Read the PLC's program version; ``devices.fx3u.ProgramMismatch`` (naming both
        versions) when it is not the one this fertibench speaks."""
        self.plc.check_program()
        self.program_ok = True

    def _total_kg_h(self, flow_g_min: float) -> float:
        """Total rate over all motors [kg/h] of a per-motor flow [g/min]."""
        return rates.g_min_to_kg_h(flow_g_min) * self.cfg.machine.motors

    def held_output(self) -> float:
        """The voltage the DA was last commanded [V] (held through a rejected read)."""
        return self.state.voltage_v

    def _rebase(self, r: PlcInputs) -> None:
        """Counters were reset under us: start the estimators and the observer's counter
        and clock from this read (the pulses across the reset are unknown)."""
        self.shaft.rebase()
        self.ground.rebase()
        if isinstance(self.controller, HallController):
            self.controller.rebase(r.plc_clock_ms, r.shaft_pulses)

    @property
    def reading(self) -> HallReading | None:
        """The shaft registers of the last accepted read (None before the first)."""
        return self._reading

    def _take_reading(self, r: PlcInputs) -> None:
        self._reading = HallReading(r.plc_clock_ms, r.shaft_pulses, r.shaft_period_raw,
                                    r.shaft_edge_raw)
        self._observed = False
        self._applied_v = r.da_applied_v

    def _read_truth(self) -> None:
        """On the simulated bench: the true shaft speed and per-motor discharge now."""
        sim = self.devices.sim
        s = self.state
        if sim is None:
            s.true_shaft_speed_rpm = s.true_flow_g_min = None
            return
        s.true_shaft_speed_rpm, s.true_flow_g_min = sim.truth()

    def _observe(self, mode: int, voltage_v: float = 0.0) -> float:
        """One cycle of the predictive controller (once per reading)."""
        assert isinstance(self.controller, HallController)
        if self._reading is None or self._observed:
            return voltage_v
        self._observed = True
        u = self.controller.cycle(self._reading, mode, open_voltage_v=voltage_v)
        c, s = self.controller, self.state
        s.control_mode = mode
        s.predicted_speed_rpm, s.bias_rpm, s.lag_s = c.predicted_rpm, c.bias_rpm, c.lag_s
        s.gain_error_pct = 100.0 * c.gain_error
        s.segment = c.segment if mode == hk.MODE_CLOSED else None
        return u

    def compute(self, dt_s: float) -> float:
        """The voltage to output this cycle for the current target (driving modes)."""
        s, t, m = self.state, self.target, self.cfg.machine
        s.target_limited = None
        if t.kind == "voltage_v":
            s.target_voltage_v = t.value
            s.target_speed_rpm = self.calibration.speed_for_voltage_rpm(t.value)
            s.target_flow_g_min = (self.calibration.flow_for_speed_g_min(
                s.target_speed_rpm, m.gate_mm) if s.target_speed_rpm > 0 else 0.0)
            s.target_rate_kg_h = self._total_kg_h(s.target_flow_g_min)
            s.pid = {}
            self.controller.reset()
            self._edges.reset()
            if self.predictive:
                self._observe(hk.MODE_OPEN, t.value)
            return t.value
        speed: float | None = None
        if t.kind == "rate_kg_h":
            s.target_rate_kg_h = t.value
            flow = self.flow_for_rate_kg_h(t.value)
        elif t.kind == "flow_g_min":
            flow = t.value
        elif t.kind == "speed_rpm":
            speed = t.value
            flow = self.calibration.flow_for_speed_g_min(speed, m.gate_mm)
        else:  # auto
            s.speed_kmh = (t.fixed_speed_kmh if t.speed_source == "fixed"
                           else max(s.speed_1_kmh, s.speed_2_kmh))
            s.target_rate_kg_ha = t.value
            if s.speed_kmh < m.min_speed_kmh:
                # Below the minimum speed the meter stops (no rate to follow).
                s.target_flow_g_min = s.target_speed_rpm = s.target_voltage_v = 0.0
                s.target_rate_kg_h = 0.0
                self.controller.reset()
                self._edges.reset()
                s.pid = {}
                if self.predictive:
                    self._observe(hk.MODE_OFF)
                return 0.0
            flow = self.flow_for_rate_kg_ha(t.value, s.speed_kmh)
        s.target_flow_g_min = flow
        # The total the target amounts to, whatever set it (auto: at this ground speed).
        s.target_rate_kg_h = self._total_kg_h(flow)
        if speed is None:
            speed = self.calibration.speed_for_flow_rpm(flow, m.gate_mm)
        lo, hi = self.calibration.min_speed_rpm, self.calibration.max_speed_rpm
        if not lo <= speed <= hi:
            try:
                self.check_flow(flow)
            except CommandRefused as exc:
                s.target_limited = message_of(exc) or Msg("{text}", text=str(exc))
            speed = min(max(speed, lo), hi)
        changed = self.controller.target_rpm != speed
        if changed:
            self.controller.set_target_rpm(speed)
        s.target_speed_rpm = speed
        s.target_voltage_v = self.controller.target_voltage_v
        if isinstance(self.controller, HallController):
            u = self._observe(hk.MODE_CLOSED)
            h = self.controller.terms
            s.pid = {"p": h.p, "i": h.i, "d": h.d, "ff": h.ff}
            return u
        u = self._edges.step(self.controller, s.shaft_speed_rpm, s.shaft_pulses, dt_s,
                             changed)
        terms = self.controller.terms  # None until the PID's first update or bumpless start
        s.pid = {} if terms is None else {"p": terms.p, "i": terms.i, "d": terms.d,
                                          "ff": terms.ff}
        return u

    def write(self, voltage_v: float, driving: bool) -> None:
        """Heartbeat + output. PLC-side: setpoint and parameters; PC-side: the voltage."""
        try:
            self._write(voltage_v, driving)
        finally:
            # The cycle's output is out: a stop commanded before the next read holds 0 V
            # from *then*, which the next observation records (no override of this one).
            self._observed = False
            self._rejected = False

    def _write(self, voltage_v: float, driving: bool) -> None:
        s = self.state
        if self.predictive and not self._observed and not self._rejected:
            # Not driving (or PLC-side): the observer still follows what the DA holds.
            plc_side = driving and self.cfg.controller.side == "plc"
            self._observe(hk.MODE_OPEN if plc_side else hk.MODE_OFF,
                          self._applied_v if plc_side else 0.0)
        if driving and self.cfg.controller.side == "plc" and self.target.kind != "voltage_v":
            if self._plc_mode != ControlMode.PLC_PID:
                # config: kind 'predictive' (HallController) runs PC-side only
                assert isinstance(self.controller, GranularController)
                self.plc.write_watchdog_ms(self.cfg.devices.plc.watchdog_ms)
                g = self.controller.pid.gains
                self.plc.write_pid(s.target_speed_rpm, to_fx3u_pid(
                    g.kp, g.ki_per_s, g.kd_s,
                    sample_time_ms=round(self.cfg.controller.sample_time_s * 1000)))
                self.plc.set_mode(ControlMode.PLC_PID)
                self._plc_mode = ControlMode.PLC_PID
            else:
                self.plc.write_pid_setpoint(s.target_speed_rpm)
            self.plc.heartbeat()
            return
        if self.rearming:  # the ladder re-arms on a live heartbeat in mode 0 only
            driving = False
        wanted = ControlMode.PC_VOLTAGE if driving else ControlMode.STOP
        if self.hold_heartbeat:  # the watchdog test: the DA word only
            if self._plc_mode != wanted:
                self.plc.set_mode(wanted)
                self._plc_mode = wanted
            self.plc.write_voltage(voltage_v if driving else 0.0)
            s.voltage_v = voltage_v if driving else 0.0
            return
        if self._plc_mode != wanted:
            if not driving:
                self.plc.write_cycle(0.0)
            # The ladder's watchdog time, whenever the PLC is taken to a mode (a restarted
            # PLC holds 0 there and runs its 250 ms default until then).
            self.plc.write_watchdog_ms(self.cfg.devices.plc.watchdog_ms)
            self.plc.set_mode(wanted)
            self._plc_mode = wanted
        self.plc.write_cycle(voltage_v if driving else 0.0)
        s.voltage_v = voltage_v if driving else 0.0

    def safe(self) -> None:
        """0 V and PLC mode stop (the ladder also forces 0 V on a heartbeat timeout); the
        targets are cleared, so no screen shows a target (or its error) after a stop."""
        self._plc_mode = None
        self._edges.reset()
        self.hold_heartbeat = False
        self.expect.clear()
        s = self.state
        s.voltage_v = 0.0
        s.target_flow_g_min = s.target_speed_rpm = s.target_voltage_v = 0.0
        s.target_rate_kg_h = s.target_rate_kg_ha = 0.0
        s.target_limited = None
        s.pid = {}
        self.controller.reset()
        if isinstance(self.controller, HallController) and self._observed:
            # Stopped inside a cycle, after this reading was observed with another output.
            self.controller.override_output(0.0)
        self.plc.write_cycle(0.0)
        self.plc.set_mode(ControlMode.STOP)
        self._plc_mode = ControlMode.STOP

    def telemetry(self) -> GranularTelemetry:
        """This rig's telemetry keys (declared in app.engine.ipc_schema)."""
        s = self.state
        return {
            "target_rate_kg_ha": s.target_rate_kg_ha, "target_rate_kg_h": s.target_rate_kg_h,
            "speed_source": self.target.speed_source, "speed_1_kmh": s.speed_1_kmh,
            "speed_2_kmh": s.speed_2_kmh, "speed_kmh": s.speed_kmh,
            "target_flow_g_min": s.target_flow_g_min, "target_speed_rpm": s.target_speed_rpm,
            "target_voltage_v": s.target_voltage_v, "shaft_speed_rpm": s.shaft_speed_rpm,
            "flow_g_min": s.flow_g_min, "voltage_v": s.voltage_v,
            "error_rpm": (s.target_speed_rpm - s.shaft_speed_rpm if s.target_speed_rpm > 0
                          else None), "pid": s.pid,
            "target_limited": s.target_limited is not None, "shaft_pulses": s.shaft_pulses,
            "plc_watchdog": s.plc_watchdog,
            "predicted_speed_rpm": s.predicted_speed_rpm, "bias_rpm": s.bias_rpm,
            "model_lag_s": s.lag_s, "model_gain_error_pct": s.gain_error_pct,
            "segment": s.segment, "control_mode": s.control_mode,
            "true_shaft_speed_rpm": s.true_shaft_speed_rpm,
            "true_flow_g_min": s.true_flow_g_min,
            **self._raw_registers(),
        }

    def _raw_registers(self) -> HallRegisters:
        r = self._reading
        if r is None:
            return {"plc_clock_ms": None, "shaft_count_raw": None, "shaft_period_raw": None,
                    "shaft_edge_raw": None}
        return {"plc_clock_ms": r.clock_ms, "shaft_count_raw": r.count,
                "shaft_period_raw": r.period_raw, "shaft_edge_raw": r.edge_raw}
