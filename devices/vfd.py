"""Variable-frequency drive of the liquid rig's hose pump, over Modbus RTU.

The register map comes from :class:`VfdSettings`. The defaults follow the widespread
Delta VFD-E/EL layout (0x2000 command word: 0x0012 run forward, 0x0001 stop; 0x2001
frequency command in 0.01 Hz; 0x2103 output frequency in 0.01 Hz) at station 2, so it
can share the RS-485 line with the flowmeter at station 1 — check the drive's manual and
parameters (communication source for command and frequency) on the bench.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from devices.errors import DeviceConfigError
from devices.modbus import ModbusLink

MAX_DRIVE_FREQUENCY_HZ = 400.0  # the rig's VFD range is 0–400 Hz


@dataclass(frozen=True)
class VfdSettings:
    """Registers and scaling. ``frequency_scale_hz`` is Hz per register count."""

    device_id: int = 2
    frequency_register: int = 0x2001
    frequency_scale_hz: float = 0.01
    command_register: int = 0x2000
    run_forward_value: int = 0x0012
    stop_value: int = 0x0001
    output_frequency_register: int | None = 0x2103
    output_frequency_scale_hz: float = 0.01
    output_frequency_kind: Literal["holding", "input"] = "holding"
    max_frequency_hz: float = 50.0

    def __post_init__(self) -> None:
        def bad(message: str) -> DeviceConfigError:
            return DeviceConfigError("vfd settings", message)

        def check_int(name: str, value: object, lo: int, hi: int) -> None:
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise bad(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")

        check_int("device_id", self.device_id, 1, 247)
        for name in ("frequency_register", "command_register", "run_forward_value",
                     "stop_value"):
            check_int(name, getattr(self, name), 0, 0xFFFF)
        if self.output_frequency_register is not None:
            check_int("output_frequency_register", self.output_frequency_register, 0, 0xFFFF)
        if self.frequency_register == self.command_register:
            raise bad("frequency_register and command_register must differ")
        if self.run_forward_value == self.stop_value:
            raise bad("run_forward_value and stop_value must differ")
        if self.output_frequency_kind not in ("holding", "input"):
            raise bad("output_frequency_kind must be 'holding' or 'input', "
                      f"got {self.output_frequency_kind!r}")
        for name in ("frequency_scale_hz", "output_frequency_scale_hz"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise bad(f"{name} must be a finite number > 0 Hz per count, got {value!r}")
        m = self.max_frequency_hz
        if not isinstance(m, int | float) or not 0 < m <= MAX_DRIVE_FREQUENCY_HZ:
            raise bad(f"max_frequency_hz must be within (0, {MAX_DRIVE_FREQUENCY_HZ:g}] Hz, "
                      f"got {m!r}")
        if round(m / self.frequency_scale_hz) > 0xFFFF:
            raise bad(f"max_frequency_hz {m:g} Hz does not fit one register at "
                      f"{self.frequency_scale_hz:g} Hz per count")


class Vfd:
    """Frequency setpoint, run/stop and output-frequency read-back."""

    def __init__(self, link: ModbusLink, settings: VfdSettings | None = None,
                 name: str = "vfd") -> None:
        self.link = link
        self.settings = settings if settings is not None else VfdSettings()
        self.name = name

    def set_frequency_hz(self, frequency_hz: float) -> int:
        """Write the frequency command; ValueError outside [0, max_frequency_hz].
        Returns the raw register value."""
        s = self.settings
        if isinstance(frequency_hz, bool) or not isinstance(frequency_hz, int | float) or not (
                0.0 <= frequency_hz <= s.max_frequency_hz):
            raise ValueError(f"frequency_hz must be within [0, {s.max_frequency_hz:g}] Hz, "
                             f"got {frequency_hz!r}")
        raw = round(frequency_hz / s.frequency_scale_hz)
        self.link.write_register(s.frequency_register, raw, s.device_id)
        return raw

    def run(self) -> None:
        """Run forward at the commanded frequency."""
        s = self.settings
        self.link.write_register(s.command_register, s.run_forward_value, s.device_id)

    def stop(self) -> None:
        """Ramp to stop (per the drive's stop mode)."""
        s = self.settings
        self.link.write_register(s.command_register, s.stop_value, s.device_id)

    def read_output_frequency_hz(self) -> float:
        """Output frequency in Hz; DeviceConfigError when no read-back register is set."""
        s = self.settings
        if s.output_frequency_register is None:
            raise DeviceConfigError(self.name, "no output_frequency_register configured")
        read = (self.link.read_input if s.output_frequency_kind == "input"
                else self.link.read_holding)
        raw = read(s.output_frequency_register, 1, s.device_id)[0]
        return raw * s.output_frequency_scale_hz
