"""The simulated FX3U: the program ``plc/fertibench-fx3u.il`` run against the bench
physics, behind a real Modbus TCP server on 127.0.0.1 (so the real driver talks to it).

Each :meth:`SimulatedPlc.tick` is one PLC scan of ``dt_s`` simulated seconds:

1. heartbeat watchdog: if the heartbeat word has not changed for ``watchdog_ms`` (of
   bench time; on a real or scaled clock of real time too, see ``real_time_floor``) the
   trip latches (DA forced to 0, status bit0); it re-arms only with a live heartbeat
   *and* mode 0 (stop), exactly as the listing's rung 3, which also stamps the PLC clock
   at each heartbeat change (D216) and at the trip (D218); D215 holds the program
   version (``program_version``);
2. mode switch and clamp: mode 1 outputs the PC's DA command, mode 2 the PLC-side PID,
   anything else (or a trip) 0; the value is clamped to the DA raw range (status bit1);
3. physics advance with the applied voltage; counters, edge period, last edge time and
   the PLC clock (rounded to the ms) are copied into their D registers (32-bit, low word
   first, wrapping);
4. PLC-side PID: every PID sample time a PID runs on PV = 1 500 000 / D206 in
   0.1 r/min (0 after 6 s without an edge), with the parameters read from the PID block
   and converted by :func:`devices.fx3u.from_fx3u_pid`. The FX3U's own velocity-form
   algorithm is stood in for by :class:`control.pid.PID` (derivative on PV, clamped to
   the block's output limits): same gains, not bit-identical rounding.
"""

from __future__ import annotations

import math
import time

from control.pid import PID
from control.text import Msg
from devices.fx3u import (
    PID_BLOCK_WORDS,
    PROGRAM_VERSION,
    STATUS_CLAMP_ACTIVE,
    STATUS_WATCHDOG_TRIPPED,
    WATCHDOG_DEFAULT_MS,
    ControlMode,
    DaScaling,
    Fx3uPidParams,
    Fx3uRegisterMap,
    from_fx3u_pid,
)
from devices.modbus import encode_uint32
from devices.sim.faults import ModbusFaults
from devices.sim.modbus_server import ModbusSimServer, SimDeviceSpec
from devices.sim.physics import GranularBench

#: A shaft edge older than this [s] means the shaft stands still (PV = 0), rung 5.
STALL_AFTER_S = 6.0


class SimulatedPlc:
    """FX3U ladder + :class:`GranularBench` behind a Modbus TCP server."""

    def __init__(self, bench: GranularBench, *, register_map: Fx3uRegisterMap | None = None,
                 scaling: DaScaling | None = None, port: int = 0, device_id: int = 1,
                 faults: ModbusFaults | None = None,
                 watchdog_ms: float = WATCHDOG_DEFAULT_MS,
                 pv_counts_per_rpm: float = 10.0,
                 program_version: int = PROGRAM_VERSION) -> None:
        """``program_version``: what D215 holds (another value plays a PLC loaded with
        another program: the engine must refuse it)."""
        if isinstance(program_version, bool) or not isinstance(program_version, int) or \
                not 0 <= program_version <= 0xFFFF:
            raise ValueError(Msg("program_version must be a whole number within [0, 65535], "
                                 "got {program_version!r}",
                                 program_version=program_version))
        self.program_version = program_version
        self.bench = bench
        self.map = register_map or Fx3uRegisterMap()
        self.scaling = scaling or DaScaling()
        self.device_id = device_id
        self.watchdog_s = watchdog_ms / 1000.0
        self.pv_counts_per_rpm = pv_counts_per_rpm
        self.faults = faults or ModbusFaults()
        top = max(getattr(self.map, f) for f in ("pid_block", "shaft_edge_time")) + PID_BLOCK_WORDS
        self.server = ModbusSimServer(
            [SimDeviceSpec(device_id, holding=((0, min(8000, top + 1)),))],
            transport="tcp", host="127.0.0.1", port=port, faults=self.faults, name="sim-plc")
        self._last_heartbeat: int | None = None
        self._heartbeat_seen_s = 0.0
        self._heartbeat_seen_real_s = time.monotonic()
        #: Also wait ``watchdog_ms`` of *real* time before tripping (the bench ticks on a
        #: real or scaled clock: :meth:`SimulatedBench.start_ticking`). The host's
        #: exchanges take real milliseconds; at 20x a 250 ms watchdog of bench time
        #: would be 12.5 ms of real time, tripped by any scheduling hiccup, not by a
        #: dead loop. Off on the stepped clock, where real time means nothing.
        self.real_time_floor = False
        self.tripped = False
        #: PLC clock [ms] stamped at the last heartbeat change and the last trip (D216,
        #: D218), as the ladder's rung 3 does at its scan.
        self.heartbeat_seen_ms = 0
        self.trip_ms = 0
        self._pid: PID | None = None
        self._pid_params: tuple[int, ...] | None = None
        self._pid_due_s = 0.0
        self._pid_output_raw = 0
        self.applied_raw = 0

    # lifecycle ----------------------------------------------------------------------
    @property
    def port(self) -> int:
        return self.server.port

    def start(self) -> SimulatedPlc:
        self.server.start()
        self._publish(0, False)
        return self

    def stop(self) -> None:
        self.server.stop()

    # one scan -----------------------------------------------------------------------
    def _word(self, words: list[int], base: int, item: str) -> int:
        address: int = getattr(self.map, item)  # a register of the map, by field name
        return words[address - base]

    def tick(self, dt_s: float, max_scan_s: float | None = None) -> None:
        """Advance ``dt_s`` simulated seconds (see the module docstring).

        The command words are read once and the result registers written once; the
        physics (and the PLC-side PID) run in scans of at most ``max_scan_s`` inside. A
        real FX3U scans every few ms, but what it reads from Modbus can change only
        between two requests, so one read per call is exact for the engine's traffic.
        """
        m = self.map
        base = min(m.heartbeat, m.da_command, m.control_mode, m.pid_setpoint, m.watchdog_ms)
        top = max(m.heartbeat, m.da_command, m.control_mode, m.pid_setpoint, m.watchdog_ms)
        words = self.server.get_registers(base, top - base + 1, self.device_id)
        heartbeat = self._word(words, base, "heartbeat")
        # D104 as the ladder reads it: 10 ms timer units, unset or < 50 ms -> the default.
        preset = self._word(words, base, "watchdog_ms") // 10
        watchdog_s = preset / 100.0 if preset > 4 else self.watchdog_s
        mode = self._word(words, base, "control_mode")
        live = heartbeat != self._last_heartbeat
        real_now = time.monotonic()
        if live:
            self._last_heartbeat, self._heartbeat_seen_s = heartbeat, self.bench.time_s
            self._heartbeat_seen_real_s = real_now
            self.heartbeat_seen_ms = round(self.bench.time_s * 1000.0)
        real_stale = not self.real_time_floor \
            or real_now - self._heartbeat_seen_real_s > watchdog_s
        steps = ticks(dt_s, max_scan_s or dt_s)
        raw = clamped = 0
        for step in steps:
            now = self.bench.time_s
            # Rung 3: heartbeat watchdog (simulated time, like the PLC's own timer).
            if now - self._heartbeat_seen_s > watchdog_s and real_stale:
                if not self.tripped:
                    self.trip_ms = round(now * 1000.0)
                self.tripped = True
            if live and mode == ControlMode.STOP:
                self.tripped = False
            # Rungs 5-6 (before the DA selection so mode 2 uses this scan's MV).
            if mode == ControlMode.PLC_PID and not self.tripped:
                self._run_pid(now, self._word(words, base, "pid_setpoint"))
            else:
                self._pid = None
            # Rung 7: mode switch and clamp.
            if self.tripped:
                raw = 0
            elif mode == ControlMode.PC_VOLTAGE:
                raw = _signed16(self._word(words, base, "da_command"))
            elif mode == ControlMode.PLC_PID:
                raw = self._pid_output_raw
            else:
                raw = 0
            clamped = min(max(raw, self.scaling.raw_min), self.scaling.raw_max)
            self.applied_raw = clamped
            voltage = min(max(self.scaling.to_voltage_v(clamped), 0.0),
                          self.bench.motor.max_voltage_v)
            self.bench.tick(step, voltage)
        self._publish(clamped, clamped != raw)

    def _publish(self, applied_raw: int, clamp: bool) -> None:
        """Rungs 1, 2, 4 and 7: version, clock, counters, period and status into the D
        registers."""
        m, b = self.map, self.bench
        values: dict[int, int] = {}

        def put32(address: int, value: int) -> None:
            lo, hi = encode_uint32(value % 2**32, m.word_order)
            values[address], values[address + 1] = lo, hi

        put32(m.wheel_count_1, b.wheel_1.count)
        put32(m.wheel_count_2, b.wheel_2.count)
        put32(m.shaft_count, b.shaft.count)
        put32(m.shaft_period, b.shaft.period_raw)
        put32(m.shaft_edge_time, b.shaft.edge_raw)
        put32(m.plc_clock_ms, round(b.time_s * 1000.0))
        put32(m.heartbeat_seen_ms, self.heartbeat_seen_ms)
        put32(m.watchdog_trip_ms, self.trip_ms)
        values[m.program_version] = self.program_version
        values[m.status] = ((STATUS_WATCHDOG_TRIPPED if self.tripped else 0)
                            | (STATUS_CLAMP_ACTIVE if clamp else 0))
        values[m.pid_output] = self._pid_output_raw & 0xFFFF
        values[m.da_applied] = applied_raw & 0xFFFF
        for start, run in _runs(values):
            self.server.set_registers(start, run, self.device_id)

    def _pv_rpm(self, now: float) -> float:
        """PV as the ladder computes it: speed from the last edge period, 0 when stale."""
        b = self.bench
        if b.shaft.period_s is None or b.shaft.last_edge_s is None:
            return 0.0
        if now - b.shaft.last_edge_s > STALL_AFTER_S:
            return 0.0
        raw_period = max(1, b.shaft.period_raw)
        pv_counts = 1_500_000 // raw_period  # 0.1 r/min, integer division as DDIV
        return pv_counts / self.pv_counts_per_rpm

    def _run_pid(self, now: float, setpoint_raw: int) -> None:
        m = self.map
        block = tuple(self.server.get_registers(m.pid_block, PID_BLOCK_WORDS, self.device_id))
        if block != self._pid_params or self._pid is None:
            lo_raw, hi_raw = _signed16(block[23]), _signed16(block[22])
            if hi_raw <= lo_raw:  # limits not written yet: the DA range
                lo_raw, hi_raw = self.scaling.raw_min, self.scaling.raw_max
            params = Fx3uPidParams(
                kp_percent=max(1, block[3]), ti_100ms=block[4], td_10ms=block[6],
                sample_time_ms=max(1, block[0]), reverse_action=bool(block[1] & 1),
                output_lower_raw=lo_raw, output_upper_raw=hi_raw)
            gains = from_fx3u_pid(params, scaling=self.scaling,
                                  pv_counts_per_rpm=self.pv_counts_per_rpm)
            lo = self.scaling.to_voltage_v(params.output_lower_raw)
            hi = self.scaling.to_voltage_v(params.output_upper_raw)
            previous = self._pid
            self._pid = PID(gains, output_limits=(lo, hi), derivative_on="measurement")
            if previous is not None and previous.last_terms is not None:
                self._pid.reset(previous.last_terms.output)  # bumpless parameter change
            self._pid_params, self._pid_sample_s = block, params.sample_time_ms / 1000.0
            self._pid_due_s = now
        if now + 1e-12 < self._pid_due_s:
            return
        self._pid_due_s = now + self._pid_sample_s
        setpoint = setpoint_raw / self.pv_counts_per_rpm
        u = self._pid.update(setpoint, self._pv_rpm(now), self._pid_sample_s)
        self._pid_output_raw = self.scaling.to_raw(min(max(u, self.scaling.voltage_min_v),
                                                       self.scaling.voltage_max_v))


def _signed16(value: int) -> int:
    return value - 0x10000 if value & 0x8000 else value


def _runs(values: dict[int, int]) -> list[tuple[int, list[int]]]:
    """Group address -> value into contiguous runs (one write each)."""
    out: list[tuple[int, list[int]]] = []
    for address in sorted(values):
        if out and out[-1][0] + len(out[-1][1]) == address:
            out[-1][1].append(values[address])
        else:
            out.append((address, [values[address]]))
    return out


def ticks(dt_s: float, max_step_s: float) -> list[float]:
    """Split ``dt_s`` into equal scans no longer than ``max_step_s``."""
    if dt_s <= 0:
        return []
    n = max(1, math.ceil(dt_s / max_step_s - 1e-9))
    return [dt_s / n] * n
