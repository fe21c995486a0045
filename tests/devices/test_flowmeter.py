"""Flowmeter driver over Modbus RTU through a pty null-modem, against ModbusSimServer."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from devices.errors import DeviceConfigError, DeviceProtocolError, DeviceTimeout
from devices.flowmeter import Flowmeter, FlowmeterSettings
from devices.modbus import ModbusLink, ModbusSettings, encode_float32, encode_uint32
from devices.sim.modbus_server import ModbusSimServer, SimDeviceSpec
from devices.sim.nullmodem import NullModem
from tests.devices.device_fixtures import *  # noqa: F403 (fixtures, leak check)


@pytest.fixture
def meter_server(nullmodem: NullModem) -> Iterator[ModbusSimServer]:
    spec = SimDeviceSpec(1, holding=((0x1000, 0x40),), input=((0x1000, 0x40),))
    with ModbusSimServer([spec], transport="rtu", serial_port=nullmodem.port_a) as srv:
        yield srv


@pytest.fixture
def link(meter_server: ModbusSimServer, nullmodem: NullModem) -> Iterator[ModbusLink]:
    settings = ModbusSettings(transport="rtu", serial_port=nullmodem.port_b,
                              timeout_s=0.1, retries=0, name="ldg")
    with ModbusLink(settings) as lk:
        yield lk


def test_flow_is_word_swapped_float(meter_server: ModbusSimServer, link: ModbusLink) -> None:
    meter_server.set_registers(0x1010, encode_float32(0.6, "little"))
    assert Flowmeter(link).read_flow_m3_h() == pytest.approx(0.6, rel=1e-7)


def test_total_integer_plus_fraction(meter_server: ModbusSimServer, link: ModbusLink) -> None:
    meter_server.set_registers(0x1018, encode_uint32(70_123, "little")
                               + encode_float32(0.25, "little"))
    replies = meter_server.faults.replies
    assert Flowmeter(link).read_total_m3() == 70_123.25
    assert meter_server.faults.replies - replies == 1  # four adjacent registers, one read


def test_configurable_layout_units_and_input_registers(meter_server: ModbusSimServer,
                                                       link: ModbusLink) -> None:
    settings = FlowmeterSettings(flow_register=0x1000, flow_word_order="big",
                                 total_int_register=0x1004, total_int_word_order="big",
                                 total_frac_register=0x1020, register_kind="input",
                                 flow_scale_m3_h=0.001, total_scale_m3=0.001)
    meter_server.set_registers(0x1000, encode_float32(450.0, "big"), input_registers=True)
    meter_server.set_registers(0x1004, encode_uint32(1500, "big"), input_registers=True)
    meter_server.set_registers(0x1020, encode_float32(0.5, "little"), input_registers=True)
    meter = Flowmeter(link, settings)
    assert meter.read_flow_m3_h() == pytest.approx(0.45)  # 450 L/h
    replies = meter_server.faults.replies
    assert meter.read_total_m3() == pytest.approx(1.5005)
    assert meter_server.faults.replies - replies == 2  # not adjacent: two reads


def test_non_finite_flow_is_protocol_error(meter_server: ModbusSimServer,
                                           link: ModbusLink) -> None:
    meter_server.set_registers(0x1010, [0x0000, 0x7FC0])  # NaN, word-swapped
    with pytest.raises(DeviceProtocolError, match="flow is not a finite number"):
        Flowmeter(link).read_flow_m3_h()


def test_meter_silent_is_timeout(meter_server: ModbusSimServer, link: ModbusLink) -> None:
    meter_server.faults.start_outage(0.3)
    with pytest.raises(DeviceTimeout):
        Flowmeter(link).read_flow_m3_h()
    meter_server.faults.clear()
    assert Flowmeter(link).read_flow_m3_h() == 0.0


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"device_id": 0}, "device_id"),
    ({"total_frac_register": 0x1019}, "overlaps"),
    ({"flow_word_order": "middle"}, "flow_word_order"),
    ({"flow_scale_m3_h": 0.0}, "flow_scale_m3_h"),
    ({"register_kind": "coil"}, "register_kind"),
])
def test_settings_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(DeviceConfigError, match=match):
        FlowmeterSettings(**kwargs)
