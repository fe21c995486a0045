"""Fx3uPlc against a ModbusSimServer that holds D0..D7999 as holding registers 0..7999."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from devices.errors import DeviceConfigError, DeviceProtocolError
from devices.fx3u import (
    ControlMode,
    DaScaling,
    Fx3uPidParams,
    Fx3uPlc,
    Fx3uRegisterMap,
    count_delta,
    from_fx3u_pid,
    to_fx3u_pid,
)
from devices.modbus import ModbusLink, ModbusSettings
from devices.sim.modbus_server import ModbusSimServer, SimDeviceSpec
from tests.devices.device_fixtures import *  # noqa: F403 (fixtures, leak check)


@pytest.fixture
def server() -> Iterator[ModbusSimServer]:
    with ModbusSimServer([SimDeviceSpec(1, holding=((0, 8000),))], name="fx3u-sim") as srv:
        yield srv


@pytest.fixture
def link(server: ModbusSimServer) -> Iterator[ModbusLink]:
    with ModbusLink(ModbusSettings(port=server.port, timeout_s=0.2, retries=0)) as lk:
        yield lk


@pytest.fixture
def plc(link: ModbusLink) -> Fx3uPlc:
    return Fx3uPlc(link)


def u32_low_first(value: int) -> list[int]:
    return [value & 0xFFFF, value >> 16]


# --- DA scaling and voltage writes ------------------------------------------------------

@pytest.mark.parametrize(("volts", "raw"), [(0.0, 0), (2.5, 1000), (5.0, 2000), (1.2345, 494)])
def test_write_voltage_scales_to_raw(server: ModbusSimServer, plc: Fx3uPlc,
                                     volts: float, raw: int) -> None:
    assert plc.write_voltage(volts) == raw
    assert server.get_registers(101, 1) == [raw]


@pytest.mark.parametrize("volts", [-0.01, 5.01, math.nan, math.inf])
def test_out_of_range_voltage_is_rejected_not_clipped(server: ModbusSimServer, plc: Fx3uPlc,
                                                      volts: float) -> None:
    server.set_registers(101, [777])
    with pytest.raises(ValueError, match=r"voltage_v must be within \[0, 5\] V"):
        plc.write_voltage(volts)
    assert server.get_registers(101, 1) == [777]  # nothing written


def test_custom_da_scaling() -> None:
    ten_volt = DaScaling(raw_min=0, raw_max=4000, voltage_max_v=10.0)
    assert ten_volt.to_raw(5.0) == 2000
    assert ten_volt.to_voltage_v(3000) == 7.5
    with pytest.raises(DeviceConfigError, match="raw_min/raw_max"):
        DaScaling(raw_min=100, raw_max=100)
    with pytest.raises(DeviceConfigError, match="voltage_min_v/voltage_max_v"):
        DaScaling(voltage_max_v=12.0)


# --- read block ------------------------------------------------------------------------

def test_read_inputs_decodes_32_bit_counts_in_one_read(server: ModbusSimServer,
                                                       plc: Fx3uPlc) -> None:
    block = (u32_low_first(0x0001_2345) + u32_low_first(70_000) + u32_low_first(0xFFFF_FFFE)
             + u32_low_first(2500) + u32_low_first(0xFFFF_FFF0) + [0b11, 800, 1000])
    server.set_registers(200, block)
    replies = server.faults.replies
    inputs = plc.read_inputs()
    assert server.faults.replies - replies == 1  # one FC 03 for the whole block
    assert inputs.wheel_pulses_1 == 0x0001_2345
    assert inputs.wheel_pulses_2 == 70_000
    assert inputs.shaft_pulses == 0xFFFF_FFFE
    assert inputs.shaft_period_s == pytest.approx(0.25)
    assert inputs.plc_clock_ms == 0xFFFF_FFF0
    assert inputs.watchdog_tripped and inputs.clamp_active and inputs.status_word == 3
    assert inputs.pid_output_raw == 800
    assert inputs.da_applied_v == pytest.approx(2.5)


def test_no_shaft_pulse_yet_and_counter_wrap(server: ModbusSimServer, plc: Fx3uPlc) -> None:
    before = plc.read_inputs()
    assert before.shaft_period_s is None and not before.watchdog_tripped
    server.set_registers(204, u32_low_first(5))  # the counter wrapped past 2**32
    assert count_delta(plc.read_inputs().shaft_pulses, 0xFFFF_FFFE) == 7
    with pytest.raises(ValueError, match="new"):
        count_delta(-1, 0)


def test_scattered_map_is_read_in_chunks(server: ModbusSimServer, link: ModbusLink) -> None:
    spread = Fx3uRegisterMap(wheel_count_1=1000, status=5000, pid_output=5001,
                             da_applied=5002)
    plc = Fx3uPlc(link, spread)
    server.set_registers(1000, u32_low_first(123_456))
    server.set_registers(5000, [0b10, 0xFFFF, 400])
    replies = server.faults.replies
    inputs = plc.read_inputs()
    assert server.faults.replies - replies == 3  # 1000-1001, 202-209, 5000-5002
    assert inputs.wheel_pulses_1 == 123_456
    assert inputs.clamp_active and not inputs.watchdog_tripped
    assert inputs.pid_output_raw == -1  # D registers are signed
    assert inputs.da_applied_v == pytest.approx(1.0)


def test_register_map_validation() -> None:
    with pytest.raises(DeviceConfigError, match="wheel_count_2 .*overlaps wheel_count_1"):
        Fx3uRegisterMap(wheel_count_2=201)
    with pytest.raises(DeviceConfigError, match=r"plc_clock_ms must be a D address in \[0, 7998\]"):
        Fx3uRegisterMap(plc_clock_ms=7999)
    with pytest.raises(DeviceConfigError, match="pid_block"):
        Fx3uRegisterMap(pid_block=7980)


# --- commands --------------------------------------------------------------------------

def test_heartbeat_increments(server: ModbusSimServer, plc: Fx3uPlc) -> None:
    seen = []
    for _ in range(3):
        plc.heartbeat()
        seen.append(server.get_registers(100, 1)[0])
    assert seen == [1, 2, 3]
    replies = server.faults.replies
    assert plc.write_cycle(2.5) == 4
    assert server.faults.replies - replies == 1  # heartbeat + DA in one FC 16
    assert server.get_registers(100, 2) == [4, 1000]


def test_heartbeat_wraps_at_16_bits(server: ModbusSimServer, link: ModbusLink) -> None:
    plc = Fx3uPlc(link, heartbeat_start=0xFFFE)  # near the wrap, not 65 534 round trips
    assert [plc.heartbeat(), plc.heartbeat()] == [0xFFFF, 0]
    assert server.get_registers(100, 1) == [0]


def test_mode_write_and_read(server: ModbusSimServer, plc: Fx3uPlc) -> None:
    plc.set_mode(ControlMode.PLC_PID)
    assert server.get_registers(102, 1) == [2]
    assert plc.read_mode() is ControlMode.PLC_PID
    with pytest.raises(ValueError, match="mode must be one of"):
        plc.set_mode(3)
    server.set_registers(102, [9])
    with pytest.raises(DeviceProtocolError, match="not a known mode"):
        plc.read_mode()


def test_write_pid_block_and_setpoint(server: ModbusSimServer, plc: Fx3uPlc) -> None:
    params = to_fx3u_pid(1.0, 0.1, 0.1)
    plc.write_pid(43.5, params)
    assert server.get_registers(300, 7) == [100, 0b100001, 0, 4000, 100, 0, 10]
    assert server.get_registers(322, 2) == [2000, 0]  # MV upper, lower limit (raw)
    assert server.get_registers(103, 1) == [435]  # 0.1 r/min per count
    with pytest.raises(ValueError, match="setpoint_rpm"):
        plc.write_pid_setpoint(-1.0)


def test_read_pid_output_v(server: ModbusSimServer, plc: Fx3uPlc) -> None:
    server.set_registers(211, [1500])
    assert plc.read_pid_output_v() == pytest.approx(3.75)


# --- PID conversions -------------------------------------------------------------------

def test_pid_conversion_known_values() -> None:
    p = to_fx3u_pid(2.0, 0.98, 0.32)  # segment [4, 5] V gains of the granular paper
    assert (p.kp_percent, p.ti_100ms, p.td_10ms) == (8000, 20, 16)
    g = from_fx3u_pid(p)
    assert g.kp == pytest.approx(2.0)
    assert g.ki_per_s == pytest.approx(1.0)  # Ti quantised to 2.0 s
    assert g.kd_s == pytest.approx(0.32)
    assert to_fx3u_pid(1.0, 0.0, 0.0).ti_100ms == 0  # no integral → TI = 0 (∞)


@pytest.mark.parametrize(("args", "match"), [
    ((0.0, 0.1, 0.0), "kp must be within"), ((9.0, 0.1, 0.0), "kp must be within"),
    ((1.0, 100.0, 0.0), "Ti = "), ((1.0, 0.0, -1.0), "kd_s must be"),
])
def test_pid_conversion_rejects_unrepresentable(args: tuple, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        to_fx3u_pid(*args)


def test_pid_params_validation() -> None:
    with pytest.raises(ValueError, match=r"sample_time_ms must be an integer in \[1, 32767\]"):
        Fx3uPidParams(kp_percent=100, sample_time_ms=0)
    with pytest.raises(ValueError, match="output_lower_raw must be < output_upper_raw"):
        Fx3uPidParams(kp_percent=100, output_lower_raw=2000, output_upper_raw=0)


@settings(max_examples=200, deadline=None)
@given(kp=st.integers(1, 32767), ti=st.integers(0, 32767), td=st.integers(0, 32767))
def test_fx3u_params_round_trip_exactly(kp: int, ti: int, td: int) -> None:
    params = Fx3uPidParams(kp_percent=kp, ti_100ms=ti, td_10ms=td)
    g = from_fx3u_pid(params)
    back = to_fx3u_pid(g.kp, g.ki_per_s, g.kd_s)
    assert (back.kp_percent, back.ti_100ms, back.td_10ms) == (kp, ti, td)


@settings(max_examples=200, deadline=None)
@given(kp=st.floats(0.05, 8.0), ti_s=st.floats(0.5, 3000.0), td_s=st.floats(0.0, 300.0))
def test_gains_round_trip_within_quantisation(kp: float, ti_s: float, td_s: float) -> None:
    g = from_fx3u_pid(to_fx3u_pid(kp, kp / ti_s, kp * td_s))
    assert g.kp == pytest.approx(kp, abs=0.5 / 4000)  # half a KP % step (40 raw per V/rpm)
    assert g.kp / g.ki_per_s == pytest.approx(ti_s, abs=0.05 + 1e-9)  # half a TI step
    assert g.kd_s / g.kp == pytest.approx(td_s, abs=0.005 + 1e-9)  # half a TD step
