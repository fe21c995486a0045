"""VFD driver over Modbus RTU through a pty null-modem, sharing the line with the
flowmeter as on the liquid rig (VFD station 2, meter station 1)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from devices.errors import DeviceConfigError, DeviceProtocolError
from devices.flowmeter import Flowmeter
from devices.modbus import ModbusLink, ModbusSettings, encode_float32
from devices.sim.modbus_server import ModbusSimServer, SimDeviceSpec
from devices.sim.nullmodem import NullModem
from devices.vfd import Vfd, VfdSettings
from tests.devices.device_fixtures import *  # noqa: F403 (fixtures, leak check)


@pytest.fixture
def bus(nullmodem: NullModem) -> Iterator[ModbusSimServer]:
    """One RS-485 line: flowmeter at 1, VFD at 2 (0x2000-0x2001 command, 0x2103 output)."""
    devices = [SimDeviceSpec(1, holding=((0x1010, 12),)),
               SimDeviceSpec(2, holding=((0x2000, 2), (0x2103, 1), (0x0902, 2)))]
    with ModbusSimServer(devices, transport="rtu", serial_port=nullmodem.port_a) as srv:
        yield srv


@pytest.fixture
def link(bus: ModbusSimServer, nullmodem: NullModem) -> Iterator[ModbusLink]:
    settings = ModbusSettings(transport="rtu", serial_port=nullmodem.port_b,
                              timeout_s=0.1, retries=0, name="rs485")
    with ModbusLink(settings) as lk:
        yield lk


def test_frequency_run_stop(bus: ModbusSimServer, link: ModbusLink) -> None:
    vfd = Vfd(link)
    assert vfd.set_frequency_hz(35.5) == 3550
    assert bus.get_registers(0x2001, 1, device_id=2) == [3550]
    vfd.run()
    assert bus.get_registers(0x2000, 1, device_id=2) == [0x0012]
    vfd.stop()
    assert bus.get_registers(0x2000, 1, device_id=2) == [0x0001]


def test_output_frequency_read_back(bus: ModbusSimServer, link: ModbusLink) -> None:
    bus.set_registers(0x2103, [4998], device_id=2)
    assert Vfd(link).read_output_frequency_hz() == pytest.approx(49.98)


@pytest.mark.parametrize("hz", [-0.1, 50.01, float("nan")])
def test_frequency_out_of_range_is_rejected(bus: ModbusSimServer, link: ModbusLink,
                                            hz: float) -> None:
    with pytest.raises(ValueError, match=r"frequency_hz must be within \[0, 50\] Hz"):
        Vfd(link).set_frequency_hz(hz)
    assert bus.get_registers(0x2001, 1, device_id=2) == [0]


def test_high_frequency_drive_and_custom_map(bus: ModbusSimServer, link: ModbusLink) -> None:
    settings = VfdSettings(frequency_register=0x2000, command_register=0x2001,
                           frequency_scale_hz=0.1, run_forward_value=1, stop_value=5,
                           output_frequency_register=None, max_frequency_hz=400.0)
    vfd = Vfd(link, settings)
    assert vfd.set_frequency_hz(400.0) == 4000
    vfd.run()
    assert bus.get_registers(0x2000, 2, device_id=2) == [4000, 1]
    with pytest.raises(DeviceConfigError, match="output_frequency_register"):
        vfd.read_output_frequency_hz()


def test_vfd_and_flowmeter_share_the_line(bus: ModbusSimServer, link: ModbusLink) -> None:
    bus.set_registers(0x1010, encode_float32(0.8, "little"), device_id=1)
    Vfd(link).set_frequency_hz(20.0)
    assert Flowmeter(link).read_flow_m3_h() == pytest.approx(0.8)
    assert bus.get_registers(0x2001, 1, device_id=2) == [2000]


def test_unmapped_register_is_protocol_error(link: ModbusLink) -> None:
    settings = VfdSettings(output_frequency_register=0x2104)
    with pytest.raises(DeviceProtocolError, match="register 8452") as info:
        Vfd(link, settings).read_output_frequency_hz()
    assert info.value.code == 2


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"max_frequency_hz": 401.0}, "max_frequency_hz"),
    ({"max_frequency_hz": 0.0}, "max_frequency_hz"),
    ({"frequency_scale_hz": 0.001, "max_frequency_hz": 400.0}, "does not fit"),
    ({"stop_value": 0x0012}, "must differ"),
    ({"device_id": 300}, "device_id"),
    ({"command_register": 0x2001}, "must differ"),
])
def test_settings_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(DeviceConfigError, match=match):
        VfdSettings(**kwargs)


def test_comms_loss_stop_is_written_and_read_back(bus: ModbusSimServer,
                                                  link: ModbusLink) -> None:
    """Delta 09-02 = 1 (warn, ramp to stop), 09-03 = 2 (0.2 s in 0.1 s units)."""
    vfd = Vfd(link)
    assert not vfd.read_comms_loss_stop().stops  # a fresh drive: time-out 0 = off
    got = vfd.configure_comms_loss_stop()
    assert bus.get_registers(0x0902, 2, device_id=2) == [1, 2]
    assert got.supported and got.stops and got.timeout_s == pytest.approx(0.2)
    assert "stops 0.2 s after" in got.describe()


def test_a_drive_that_does_not_take_the_stop_is_named(bus: ModbusSimServer,
                                                      link: ModbusLink) -> None:
    vfd = Vfd(link, VfdSettings(comms_fault_register=0x2103, comms_timeout_register=0x0903))
    bus.set_registers(0x2103, [7], device_id=2)  # "locked": a register that reads back 7
    original = link.write_register

    def locked(address: int, value: int, device_id: int = 1) -> None:
        if address != 0x2103:
            original(address, value, device_id)

    link.write_register = locked  # type: ignore[method-assign]
    with pytest.raises(DeviceConfigError, match="comms-loss stop not taken"):
        vfd.configure_comms_loss_stop()


def test_comms_loss_settings_are_validated() -> None:
    with pytest.raises(DeviceConfigError, match="set together"):
        VfdSettings(comms_timeout_register=None)
    with pytest.raises(DeviceConfigError, match="comms_timeout_s must be within"):
        VfdSettings(comms_timeout_s=0.0)
    with pytest.raises(DeviceConfigError, match="comms_fault_value"):
        VfdSettings(comms_fault_value=0)
    assert not Vfd(None, VfdSettings(comms_fault_register=None,  # type: ignore[arg-type]
                                     comms_timeout_register=None)).read_comms_loss_stop(
    ).supported
