"""Optional hardware tests: one read of a real device through the real driver.

Run with e.g. ``.venv/bin/pytest tests/devices/test_hardware.py --device-port
tcp://192.0.2.10:502`` (FX3U-ENET-P502), ``--device-port /dev/ttyUSB0 --device-kind
scale``; skipped without ``--device-port``. They only read (the PLC's mode and DA are
not written), so they are safe on a wired bench.
"""

from __future__ import annotations

import math

import pytest

from devices.flowmeter import Flowmeter
from devices.fx3u import DaScaling, Fx3uPlc, Fx3uRegisterMap
from devices.modbus import ModbusLink, ModbusSettings
from devices.scale import Scale, ScaleSettings

pytestmark = pytest.mark.hardware


@pytest.fixture
def port(request) -> str:
    value = request.config.getoption("--device-port")
    if not value:
        pytest.skip("hardware test: give --device-port to run it")
    return value


def _link(port: str, name: str) -> ModbusLink:
    if port.startswith("tcp://"):
        host, _, tcp_port = port.removeprefix("tcp://").rpartition(":")
        return ModbusLink(ModbusSettings(host=host, port=int(tcp_port), name=name))
    return ModbusLink(ModbusSettings(transport="rtu", serial_port=port, name=name))


def test_plc_reads_its_inputs(request, port):
    if request.config.getoption("--device-kind") != "plc":
        pytest.skip("--device-kind is not plc")
    with _link(port, "plc") as link:
        r = Fx3uPlc(link, Fx3uRegisterMap(), DaScaling(), "plc").read_inputs()
    assert r.plc_clock_ms >= 0 and r.shaft_pulses >= 0


def test_scale_gives_a_reading(request, port):
    if request.config.getoption("--device-kind") != "scale":
        pytest.skip("--device-kind is not scale")
    settings = ScaleSettings(port=port, protocol=request.config.getoption("--scale-protocol"),
                             capacity_g=100000.0)
    with Scale(settings) as scale:
        reading = scale.read()
    assert math.isfinite(reading.mass_g)


def test_flowmeter_reads_flow(request, port):
    if request.config.getoption("--device-kind") != "flowmeter":
        pytest.skip("--device-kind is not flowmeter")
    with _link(port, "flowmeter") as link:
        flow = Flowmeter(link).read_flow_m3_h()
    assert math.isfinite(flow)
