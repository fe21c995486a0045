"""Physics of the simulated benches, advanced by explicit ``tick(dt_s)`` calls.

Granular bench (:class:`GranularBench`): the metering motor from ``control.plants``
(first-order lag, dead zone, n(Vc)) with its *own* coefficients, which may differ from
the controller's calibration by a configurable bias so that a calibration run finds
something real. What the PLC would see is produced as on the rig (DOMAIN §3):

* the meter shaft carries 4 magnets: integer pulse counts and the time of each edge
  (the FX3U high-speed counter times edges), from the exact integral of the speed;
* each of the two press-roller sensors sees 16 magnets per revolution of a roller of
  diameter ``roller_diameter_m`` at the simulated ground speed (set by the bench
  procedure, 0-6 km/h typical); a sensor can be made stuck (no pulses) or slipping;
* discharge per metering unit is G4 ``q = c0 + cn*n + cL*L`` with the bench's true
  coefficients (``discharge_bias`` relative) and Gaussian noise, only while the hopper
  holds fertilizer; the scale under one outlet accumulates that unit's catch;
* realistic noise (:mod:`devices.sim.noise`, docs/simulator.md): a speed ripple and a
  slow drift of the motor (load-torque disturbance, through the lag), a random timing
  error of each shaft edge, and the fluted roller's per-flute discharge pulsation.

Liquid bench (:class:`LiquidBench`): the FOPDT line of ``control.plants`` fed by a VFD
whose frequency maps linearly to the pump command (0..max_frequency_hz ->
0..pump_max_m3_h), and a flowmeter reading with noise.

Randomness comes from a numpy Generator passed in (each noise term from its own child
of it, so a given seed repeats exactly); time only from ``tick``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from control import _validate as v
from control import rates
from control.calibration import PAPER_DISCHARGE_FIT, PAPER_SPEED_FIT
from control.plants import GranularMotor, LiquidLine
from control.text import Msg
from devices.sim.noise import (
    NOISE_SETTINGS,
    EdgeJitter,
    FlutePulsation,
    SpeedDisturbance,
    default,
)

SHAFT_MAGNETS = rates.SHAFT_MAGNETS
#: How far past its mark a hand turn goes [revolutions] (GranularBench.hand_turn).
HAND_OVERTRAVEL_REV = 1e-4
_HAND_SENSORS = ("wheel_1", "wheel_2", "shaft")
WHEEL_MAGNETS = rates.ROLLER_MAGNETS


@dataclass
class GranularBenchSettings:
    """Parameters of the simulated granular rig (true values, not the calibration)."""

    gain_rpm_per_v: float = PAPER_SPEED_FIT.slope_rpm_per_v * 0.985
    offset_rpm: float = PAPER_SPEED_FIT.intercept_rpm
    lag_s: float = 1.0
    stop_voltage_v: float = 1.5
    c0_g_min: float = PAPER_DISCHARGE_FIT.c0_g_min
    cn_g_min_per_rpm: float = PAPER_DISCHARGE_FIT.cn_g_min_per_rpm
    cl_g_min_per_mm: float = PAPER_DISCHARGE_FIT.cl_g_min_per_mm
    #: Relative bias of the true discharge against G4 (+0.02 = the bench gives 2 % more).
    discharge_bias: float = 0.02
    #: Standard deviation of the discharge noise, relative to the flow.
    discharge_noise: float = 0.01
    gate_mm: float = 10.0
    motors: int = 2
    roller_diameter_m: float = 0.10
    #: A bench hopper is refilled between tests; the empty-hopper fault empties it.
    hopper_kg: float = 1000.0
    #: Spacing errors of the 4 shaft magnets, fractions of one spacing (edge jitter).
    magnet_offsets: tuple[float, ...] = ()
    #: rms speed ripple (fraction of the speed) and its correlation time [s].
    speed_noise: float = default("speed_noise")
    speed_noise_tau_s: float = default("speed_noise_tau_s")
    #: rms slow speed drift (fraction of the speed) and its correlation time [s].
    speed_drift: float = default("speed_drift")
    speed_drift_tau_s: float = default("speed_drift_tau_s")
    #: Standard deviation of each shaft edge's random timing error [ms].
    edge_noise_ms: float = default("edge_noise_ms")
    #: Flute pulsation of the discharge: amplitude (fraction of the flow), flutes per rev.
    pulsation: float = default("pulsation")
    flutes: int = int(default("flutes"))

    def __post_init__(self) -> None:
        v.positive("gain_rpm_per_v", self.gain_rpm_per_v)
        v.finite("offset_rpm", self.offset_rpm)
        v.positive("lag_s", self.lag_s)
        v.in_range("discharge_bias", self.discharge_bias, -0.5, 0.5)
        v.in_range("discharge_noise", self.discharge_noise, 0.0, 0.5)
        v.in_range("gate_mm", self.gate_mm, 0.0, 100.0, "mm")
        v.count("motors", self.motors, 1)
        v.positive("roller_diameter_m", self.roller_diameter_m)
        v.non_negative("hopper_kg", self.hopper_kg)
        if self.magnet_offsets and len(self.magnet_offsets) != SHAFT_MAGNETS:
            raise ValueError(Msg("magnet_offsets must hold {magnets} values, got {count}",
                                 magnets=SHAFT_MAGNETS, count=len(self.magnet_offsets)))
        for i, x in enumerate(self.magnet_offsets):
            v.in_range(f"magnet_offsets[{i}]", x, -0.3, 0.3)
        for name, (_, lo, hi, unit) in NOISE_SETTINGS.items():
            v.in_range(name, getattr(self, name), lo, hi, unit)
        v.count("flutes", self.flutes, 1)


@dataclass
class SensorFaults:
    """Injected sensor faults: a stuck wheel sensor or a shaft sensor that never fires."""

    wheel_1_stuck: bool = False
    wheel_2_stuck: bool = False
    shaft_stuck: bool = False
    #: Fraction of true travel the wheel-1 roller sees (1.0 = no slip).
    wheel_1_slip: float = 1.0

    def clear(self) -> None:
        """Back to no faults, in place (the bench and its physics share this object)."""
        for f in fields(self):
            setattr(self, f.name, f.default)


@dataclass
class _Counter:
    """A free-running pulse counter with edge timing (as the FX3U HSC + period capture).

    Positions are in pulse spacings: magnet ``m`` passes at ``m + offsets[m % magnets]``
    (spacing errors of the magnet ring, a fraction of one spacing; none = evenly spaced).
    Edge times are stamped as the ladder's interrupt does, in 0.1 ms ticks (``edge_raw``,
    wrapping at 2**32), and the period is the difference of two stamps (``period_raw``).
    ``jitter`` adds a random timing error [s] to each edge before it is stamped (never
    before the previous stamp); ``last_edge_s`` is the stamped time.
    """

    magnets: int
    offsets: tuple[float, ...] = ()
    jitter: EdgeJitter | None = None
    angle: float = 0.0  # position in pulse spacings since the start
    next_index: int = 1
    count: int = 0
    last_edge_s: float | None = None
    period_s: float | None = None  # time between the last two edges
    edge_raw: int = 0
    period_raw: int = 0

    def advance(self, turns: float, t0_s: float, dt_s: float) -> None:
        """Advance by ``turns`` revolutions over [t0, t0 + dt] (uniform within the tick)."""
        ticks = turns * self.magnets
        if ticks <= 0.0:
            return
        end = self.angle + ticks
        while True:
            off = self.offsets[self.next_index % self.magnets] if self.offsets else 0.0
            at = self.next_index + off
            if at > end:
                break
            t_edge = t0_s + dt_s * (at - self.angle) / ticks
            if self.jitter is not None:
                t_edge += self.jitter()
                if self.last_edge_s is not None:
                    t_edge = max(t_edge, self.last_edge_s)
            raw = round(t_edge * 1e4) % 2**32
            if self.last_edge_s is not None:
                self.period_raw = (raw - self.edge_raw) % 2**32
                self.period_s = self.period_raw * 1e-4
            self.edge_raw = raw
            self.last_edge_s = t_edge
            self.count += 1
            self.next_index += 1
        self.angle = end


@dataclass
class GranularBench:
    """State of the simulated granular rig; call :meth:`tick` with the held DA voltage."""

    settings: GranularBenchSettings = field(default_factory=GranularBenchSettings)
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    faults: SensorFaults = field(default_factory=SensorFaults)
    time_s: float = 0.0
    speed_rpm: float = 0.0
    ground_speed_kmh: float = 0.0
    catch_g: float = 0.0
    discharged_g: float = 0.0
    #: Whether the outlet's discharge lands on the scale pan (a catch is running).
    catching: bool = True
    #: A test mass on the scale pan [g] (commissioning: the technician's check weight).
    test_mass_g: float = 0.0

    def __post_init__(self) -> None:
        s = self.settings
        self.motor = GranularMotor(gain_rpm_per_v=s.gain_rpm_per_v, offset_rpm=s.offset_rpm,
                                   lag_s=s.lag_s, stop_voltage_v=s.stop_voltage_v)
        self.hopper_g = s.hopper_kg * 1000.0
        # One child Generator per noise term; ``rng`` itself draws the discharge noise.
        speed_rng, edge_rng, flute_rng = self.rng.spawn(3)
        self.disturbance = SpeedDisturbance(s.speed_noise, s.speed_noise_tau_s,
                                            s.speed_drift, s.speed_drift_tau_s, s.lag_s,
                                            speed_rng)
        self.pulsation = FlutePulsation(s.pulsation, s.flutes, flute_rng)
        jitter = EdgeJitter(s.edge_noise_ms, edge_rng) if s.edge_noise_ms > 0.0 else None
        self.shaft = _Counter(SHAFT_MAGNETS, tuple(s.magnet_offsets), jitter)
        self.wheel_1 = _Counter(WHEEL_MAGNETS)
        self.wheel_2 = _Counter(WHEEL_MAGNETS)
        self.voltage_v = 0.0
        #: A turn by hand in progress: (sensor, revolutions left, revolutions per s).
        self._hand: tuple[str, float, float] | None = None

    def hand_turn(self, sensor: str, revolutions: float, duration_s: float) -> None:
        """Turn ``sensor``'s shaft by hand (``wheel_1``, ``wheel_2`` or ``shaft``):
        ``revolutions`` spread evenly over ``duration_s`` [s] of the following ticks, as
        a technician turning a roller against a mark (commissioning)."""
        if sensor not in _HAND_SENSORS:
            raise ValueError(Msg("sensor must be one of {choices}, got {sensor!r}",
                                 choices=', '.join(_HAND_SENSORS), sensor=sensor))
        v.in_range("revolutions", revolutions, 0.0, 100.0)
        v.in_range("duration_s", duration_s, 0.1, 600.0, "s")
        # A hair past the mark: a counter that rests exactly on a magnet (a roller never
        # turned yet sits at one) passes the last magnet of the turn too, as a hand does.
        turns = float(revolutions) + HAND_OVERTRAVEL_REV
        self._hand = (sensor, turns, turns / duration_s)

    @property
    def hand_turning(self) -> bool:
        return self._hand is not None

    def _turn_by_hand(self, t0_s: float, dt_s: float) -> None:
        if self._hand is None:
            return
        sensor, left, rate = self._hand
        turns = min(left, rate * dt_s)
        if not getattr(self.faults, f"{sensor}_stuck"):  # a stuck sensor sees nothing
            counter = getattr(self, sensor)
            counter.advance(turns, t0_s, dt_s * turns / (rate * dt_s))
        left -= turns
        self._hand = (sensor, left, rate) if left > 1e-12 else None

    def set_ground_speed_kmh(self, speed_kmh: float) -> None:
        """Simulated travel speed [km/h] seen by both press-roller sensors."""
        self.ground_speed_kmh = v.in_range("speed_kmh", speed_kmh, 0.0, 30.0, "km/h")

    def true_flow_g_min(self, speed_rpm: float) -> float:
        """The bench's true per-unit discharge [g/min] at ``speed_rpm`` (no noise)."""
        s = self.settings
        if speed_rpm <= 0.0:
            return 0.0
        q = s.c0_g_min + s.cn_g_min_per_rpm * speed_rpm + s.cl_g_min_per_mm * s.gate_mm
        return max(0.0, q * (1.0 + s.discharge_bias))

    def tick(self, dt_s: float, voltage_v: float) -> None:
        """Advance the rig by ``dt_s`` [s] with the DA holding ``voltage_v`` [V]."""
        dt = v.positive("dt_s", dt_s)
        self.voltage_v = voltage_v
        n0 = self.speed_rpm
        m = self.motor
        if not 0.0 <= voltage_v <= m.max_voltage_v:
            m.static_speed_rpm(voltage_v)  # raises the plant's range error
        # Scalar form of GranularMotor.static_speed_rpm (numpy is slow on one value).
        n_ss = (max(0.0, m.gain_rpm_per_v * voltage_v + m.offset_rpm)
                if voltage_v >= m.stop_voltage_v else 0.0)
        # Load-torque disturbance (held over the tick), through the lag below.
        n_ss *= max(0.0, 1.0 + self.disturbance.step(dt))
        lag = self.motor.lag_s
        decay = math.exp(-dt / lag)
        # Exact integral of the first-order speed over the tick, in revolutions.
        turns = (n_ss * dt + (n0 - n_ss) * lag * (1.0 - decay)) / 60.0
        self.speed_rpm = n_ss + (n0 - n_ss) * decay
        t0 = self.time_s
        if not self.faults.shaft_stuck:
            self.shaft.advance(turns, t0, dt)
        # Discharge over the tick from the mean speed, while the hopper holds material.
        mean_rpm = turns * 60.0 / dt
        flow = self.true_flow_g_min(mean_rpm) * self.pulsation.factor(turns)
        if flow > 0.0 and self.settings.discharge_noise > 0.0:
            flow = max(0.0, flow * (1.0 + self.settings.discharge_noise * self.rng.normal()))
        unit_g = flow * dt / 60.0
        total_g = min(unit_g * self.settings.motors, self.hopper_g)
        unit_g = total_g / self.settings.motors
        self.hopper_g -= total_g
        self.discharged_g += unit_g
        if self.catching:
            self.catch_g += unit_g
        # Press rollers: travel [m] / circumference [m] = revolutions.
        travel_m = self.ground_speed_kmh / 3.6 * dt
        roller_turns = travel_m / (math.pi * self.settings.roller_diameter_m)
        if not self.faults.wheel_1_stuck:
            self.wheel_1.advance(roller_turns * self.faults.wheel_1_slip, t0, dt)
        if not self.faults.wheel_2_stuck:
            self.wheel_2.advance(roller_turns, t0, dt)
        self._turn_by_hand(t0, dt)
        self.time_s = t0 + dt

    def empty_catch(self) -> float:
        """Remove the catch from the scale pan; returns its mass [g]."""
        m, self.catch_g = self.catch_g, 0.0
        return m

    def refill(self, hopper_kg: float | None = None) -> None:
        self.hopper_g = 1000.0 * (self.settings.hopper_kg if hopper_kg is None
                                  else v.non_negative("hopper_kg", hopper_kg))


@dataclass
class LiquidBenchSettings:
    """Simulated liquid rig: line (control.plants.LiquidLine), VFD range, meter noise."""

    line: LiquidLine = field(default_factory=LiquidLine)
    max_frequency_hz: float = 400.0
    #: Flowmeter noise, standard deviation [m^3/h] (0.5 % class at 1 m^3/h ~ 0.005).
    meter_noise_m3_h: float = 0.002

    def __post_init__(self) -> None:
        v.positive("max_frequency_hz", self.max_frequency_hz)
        v.non_negative("meter_noise_m3_h", self.meter_noise_m3_h)


@dataclass
class LiquidBench:
    """State of the simulated liquid rig: VFD frequency -> pump -> delayed lag -> meter."""

    settings: LiquidBenchSettings = field(default_factory=LiquidBenchSettings)
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    time_s: float = 0.0
    frequency_hz: float = 0.0
    running: bool = False
    total_m3: float = 0.0

    def __post_init__(self) -> None:
        self._sim = self.settings.line.simulator()

    @property
    def true_flow_m3_h(self) -> float:
        return float(self._sim.flow_m3_h)

    def read_flow_m3_h(self) -> float:
        """What the flowmeter shows [m^3/h]: true flow plus noise, never negative."""
        noise = self.settings.meter_noise_m3_h
        y = self.true_flow_m3_h + (noise * self.rng.normal() if noise else 0.0)
        return max(0.0, y)

    def tick(self, dt_s: float) -> None:
        dt = v.positive("dt_s", dt_s)
        s = self.settings
        hz = min(max(self.frequency_hz, 0.0), s.max_frequency_hz) if self.running else 0.0
        command = hz / s.max_frequency_hz * s.line.pump_max_m3_h
        before = self.true_flow_m3_h
        after = float(self._sim.step(command, dt))
        self.total_m3 += 0.5 * (before + after) * dt / 3600.0
        self.time_s += dt
