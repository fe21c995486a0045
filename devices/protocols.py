"""What the engine needs from a rig's devices, as small Protocols (units in names).

The real drivers (:mod:`devices.fx3u`, :mod:`devices.scale`, :mod:`devices.flowmeter`,
:mod:`devices.vfd`) satisfy these structurally; the simulated bench is reached through
the same drivers over its protocol servers, so the engine never knows which it has.
Every method raises only :mod:`devices.errors` types.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from devices.fx3u import ControlMode, Fx3uPidParams, PlcInputs
from devices.scale import ScaleReading


@runtime_checkable
class MeteringPlc(Protocol):
    """The granular rig's PLC: pulse counters in, DA voltage or PLC-side PID out."""

    name: str

    def read_inputs(self) -> PlcInputs:
        """Wheel and shaft counters, last shaft edge period [s], PLC clock [ms], status."""

    def write_cycle(self, voltage_v: float) -> int:
        """Heartbeat + DA command [V] for one PC-side cycle; returns the heartbeat."""

    def heartbeat(self) -> int:
        """Heartbeat alone (PLC-side control, stop)."""

    def set_mode(self, mode: ControlMode | int) -> None:
        """0 stop, 1 PC-side voltage, 2 PLC-side PID."""

    def write_pid(self, setpoint_rpm: float, params: Fx3uPidParams) -> None:
        """PLC-side PID parameters and setpoint [r/min]."""

    def read_pid_output_v(self) -> float:
        """PLC-side PID output converted to volts."""


@runtime_checkable
class WeighScale(Protocol):
    name: str

    def read(self) -> ScaleReading:
        """Immediate reading; ``stable`` False while the scale settles."""

    def read_stable(self, timeout_s: float = 5.0) -> ScaleReading:
        """A stable reading or ScaleUnstable after ``timeout_s``."""

    def tare(self, timeout_s: float = 5.0) -> float | None: ...

    def zero(self, timeout_s: float = 5.0) -> None: ...


@runtime_checkable
class FlowMeter(Protocol):
    name: str

    def read_flow_m3_h(self) -> float: ...

    def read_total_m3(self) -> float: ...


@runtime_checkable
class PumpDrive(Protocol):
    name: str

    def set_frequency_hz(self, frequency_hz: float) -> int: ...

    def run(self) -> None: ...

    def stop(self) -> None: ...

    def read_output_frequency_hz(self) -> float: ...
