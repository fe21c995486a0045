"""What the ``commission`` procedure reaches beyond :class:`ProcedureContext`: the PLC's
identity and watchdog, raw counters, the scale's zero and tare, the simulated hands.

Everything runs on the engine loop thread (the procedure is stepped there); the scale's
zero and tare run on the procedure context's scale worker like its reads. On the
simulated bench the ``sim_*`` methods play the technician's hands once a step is
confirmed (turn a roller one revolution, put the check weight on the pan) and
:meth:`voltmeter_v` is what a voltmeter at the drive's input reads; on real devices they
return ``False``/``None`` and the technician does and reads it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from app.engine.rig_liquid import LiquidRig
from app.engine.rigs import CommandRefused, GranularRig
from control.text import Msg
from devices.fx3u import PROGRAM_VERSION, format_version

if TYPE_CHECKING:
    from app.engine.core import Engine
    from app.engine.procedure_ctx import EngineProcedureContext


class EngineCommissionIO:
    """One per procedure context (see the module docstring)."""

    def __init__(self, engine: Engine, ctx: EngineProcedureContext) -> None:
        self.engine = engine
        self.ctx = ctx

    @property
    def _rig(self) -> GranularRig:
        return self.ctx.granular_rig

    # what the bench is ----------------------------------------------------------------
    @property
    def simulated(self) -> bool:
        return self.engine.devices.sim is not None

    @property
    def bench_name(self) -> str:
        return self.engine.cfg.bench.name

    @property
    def devices_hash(self) -> str:
        return self.engine.cfg.devices_hash

    @property
    def configured_watchdog_ms(self) -> int:
        return self.engine.cfg.devices.plc.watchdog_ms

    def identity(self) -> dict[str, Any]:
        """The PLC's program version (and the one expected), watchdog time, clock and
        watchdog stamps; the scale's protocol. Raises ``DeviceError``."""
        ident = self._rig.plc.read_identity()
        scale = self.engine.devices.scale
        return {"program_version": format_version(ident.program_version),
                "program_version_raw": ident.program_version,
                "expected_version": format_version(PROGRAM_VERSION),
                "watchdog_ms": ident.watchdog_ms, "plc_clock_ms": ident.plc_clock_ms,
                "heartbeat_seen_ms": ident.heartbeat_seen_ms,
                "watchdog_trip_ms": ident.watchdog_trip_ms,
                "tripped": ident.watchdog_tripped,
                "scale": None if scale is None else scale.settings.protocol}

    # live readings of this cycle ------------------------------------------------------
    @property
    def tripped(self) -> bool:
        return self._rig.state.plc_watchdog

    @property
    def da_applied_v(self) -> float:
        return self._rig.state.da_applied_v

    @property
    def wheel_counts(self) -> tuple[int, int]:
        return self._rig.state.wheel_counts

    @property
    def shaft_period_s(self) -> float | None:
        return self._rig.state.shaft_period_s

    # the watchdog test ----------------------------------------------------------------
    def hold_heartbeat(self, hold: bool) -> None:
        """Stop (``True``) or resume writing the heartbeat; while stopped a trip is what
        the test wants, not an alarm."""
        rig = self._rig
        rig.hold_heartbeat = hold
        if hold:
            rig.expect.add("watchdog_trip")

    def rearm(self) -> None:
        """Mode stop with a live heartbeat until the PLC shows the trip cleared."""
        rig = self._rig
        rig.hold_heartbeat = False
        rig.rearming = True

    def rearmed(self) -> bool:
        rig = self._rig
        if not rig.rearming and not rig.state.plc_watchdog:
            rig.expect.discard("watchdog_trip")
            return True
        return False

    def expect_hand_turn(self, on: bool) -> None:
        """Shaft pulses with the motor off are the technician's hand, not a fault."""
        (self._rig.expect.add if on else self._rig.expect.discard)("hand_turn")

    # the scale --------------------------------------------------------------------------
    def scale_action(self, action: str) -> Any:
        """Zero or tare the scale off the loop (``WeightRequest``-like; None: no scale)."""
        return self.ctx.request_scale_action(action)

    # the simulated technician -----------------------------------------------------------
    def sim_hand_turn(self, sensor: str, revolutions: float, duration_s: float) -> bool:
        sim = self.engine.devices.sim
        if sim is None:
            return False
        sim.hand_turn(sensor, revolutions, duration_s)
        return True

    def sim_hand_turning(self) -> bool:
        sim = self.engine.devices.sim
        return sim is not None and sim.hand_turning

    def sim_test_mass(self, mass_g: float) -> bool:
        sim = self.engine.devices.sim
        if sim is None:
            return False
        if mass_g == 0.0:
            sim.empty_catch()  # "empty the pan" empties it of any catch too
        sim.set_test_mass_g(mass_g)
        return True

    def voltmeter_v(self) -> float | None:
        """What a voltmeter at the drive's control input reads (simulated bench only)."""
        sim = self.engine.devices.sim
        return None if sim is None or not sim.granular else round(sim.voltmeter_v, 3)

    # the liquid rig ------------------------------------------------------------------
    @property
    def _liquid(self) -> LiquidRig:
        rig = self.engine.rig
        if not isinstance(rig, LiquidRig):
            raise CommandRefused(Msg("commission: these steps are the liquid rig's"))
        return rig

    def flowmeter_identity(self) -> dict[str, Any]:
        """The meter's station and the bus's baud rate, and one flow and total read."""
        meter = self._liquid.flowmeter
        link = meter.link.settings
        return {"device_id": meter.settings.device_id, "baudrate": link.baudrate,
                "port": link.serial_port, "flow_m3_h": meter.read_flow_m3_h(),
                "total_m3": meter.read_total_m3()}

    def vfd_output_hz(self) -> float:
        return self._liquid.vfd.read_output_frequency_hz()

    def vfd_identity(self) -> dict[str, Any]:
        vfd = self._liquid.vfd
        return {"device_id": vfd.settings.device_id,
                "max_frequency_hz": vfd.settings.max_frequency_hz}

    def arm_comms_loss_stop(self) -> Any:
        """Write the drive's comms-loss stop and read it back (``CommsLossStop``)."""
        return self._liquid.vfd.configure_comms_loss_stop()

    @property
    def max_frequency_hz(self) -> float:
        return self._liquid.max_hz

    def command_frequency_hz(self, frequency_hz: float) -> None:
        self._liquid.set_target("frequency_hz", frequency_hz)

    def stop_drive(self) -> None:
        self._liquid.stop_drive()

    @property
    def last_output_hz(self) -> float | None:
        """The drive's output frequency read this cycle (the rig's keepalive)."""
        return self._liquid.state.vfd_output_hz

    @property
    def flow_m3_h(self) -> float:
        return self._liquid.state.flow_m3_h

    def record(self, passed: bool, run_id: str, operator: str | None,
               summary: dict[str, Any]) -> None:
        """Store the verdict for this device configuration (the engine re-reads it when
        the run ends)."""
        self.engine.runbook.store.add_commissioning(
            self.bench_name, self.devices_hash, "passed" if passed else "failed",
            run_id=run_id, operator=operator or None, summary=summary)
