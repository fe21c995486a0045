"""Mitsubishi FX3U driver (Modbus RTU via FX3U-485ADP-MB or TCP via FX3U-ENET-P502).

D n is holding register n (0–7999; confirm the 485ADP-MB/P502 device mapping once on
the bench). Default layout (:class:`Fx3uRegisterMap`; 32-bit values low word first):

====================  ========  =====  ==================================================
item                  D         words  meaning
====================  ========  =====  ==================================================
heartbeat             D100      1      PC increments every cycle (wraps at 65535)
da_command            D101      1      DA raw for mode 1 (PC-side voltage)
control_mode          D102      1      0 stop, 1 PC-side voltage, 2 PLC-side PID
pid_setpoint          D103      1      PID SV, shaft speed in PV counts (0.1 r/min)
watchdog_ms           D104      1      heartbeat watchdog time [ms] (PC writes; 0 = 250)
wheel_count_1         D200-201  2      wheel sensor 1 pulses, free running
wheel_count_2         D202-203  2      wheel sensor 2 pulses, free running
shaft_count           D204-205  2      shaft pulses, free running
shaft_period          D206-207  2      last edge-to-edge shaft period, 0.1 ms; 0 = none
plc_clock_ms          D208-209  2      PLC millisecond clock, free running
status                D210      1      bit0 watchdog tripped, bit1 DA clamp active
pid_output            D211      1      PID MV, DA raw
da_applied            D212      1      DA raw actually written (after mode/clamp/trip)
shaft_edge_time       D213-214  2      time of the last shaft edge, 0.1 ms ticks (D254)
program_version       D215      1      the PLC program's version (K200 = 2.00)
heartbeat_seen_ms     D216-217  2      PLC clock [ms] at the last heartbeat change
watchdog_trip_ms      D218-219  2      PLC clock [ms] at the last watchdog trip
pid_block             D300-328  29     PID instruction parameters S3..S3+28
====================  ========  =====  ==================================================

D200–D214 is contiguous: :meth:`Fx3uPlc.read_inputs` is one FC 03 of 15 registers.
The edge time and the period come from the same interrupt, so the controller knows the
exact interval ``[edge - period, edge]`` the measured mean speed covers
(control.hall_kernel).
Counters and clock wrap; take differences with :func:`count_delta` (modulo 2**32).

The program the PLC runs is ``plc/fertibench-fx3u.il`` (instruction list: heartbeat
watchdog, mode switch and clamp, counters, clock and edge period, PLC-side PID). It
writes its version to D215 (:data:`PROGRAM_VERSION`; a test keeps listing and constant
equal), and stamps the PLC clock at each heartbeat change (D216-217) and at a watchdog
trip (D218-219), so commissioning measures the trip time on the PLC's own clock:
:meth:`Fx3uPlc.read_identity`, :meth:`Fx3uPlc.check_program`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import IntEnum

# ``name as name``: re-exported, part of the driver's public names.
from control.sensors import count_delta as count_delta
from control.text import Msg
from devices.errors import DeviceConfigError, DeviceError, DeviceProtocolError
from devices.fx3u_params import DaScaling as DaScaling
from devices.fx3u_params import Fx3uPidParams as Fx3uPidParams
from devices.fx3u_params import PidGains as PidGains
from devices.fx3u_params import from_fx3u_pid as from_fx3u_pid
from devices.fx3u_params import to_fx3u_pid as to_fx3u_pid
from devices.modbus import ModbusLink, WordOrder, decode_uint32

PID_BLOCK_WORDS = 29  # S3..S3+28 per the FX3U analog manual's parameter list
_WIDTHS = {"wheel_count_1": 2, "wheel_count_2": 2, "shaft_count": 2, "shaft_period": 2,
           "plc_clock_ms": 2, "shaft_edge_time": 2, "heartbeat_seen_ms": 2,
           "watchdog_trip_ms": 2, "pid_block": PID_BLOCK_WORDS}
_READ_FIELDS = ("wheel_count_1", "wheel_count_2", "shaft_count", "shaft_period",
                "plc_clock_ms", "status", "pid_output", "da_applied", "shaft_edge_time")
#: The ladder's heartbeat watchdog time [ms]: default (also when D104 is 0) and range.
WATCHDOG_DEFAULT_MS = 250
WATCHDOG_MIN_MS = 50
WATCHDOG_MAX_MS = 2000
STATUS_WATCHDOG_TRIPPED = 1 << 0
STATUS_CLAMP_ACTIVE = 1 << 1
#: The version of ``plc/fertibench-fx3u.il`` this driver speaks (D215; K200 = "2.00").
PROGRAM_VERSION = 200
PROGRAM_FILE = "plc/fertibench-fx3u.il"
#: The device name of the register map's errors.
_MAP_NAME = "fx3u register map"
_MAX_READ = 125  # Modbus limit of one FC 03


class ControlMode(IntEnum):
    """Value of the control-mode word."""

    STOP = 0
    PC_VOLTAGE = 1
    PLC_PID = 2


@dataclass(frozen=True)
class Fx3uRegisterMap:
    """D-register addresses (see the module table); 32-bit items use two words."""

    heartbeat: int = 100
    da_command: int = 101
    control_mode: int = 102
    pid_setpoint: int = 103
    watchdog_ms: int = 104
    wheel_count_1: int = 200
    wheel_count_2: int = 202
    shaft_count: int = 204
    shaft_period: int = 206
    plc_clock_ms: int = 208
    status: int = 210
    pid_output: int = 211
    da_applied: int = 212
    shaft_edge_time: int = 213
    program_version: int = 215
    heartbeat_seen_ms: int = 216
    watchdog_trip_ms: int = 218
    pid_block: int = 300
    word_order: WordOrder = "little"

    def __post_init__(self) -> None:
        if self.word_order not in ("big", "little"):
            raise DeviceConfigError(_MAP_NAME, Msg(
                "{name} must be 'big' or 'little', got {value!r}", name="word_order",
                value=self.word_order))
        spans = []
        for f in fields(self):
            if f.name == "word_order":
                continue
            start, width = getattr(self, f.name), _WIDTHS.get(f.name, 1)
            if isinstance(start, bool) or not isinstance(start, int) or not (
                    0 <= start <= 8000 - width):
                raise DeviceConfigError(_MAP_NAME, Msg(
                    "{name} must be a D address in [0, {hi}] ({width} words), got {value!r}",
                    name=f.name, hi=8000 - width, width=width, value=start))
            spans.append((start, start + width - 1, f.name))
        spans.sort()
        for (_, end, name), (start, _, other) in zip(spans, spans[1:], strict=False):
            if start <= end:
                raise DeviceConfigError(_MAP_NAME, Msg(
                    "{name} (D{start}) overlaps {other} (ends D{end})",
                    name=other, start=start, other=name, end=end))

    def width(self, item: str) -> int:
        """Words used by ``item`` (1, 2, or PID_BLOCK_WORDS)."""
        return _WIDTHS.get(item, 1)


@dataclass(frozen=True)
class PlcInputs:
    """One snapshot of the read block. Counts are raw free-running 32-bit values."""

    wheel_pulses_1: int
    wheel_pulses_2: int
    shaft_pulses: int
    shaft_period_s: float | None  # last edge-to-edge period; None before the first pulse
    plc_clock_ms: int
    watchdog_tripped: bool
    clamp_active: bool
    status_word: int
    pid_output_raw: int
    da_applied_v: float
    shaft_period_raw: int = 0  # the period register in 0.1 ms (0 = none)
    shaft_edge_raw: int = 0  # time of the last edge, 0.1 ms ticks (wraps at 2**32)


def format_version(raw: int) -> str:
    """``200`` -> ``"2.00"``; 0 (a register nobody writes) -> ``"none (D215 = 0)"``."""
    return f"{raw // 100}.{raw % 100:02d}" if raw else "none (0)"


class ProgramMismatch(DeviceError):
    """The PLC answers but runs another program version than this fertibench speaks."""


@dataclass(frozen=True)
class PlcIdentity:
    """What the program says about itself and its watchdog (commissioning, connect).

    ``heartbeat_seen_ms``/``watchdog_trip_ms``: the PLC clock [ms] stamped at the last
    heartbeat change and at the last trip (0 before any); ``watchdog_ms``: the time the
    ladder runs (D104, 0 read as its 250 ms default)."""

    program_version: int
    watchdog_ms: int
    plc_clock_ms: int
    heartbeat_seen_ms: int
    watchdog_trip_ms: int
    status_word: int

    @property
    def watchdog_tripped(self) -> bool:
        return bool(self.status_word & STATUS_WATCHDOG_TRIPPED)


class Fx3uPlc:
    """Driver for the FX3U ladder documented above, over a :class:`ModbusLink`."""

    def __init__(self, link: ModbusLink, register_map: Fx3uRegisterMap | None = None,
                 scaling: DaScaling | None = None, name: str = "fx3u", *, device_id: int = 1,
                 pv_counts_per_rpm: float = 10.0, heartbeat_start: int = 0) -> None:
        """``heartbeat_start``: last heartbeat value, so a restarted PC can continue
        the sequence the PLC saw (the next write is ``heartbeat_start + 1``)."""
        self.link = link
        self.map = register_map if register_map is not None else Fx3uRegisterMap()
        self.scaling = scaling if scaling is not None else DaScaling()
        self.name = name
        if isinstance(device_id, bool) or not isinstance(device_id, int) or not (
                1 <= device_id <= 247):
            raise DeviceConfigError(name, Msg("{field} must be in [1, 247], got {value!r}",
                                              field="device_id", value=device_id))
        self.device_id = device_id
        if not isinstance(pv_counts_per_rpm, int | float) or not (
                math.isfinite(pv_counts_per_rpm) and pv_counts_per_rpm > 0):
            raise DeviceConfigError(name, Msg("{field} must be > 0, got {value!r}",
                                              field="pv_counts_per_rpm",
                                              value=pv_counts_per_rpm))
        self.pv_counts_per_rpm = float(pv_counts_per_rpm)
        if isinstance(heartbeat_start, bool) or not isinstance(heartbeat_start, int) or not (
                0 <= heartbeat_start <= 0xFFFF):
            raise DeviceConfigError(name, Msg("{field} must be in [0, 65535], got {value!r}",
                                              field="heartbeat_start", value=heartbeat_start))
        self._heartbeat = heartbeat_start
        self._chunks = self._plan_reads()

    def _plan_reads(self) -> list[tuple[int, int]]:
        """Fewest (start, count) reads covering the read-side items (gaps are read too:
        every D register exists)."""
        items = sorted((getattr(self.map, f), self.map.width(f)) for f in _READ_FIELDS)
        chunks: list[tuple[int, int]] = []
        for start, width in items:
            if chunks and start + width - chunks[-1][0] <= _MAX_READ:
                first = chunks[-1][0]
                chunks[-1] = (first, max(chunks[-1][1], start + width - first))
            else:
                chunks.append((start, width))
        return chunks

    def read_inputs(self) -> PlcInputs:
        """Counters, period, PLC clock and status in one read (default map)."""
        words: dict[int, int] = {}
        for start, count in self._chunks:
            regs = self.link.read_holding(start, count, self.device_id)
            words.update(zip(range(start, start + count), regs, strict=True))
        m = self.map

        def u32(address: int) -> int:
            return decode_uint32([words[address], words[address + 1]], m.word_order)

        period = u32(m.shaft_period)
        status = words[m.status]
        return PlcInputs(
            wheel_pulses_1=u32(m.wheel_count_1), wheel_pulses_2=u32(m.wheel_count_2),
            shaft_pulses=u32(m.shaft_count), shaft_period_s=period * 1e-4 if period else None,
            plc_clock_ms=u32(m.plc_clock_ms),
            watchdog_tripped=bool(status & STATUS_WATCHDOG_TRIPPED),
            clamp_active=bool(status & STATUS_CLAMP_ACTIVE), status_word=status,
            pid_output_raw=_signed16(words[m.pid_output]),
            da_applied_v=self.scaling.to_voltage_v(_signed16(words[m.da_applied])),
            shaft_period_raw=period, shaft_edge_raw=u32(m.shaft_edge_time))

    def _u32(self, address: int) -> int:
        words = self.link.read_holding(address, 2, self.device_id)
        return decode_uint32(list(words), self.map.word_order)

    def read_identity(self) -> PlcIdentity:
        """Program version, watchdog time, clock, status and the watchdog's stamps."""
        m = self.map
        version = self.link.read_holding(m.program_version, 1, self.device_id)[0]
        status = self.link.read_holding(m.status, 1, self.device_id)[0]
        return PlcIdentity(version, self.read_watchdog_ms(), self._u32(m.plc_clock_ms),
                           self._u32(m.heartbeat_seen_ms), self._u32(m.watchdog_trip_ms),
                           status)

    def check_program(self) -> int:
        """The program version (D215); :class:`ProgramMismatch` naming both versions
        when it is not :data:`PROGRAM_VERSION`."""
        raw = self.link.read_holding(self.map.program_version, 1, self.device_id)[0]
        if raw != PROGRAM_VERSION:
            raise ProgramMismatch(self.name, (
                f"the PLC runs program version {format_version(raw)} "
                f"(D{self.map.program_version}), this fertibench needs "
                f"{format_version(PROGRAM_VERSION)}: download {PROGRAM_FILE} to the PLC "
                "(or run the fertibench that matches its program)"))
        return raw

    def _next_heartbeat(self) -> int:
        self._heartbeat = (self._heartbeat + 1) & 0xFFFF
        return self._heartbeat

    def heartbeat(self) -> int:
        """Write the next heartbeat value (1, 2, … wrapping at 65535); returns it."""
        value = self._next_heartbeat()
        self.link.write_register(self.map.heartbeat, value, self.device_id)
        return value

    def write_watchdog_ms(self, watchdog_ms: int) -> None:
        """Set the ladder's heartbeat watchdog time [ms] (D104; 50-2000)."""
        if isinstance(watchdog_ms, bool) or not isinstance(watchdog_ms, int) or not (
                WATCHDOG_MIN_MS <= watchdog_ms <= WATCHDOG_MAX_MS):
            raise ValueError(Msg("{name} must be an integer in [{lo}, {hi}] ms, got {value!r}",
                                 name="watchdog_ms", lo=WATCHDOG_MIN_MS, hi=WATCHDOG_MAX_MS,
                                 value=watchdog_ms))
        self.link.write_register(self.map.watchdog_ms, watchdog_ms, self.device_id)

    def read_watchdog_ms(self) -> int:
        """The watchdog time the ladder runs [ms] (0 in D104 means its default, 250)."""
        raw = self.link.read_holding(self.map.watchdog_ms, 1, self.device_id)[0]
        return raw if raw >= WATCHDOG_MIN_MS else WATCHDOG_DEFAULT_MS

    def write_voltage(self, voltage_v: float) -> int:
        """Command ``voltage_v`` (mode 1). ValueError outside the DA range; returns raw."""
        raw = self.scaling.to_raw(voltage_v)
        self.link.write_register(self.map.da_command, raw, self.device_id)
        return raw

    def write_cycle(self, voltage_v: float) -> int:
        """Heartbeat + voltage for one control cycle, in one FC 16 when the two words
        are adjacent (default map); returns the heartbeat value written."""
        raw = self.scaling.to_raw(voltage_v)
        value = self._next_heartbeat()
        hb, da = self.map.heartbeat, self.map.da_command
        if da == hb + 1:
            self.link.write_registers(hb, [value, raw], self.device_id)
        else:
            self.link.write_register(hb, value, self.device_id)
            self.link.write_register(da, raw, self.device_id)
        return value

    def set_mode(self, mode: ControlMode | int) -> None:
        """Write the control mode (a latched watchdog trip is re-armed by mode STOP with
        a live heartbeat, see ladder rung 1)."""
        try:
            mode = ControlMode(mode)
        except ValueError:
            raise ValueError(Msg("{field} must be one of {choices}, got {value!r}", field="mode",
                                 choices=[int(m) for m in ControlMode], value=mode)) from None
        self.link.write_register(self.map.control_mode, int(mode), self.device_id)

    def read_mode(self) -> ControlMode:
        """The control-mode word as the PLC holds it."""
        value = self.link.read_holding(self.map.control_mode, 1, self.device_id)[0]
        try:
            return ControlMode(value)
        except ValueError:
            raise DeviceProtocolError(self.name, Msg(
                "control mode D{register} holds {value}, not a known mode",
                register=self.map.control_mode, value=value)) from None

    def write_pid_setpoint(self, setpoint_rpm: float) -> int:
        """PID SV in r/min (stored as PV counts, 0..32767); returns the raw value."""
        hi = 32767 / self.pv_counts_per_rpm
        if not isinstance(setpoint_rpm, int | float) or not 0 <= setpoint_rpm <= hi:
            raise ValueError(Msg("setpoint_rpm must be within [0, {hi:g}] r/min, got "
                                 "{setpoint_rpm!r}",
                                 hi=hi, setpoint_rpm=setpoint_rpm))
        raw = round(setpoint_rpm * self.pv_counts_per_rpm)
        self.link.write_register(self.map.pid_setpoint, raw, self.device_id)
        return raw

    def write_pid(self, setpoint_rpm: float, params: Fx3uPidParams) -> None:
        """Write the PID parameter block (S3..S3+6, limits S3+22/23) and the setpoint."""
        words = params.block_words()
        base = self.map.pid_block
        self.link.write_registers(base, [words[i] for i in range(7)], self.device_id)
        self.link.write_registers(base + 22, [words[22], words[23]], self.device_id)
        self.write_pid_setpoint(setpoint_rpm)

    def read_pid_output_v(self) -> float:
        """The PID MV register converted to volts through the DA scaling."""
        raw = self.link.read_holding(self.map.pid_output, 1, self.device_id)[0]
        return self.scaling.to_voltage_v(_signed16(raw))


def _signed16(word: int) -> int:
    # D registers are signed 16-bit; Modbus carries them as unsigned words.
    return word - 0x10000 if word & 0x8000 else word
