"""The embedded simulated bench: physics + protocol servers + the scale, on one clock.

:class:`SimulatedBench` starts what the real rig would have on the wire — the FX3U as a
Modbus TCP server on 127.0.0.1 and the weigh scale on a pty (granular rig), or the RS-485
flowmeter/VFD bus over a null-modem (liquid rig) — and advances the physics on the
bench's clock in scans of at most ``scan_s`` simulated seconds:

* with a real or scaled clock, :meth:`start_ticking` runs a thread that advances the
  physics to ``clock.now_s()`` continuously;
* with a stepped clock (``--time-scale max``), the engine registers :meth:`advance_to`
  as the clock's listener, so the physics moves in lockstep with the control loop.

The clock is duck-typed (``now_s()``; the stepped one has no thread), so ``devices``
does not depend on the engine. Fault injection for the engine's tests and demos is
reached through :meth:`set_faults`.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from control.text import Msg
from devices.fx3u import PROGRAM_VERSION
from devices.sim.faults import ModbusFaults, check_faults
from devices.sim.liquid import SimulatedLiquidBus
from devices.sim.physics import (
    GranularBench,
    GranularBenchSettings,
    LiquidBench,
    LiquidBenchSettings,
    SensorFaults,
)
from devices.sim.plc import SimulatedPlc, ticks
from devices.sim.scale_sim import ScaleSim

SCAN_S = 0.02  # physics step; Hall edge times are interpolated inside a step
LIQUID_SCAN_S = 0.05  # the line's fastest dynamics are seconds; the meter is polled

_log = logging.getLogger(__name__)


class SimulatedBench:
    """Everything the simulated rig puts on the wire (see module docstring)."""

    def __init__(self, rig: str, *, seed: int = 1, now_s: Callable[[], float],
                 granular: GranularBenchSettings | None = None,
                 liquid: LiquidBenchSettings | None = None, scale_protocol: str = "mt-sics",
                 scale_noise_g: float = 0.05, scale_settle_s: float = 1.0,
                 scale_stable_noise_g: float = 0.005, scale_capacity_g: float = 6200.0,
                 plc_port: int = 0, plc_program_version: int = PROGRAM_VERSION) -> None:
        if rig not in ("granular", "liquid"):
            raise ValueError(Msg("rig must be 'granular' or 'liquid', got {rig!r}", rig=rig))
        self.rig = rig
        self.now_s = now_s
        root = np.random.default_rng(seed)
        physics_rng, modbus_rng, scale_rng = root.spawn(3)
        self.modbus_faults = ModbusFaults(modbus_rng)
        self.sensor_faults = SensorFaults()
        self._lock = threading.RLock()
        self._time_s = now_s()
        self._thread: threading.Thread | None = None
        self.failure: str | None = None  # why the simulator stopped (supervision)
        self._stop = threading.Event()
        self.plc: SimulatedPlc | None = None
        self.scale: ScaleSim | None = None
        self.bus: SimulatedLiquidBus | None = None
        if rig == "granular":
            self.physics: GranularBench | LiquidBench = GranularBench(
                settings=granular or GranularBenchSettings(), rng=physics_rng,
                faults=self.sensor_faults)
            self.plc = SimulatedPlc(self.physics, port=plc_port, faults=self.modbus_faults,
                                    program_version=plc_program_version)
            self.scale = ScaleSim(scale_protocol, mass_source=self._catch_g, rng=scale_rng,
                                  clock=now_s, settle_s=scale_settle_s, noise_g=scale_noise_g,
                                  stable_noise_g=scale_stable_noise_g,
                                  capacity_g=scale_capacity_g)
        else:
            self.physics = LiquidBench(settings=liquid or LiquidBenchSettings(),
                                       rng=physics_rng)
            self.bus = SimulatedLiquidBus(self.physics, faults=self.modbus_faults)

    def _catch_g(self) -> float:
        """The scale's load [g]: the catch and any test mass (the granular rig's scale)."""
        p = self.physics
        return float(p.catch_g + p.test_mass_g) if isinstance(p, GranularBench) else 0.0

    # lifecycle ----------------------------------------------------------------------
    def start(self) -> SimulatedBench:
        """Start the servers (no ticking yet: see start_ticking / advance_to)."""
        try:
            if self.plc is not None:
                self.plc.start()
            if self.scale is not None:
                self.scale.start()
            if self.bus is not None:
                self.bus.start()
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        """Stop ticking and every server (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        for part in (self.plc, self.scale, self.bus):
            if part is not None:
                try:
                    part.stop()
                except Exception:  # noqa: BLE001 - stopping must reach every part
                    pass

    def __enter__(self) -> SimulatedBench:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def plc_port(self) -> int:
        assert self.plc is not None
        return self.plc.port

    @property
    def scale_port(self) -> str:
        assert self.scale is not None
        return self.scale.port

    @property
    def bus_port(self) -> str:
        assert self.bus is not None
        return self.bus.port

    # time -----------------------------------------------------------------------------
    def _failed(self, exc: BaseException) -> None:
        """The simulator's physics died: never a frozen device that still answers. Every
        simulated device goes silent (the engine sees the link lost and goes safe) and
        ``failure`` says why (the engine raises DEVICE_ERROR with it)."""
        _log.exception("simulated bench failed; its devices go silent")
        self.failure = f"simulator stopped: {type(exc).__name__}: {exc}"
        self.modbus_faults.start_outage(3600.0)
        if self.scale is not None:
            try:
                self.scale.set_faults(no_reply=True)
            except Exception:  # noqa: BLE001 - going silent must not fail
                pass

    def advance_to(self, t_s: float) -> None:
        """Advance the physics to clock time ``t_s`` in scans of at most SCAN_S
        (LIQUID_SCAN_S on the liquid rig). A failure of the physics is supervised
        (:meth:`_failed`); afterwards time no longer advances."""
        if self.failure is not None:
            return
        try:
            self._advance_to(t_s)
        except Exception as exc:  # noqa: BLE001 - supervised
            if self._stop.is_set():
                return
            self._failed(exc)

    def _advance_to(self, t_s: float) -> None:
        with self._lock:
            dt = t_s - self._time_s
            if dt <= 0:
                return
            if self.plc is not None:
                self.plc.tick(dt, SCAN_S)
            else:
                assert self.bus is not None
                for step in ticks(dt, LIQUID_SCAN_S):
                    self.bus.tick(step)
            self._time_s = t_s

    def start_ticking(self, interval_s: float = SCAN_S) -> None:
        """Follow a real or scaled clock in a background thread."""
        if self._thread is not None:
            return
        self._stop.clear()
        if self.plc is not None:  # exchanges now take real time (see SimulatedPlc)
            self.plc.real_time_floor = True

        def run() -> None:
            while not self._stop.wait(interval_s):
                try:
                    self.advance_to(self.now_s())
                except Exception as exc:  # noqa: BLE001 - supervised: see _failed
                    if not self._stop.is_set():
                        self._failed(exc)
                    return

        self._thread = threading.Thread(target=run, name="sim-bench-ticker", daemon=True)
        self._thread.start()

    def follow_requests(self) -> None:
        """Advance the physics to each Modbus request's arrival before serving it (for a
        clock faster than real time, with :meth:`start_ticking`): the ticker's 20 ms of
        real time between scans is 0.2 s of bench time at 10x, and a DA write would take
        effect that late. In real time the ticker's scan is close enough to a PLC's."""
        for server in (self.plc.server if self.plc else None,
                       self.bus.server if self.bus else None):
            if server is not None:
                server.before_request = lambda: self.advance_to(self.now_s())

    # simulator controls (sim only; the engine exposes them as sim commands) ------------
    def set_ground_speed_kmh(self, speed_kmh: float) -> None:
        with self._lock:
            if isinstance(self.physics, GranularBench):
                self.physics.set_ground_speed_kmh(speed_kmh)

    # what the engine does with the simulated granular bench (devices.protocols.
    # SimulatedActuators): the catch, the gate, the truth, the technician's hands
    @property
    def granular(self) -> bool:
        return isinstance(self.physics, GranularBench)

    @property
    def catch_g(self) -> float:
        """Mass on the scale pan from the catch [g] (0 on the liquid rig)."""
        return float(self.physics.catch_g) if isinstance(self.physics, GranularBench) else 0.0

    def begin_catch(self) -> None:
        """Empty the pan; from now on the outlet's discharge lands in it."""
        with self._lock:
            if isinstance(self.physics, GranularBench):
                self.physics.empty_catch()
                self.physics.catching = True

    def end_catch(self) -> None:
        """Divert the discharge from the pan (which keeps what was caught)."""
        with self._lock:
            if isinstance(self.physics, GranularBench):
                self.physics.catching = False

    def set_gate_mm(self, gate_mm: float) -> None:
        """The metering gate's opening L [mm] the physics uses."""
        with self._lock:
            if isinstance(self.physics, GranularBench):
                self.physics.settings.gate_mm = float(gate_mm)

    def truth(self) -> tuple[float, float]:
        """True shaft speed [r/min] and per-motor discharge [g/min] now."""
        physics = self.physics
        if not isinstance(physics, GranularBench):
            return 0.0, 0.0
        n = float(physics.speed_rpm)
        return n, float(physics.true_flow_g_min(n))

    def true_flow_m3_h(self) -> float | None:
        """Liquid rig: the line's true flow [m^3/h] now (None on the granular rig)."""
        physics = self.physics
        if not isinstance(physics, LiquidBench):
            return None
        with self._lock:
            return physics.true_flow_m3_h

    @property
    def hand_turning(self) -> bool:
        return isinstance(self.physics, GranularBench) and self.physics.hand_turning

    @property
    def voltmeter_v(self) -> float:
        """What a voltmeter at the drive's control input reads [V]."""
        return float(self.physics.voltage_v) if isinstance(self.physics, GranularBench) \
            else 0.0

    def hand_turn(self, sensor: str, revolutions: float = 1.0, duration_s: float = 2.0
                  ) -> None:
        """A technician turns a roller or the meter shaft by hand (GranularBench)."""
        with self._lock:
            if isinstance(self.physics, GranularBench):
                self.physics.hand_turn(sensor, revolutions, duration_s)

    def set_test_mass_g(self, mass_g: float) -> None:
        """Put a check weight of ``mass_g`` [g] on the scale pan (0: take it off)."""
        if isinstance(mass_g, bool) or not isinstance(mass_g, int | float) or not (
                0.0 <= mass_g <= 100_000.0):
            raise ValueError(Msg("mass_g must be within [0, 100000] g, got {mass_g!r}",
                                 mass_g=mass_g))
        with self._lock:
            if isinstance(self.physics, GranularBench):
                self.physics.test_mass_g = float(mass_g)

    def empty_catch(self) -> float:
        with self._lock:
            return self.physics.empty_catch() if isinstance(self.physics, GranularBench) else 0.0

    def set_faults(self, **faults: Any) -> dict[str, Any]:
        """Inject faults by name; returns what is now active. Names:

        ``drop_probability``, ``delay_s``, ``corrupt_probability``, ``slow_byte_s``,
        ``outage_s`` (Modbus; an outage cuts both directions);
        ``wheel_1_stuck``, ``wheel_2_stuck``, ``shaft_stuck``, ``wheel_1_slip`` (sensors);
        ``hopper_empty`` (bool); ``scale_unstable``, ``scale_no_reply`` (bool),
        ``scale_error_reply`` ('ES'/'EL'/None). Every one is checked first
        (:func:`devices.sim.faults.check_faults`: a bad name, type or range is a
        ``ValueError`` naming it) and none is applied unless all are valid.
        """
        faults = check_faults(faults)
        modbus = {k: faults.pop(k) for k in ("drop_probability", "delay_s",
                                             "corrupt_probability", "slow_byte_s")
                  if k in faults}
        with self._lock:
            scale = {k.removeprefix("scale_"): faults.pop(k) for k in
                     ("scale_unstable", "scale_no_reply", "scale_error_reply") if k in faults}
            if scale and self.scale is not None:  # first: it may refuse the error code
                self.scale.set_faults(**scale)
            if modbus:
                self.modbus_faults.set(**modbus)
            if "outage_s" in faults:
                self.modbus_faults.start_outage(faults.pop("outage_s"))
            for name in ("wheel_1_stuck", "wheel_2_stuck", "shaft_stuck", "wheel_1_slip"):
                if name in faults:
                    setattr(self.sensor_faults, name, faults.pop(name))
            if "hopper_empty" in faults:
                empty = bool(faults.pop("hopper_empty"))
                if isinstance(self.physics, GranularBench):
                    self.physics.refill(0.0 if empty else None)
        return self.describe_faults()

    def clear_faults(self) -> None:
        with self._lock:
            self.modbus_faults.clear()
            self.sensor_faults.clear()  # back to no faults
            if self.scale is not None:
                self.scale.set_faults()

    def describe_faults(self) -> dict[str, Any]:
        f = self.modbus_faults
        return {"modbus_outage": f.outage_active, "sensors": vars(self.sensor_faults).copy()}
