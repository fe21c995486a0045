"""Variable-frequency drive of the liquid rig's hose pump, over Modbus RTU.

The register map comes from :class:`VfdSettings`. The defaults follow the widespread
Delta VFD-E/EL layout (0x2000 command word: 0x0012 run forward, 0x0001 stop; 0x2001
frequency command in 0.01 Hz; 0x2103 output frequency in 0.01 Hz) at station 2, so it
can share the RS-485 line with the flowmeter at station 1 — check the drive's manual and
parameters (communication source for command and frequency) on the bench.

Comms-loss stop: the drive's own watchdog stops the pump when the RS-485 master goes
quiet, whatever the PC does (a pulled cable stops a pump only this way). Delta VFD-E:
parameter 09-02 "transmission fault treatment" (register 0x0902; 1 = warn and ramp to
stop, 2 = warn and coast to stop) and 09-03 "time-out detection" (0x0903, 0.1 s units,
0 = off). :meth:`Vfd.configure_comms_loss_stop` writes and reads both back; the engine
talks to the drive every cycle (:meth:`Vfd.read_output_frequency_hz`), so the time-out
only runs out when the link is gone. Drives without the parameters: set both registers
to none; ``probe`` and the engine then warn that only the PC can stop the pump.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from control.text import Msg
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
    comms_fault_register: int | None = 0x0902
    comms_fault_stop_values: tuple[int, ...] = (1, 2)
    comms_fault_value: int = 1
    comms_timeout_register: int | None = 0x0903
    comms_timeout_scale_s: float = 0.1
    #: The drive stops this long after the last request it received [s].
    comms_timeout_s: float = 0.2

    def __post_init__(self) -> None:
        def bad(message: str) -> DeviceConfigError:
            return DeviceConfigError("vfd settings", message)

        def check_int(name: str, value: object, lo: int, hi: int) -> None:
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise bad(Msg("{name} must be an integer in [{lo}, {hi}], got {value!r}",
                              name=name, lo=lo, hi=hi, value=value))

        check_int("device_id", self.device_id, 1, 247)
        for name in ("frequency_register", "command_register", "run_forward_value",
                     "stop_value"):
            check_int(name, getattr(self, name), 0, 0xFFFF)
        if self.output_frequency_register is not None:
            check_int("output_frequency_register", self.output_frequency_register, 0, 0xFFFF)
        for name in ("comms_fault_register", "comms_timeout_register"):
            if getattr(self, name) is not None:
                check_int(name, getattr(self, name), 0, 0xFFFF)
        if (self.comms_fault_register is None) != (self.comms_timeout_register is None):
            raise bad(Msg("{field} and comms_timeout_register are set together "
                          "(both, or neither for a drive without a comms-loss stop)",
                          field="comms_fault_register"))
        check_int("comms_fault_value", self.comms_fault_value, 0, 0xFFFF)
        if self.comms_fault_value not in self.comms_fault_stop_values:
            raise bad(Msg("{field} must be one of the stop treatments {choices}, got "
                          "{value!r}", field="comms_fault_value",
                          choices=list(self.comms_fault_stop_values),
                          value=self.comms_fault_value))
        t, sc = self.comms_timeout_s, self.comms_timeout_scale_s
        if not isinstance(sc, int | float) or not math.isfinite(sc) or not 0 < sc <= 10:
            raise bad(Msg("{field} must be within (0, 10] s per count, got {value!r}",
                          field="comms_timeout_scale_s", value=sc))
        if isinstance(t, bool) or not isinstance(t, int | float) or not (
                math.isfinite(t) and sc <= t <= 60.0):
            raise bad(Msg("{field} must be within [{lo:g}, 60] s, got {value!r}",
                          field="comms_timeout_s", lo=sc, value=t))
        if self.frequency_register == self.command_register:
            raise bad(Msg("{field} and command_register must differ",
                          field="frequency_register"))
        if self.run_forward_value == self.stop_value:
            raise bad(Msg("{field} and stop_value must differ", field="run_forward_value"))
        if self.output_frequency_kind not in ("holding", "input"):
            raise bad(Msg("{field} must be 'holding' or 'input', got {value!r}",
                          field="output_frequency_kind", value=self.output_frequency_kind))
        for name in ("frequency_scale_hz", "output_frequency_scale_hz"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise bad(Msg("{name} must be a finite number > 0 Hz per count, got {value!r}",
                              name=name, value=value))
        m = self.max_frequency_hz
        if not isinstance(m, int | float) or not 0 < m <= MAX_DRIVE_FREQUENCY_HZ:
            raise bad(Msg("{field} must be within (0, {hi:g}] Hz, got {value!r}",
                          field="max_frequency_hz", hi=MAX_DRIVE_FREQUENCY_HZ, value=m))
        if round(m / self.frequency_scale_hz) > 0xFFFF:
            raise bad(Msg("{field} {value:g} Hz does not fit one register at "
                          "{frequency_scale_hz:g} Hz per count", field="max_frequency_hz",
                          value=m, frequency_scale_hz=self.frequency_scale_hz))


@dataclass(frozen=True)
class CommsLossStop:
    """What the drive does when its master goes quiet (read back from the drive)."""

    supported: bool
    treatment: int | None = None
    timeout_s: float | None = None
    stops: bool = False  # the treatment stops the pump and the time-out is on

    def describe(self) -> str:
        if not self.supported:
            return Msg("no comms-loss stop on this drive: only the PC can stop the pump")
        if not self.stops:
            return Msg("comms-loss stop OFF (treatment {treatment}, time-out {timeout_s:g} s): "
                       "a pulled cable leaves the pump running", treatment=self.treatment,
                       timeout_s=self.timeout_s or 0.0)
        return Msg("comms-loss stop on: stops {timeout_s:g} s after the link goes quiet",
                   timeout_s=self.timeout_s or 0.0)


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
            raise ValueError(Msg("frequency_hz must be within [0, {max_frequency_hz:g}] Hz, "
                                 "got {frequency_hz!r}",
                                 max_frequency_hz=s.max_frequency_hz, frequency_hz=frequency_hz))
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

    def read_comms_loss_stop(self) -> CommsLossStop:
        """The drive's comms-loss treatment and time-out as it holds them."""
        s = self.settings
        if s.comms_fault_register is None or s.comms_timeout_register is None:
            return CommsLossStop(False)
        treatment = self.link.read_holding(s.comms_fault_register, 1, s.device_id)[0]
        timeout = self.link.read_holding(s.comms_timeout_register, 1, s.device_id)[0] \
            * s.comms_timeout_scale_s
        return CommsLossStop(True, treatment, timeout,
                             treatment in s.comms_fault_stop_values and timeout > 0)

    def configure_comms_loss_stop(self) -> CommsLossStop:
        """Write the configured treatment and time-out, read them back; the read-back
        state, or DeviceConfigError when the drive does not hold what was written."""
        s = self.settings
        if s.comms_fault_register is None or s.comms_timeout_register is None:
            return CommsLossStop(False)
        raw = round(s.comms_timeout_s / s.comms_timeout_scale_s)
        self.link.write_register(s.comms_fault_register, s.comms_fault_value, s.device_id)
        self.link.write_register(s.comms_timeout_register, raw, s.device_id)
        got = self.read_comms_loss_stop()
        if got.treatment != s.comms_fault_value or round(
                (got.timeout_s or 0.0) / s.comms_timeout_scale_s) != raw:
            raise DeviceConfigError(self.name, Msg(
                "comms-loss stop not taken: wrote treatment {treatment} and time-out "
                "{timeout_s:g} s, the drive holds {held_treatment} and {held_timeout_s:g} s "
                "(parameters locked?)", treatment=s.comms_fault_value,
                timeout_s=s.comms_timeout_s, held_treatment=got.treatment,
                held_timeout_s=got.timeout_s or 0.0))
        return got

    def read_output_frequency_hz(self) -> float:
        """Output frequency in Hz; DeviceConfigError when no read-back register is set."""
        s = self.settings
        if s.output_frequency_register is None:
            raise DeviceConfigError(self.name, Msg("no output_frequency_register configured"))
        read = (self.link.read_input if s.output_frequency_kind == "input"
                else self.link.read_holding)
        raw = read(s.output_frequency_register, 1, s.device_id)[0]
        return raw * s.output_frequency_scale_hz
