"""What the engine needs from a rig's devices, as small Protocols (units in names).

:class:`devices.factory.DeviceSet` holds its devices as these, so the engine (and mypy)
sees only what is declared here: the real drivers (:mod:`devices.fx3u`,
:mod:`devices.scale`, :mod:`devices.flowmeter`, :mod:`devices.vfd`) satisfy them
structurally, and the simulated bench is reached through the same drivers over its
protocol servers, so the engine never knows which it has. Every method raises only
:mod:`devices.errors` types. ``name``, ``settings`` and ``link`` are read-only.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from devices.flowmeter import FlowmeterSettings
from devices.fx3u import ControlMode, Fx3uPidParams, PlcIdentity, PlcInputs
from devices.modbus import ModbusLink
from devices.scale import ScaleReading, ScaleSettings
from devices.vfd import CommsLossStop, VfdSettings


@runtime_checkable
class MeteringPlc(Protocol):
    """The granular rig's PLC: pulse counters in, DA voltage or PLC-side PID out."""

    @property
    def name(self) -> str: ...

    @property
    def link(self) -> ModbusLink:
        """The Modbus link (its settings name the transport and port)."""

    def read_inputs(self) -> PlcInputs:
        """Wheel and shaft counters, last shaft edge period [s], PLC clock [ms], status."""

    def read_identity(self) -> PlcIdentity:
        """Program version (D215), watchdog [ms], PLC clock and the watchdog stamps."""

    def check_program(self) -> int:
        """The program version; ``ProgramMismatch`` naming both when it is not ours."""

    def write_cycle(self, voltage_v: float) -> int:
        """Heartbeat + DA command [V] for one PC-side cycle; returns the heartbeat."""

    def write_voltage(self, voltage_v: float) -> int:
        """The DA command alone [V]; returns the DA counts written."""

    def write_watchdog_ms(self, watchdog_ms: int) -> None:
        """The PLC's heartbeat watchdog [ms] (D104)."""

    def heartbeat(self) -> int:
        """Heartbeat alone (PLC-side control, stop)."""

    def set_mode(self, mode: ControlMode | int) -> None:
        """0 stop, 1 PC-side voltage, 2 PLC-side PID."""

    def write_pid(self, setpoint_rpm: float, params: Fx3uPidParams) -> None:
        """PLC-side PID parameters and setpoint [r/min]."""

    def write_pid_setpoint(self, setpoint_rpm: float) -> int:
        """PLC-side PID setpoint alone [r/min]; returns the register value."""

    def read_pid_output_v(self) -> float:
        """PLC-side PID output converted to volts."""


@runtime_checkable
class WeighScale(Protocol):
    """The serial weigh scale."""

    @property
    def name(self) -> str: ...

    @property
    def settings(self) -> ScaleSettings:
        """Port, protocol, capacity [g]."""

    def connect(self) -> None: ...

    def close(self) -> None: ...

    def read(self) -> ScaleReading:
        """Immediate reading; ``stable`` False while the scale settles."""

    def read_stable(self, timeout_s: float = 5.0) -> ScaleReading:
        """A stable reading or ScaleUnstable after ``timeout_s``."""

    def tare(self, timeout_s: float = 5.0) -> float | None: ...

    def zero(self, timeout_s: float = 5.0) -> None: ...


@runtime_checkable
class FlowMeter(Protocol):
    """The liquid rig's RS-485 flowmeter."""

    @property
    def name(self) -> str: ...

    @property
    def link(self) -> ModbusLink: ...

    @property
    def settings(self) -> FlowmeterSettings:
        """Station (device id), registers, scaling."""

    def read_flow_m3_h(self) -> float: ...

    def read_total_m3(self) -> float: ...


@runtime_checkable
class PumpDrive(Protocol):
    """The liquid rig's VFD."""

    @property
    def name(self) -> str: ...

    @property
    def link(self) -> ModbusLink: ...

    @property
    def settings(self) -> VfdSettings:
        """Station, registers, maximum frequency [Hz]."""

    def set_frequency_hz(self, frequency_hz: float) -> int: ...

    def run(self) -> None: ...

    def stop(self) -> None: ...

    def read_output_frequency_hz(self) -> float: ...

    def read_comms_loss_stop(self) -> CommsLossStop:
        """What the drive does when the link is lost, as read from it."""

    def configure_comms_loss_stop(self) -> CommsLossStop:
        """Write the comms-loss stop and read it back."""
