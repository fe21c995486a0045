"""The device Protocols are what the engine gets (DeviceSet is typed with them), and
both benches' devices satisfy them: the simulated one through the same drivers."""

from __future__ import annotations

import dataclasses

import pytest

from app.config import BenchSection, Config
from app.engine.device_setup import open_devices
from devices.factory import DeviceSet
from devices.flowmeter import Flowmeter
from devices.fx3u import Fx3uPlc
from devices.protocols import FlowMeter, MeteringPlc, PumpDrive, WeighScale
from devices.scale import Scale
from devices.vfd import Vfd


def test_the_device_set_is_typed_with_the_protocols():
    hints = {f.name: f.type for f in dataclasses.fields(DeviceSet)}
    assert hints["plc"] == "MeteringPlc | None"
    assert hints["scale"] == "WeighScale | None"
    assert hints["flowmeter"] == "FlowMeter | None"
    assert hints["vfd"] == "PumpDrive | None"


@pytest.mark.parametrize(("driver", "protocol"), [
    (Fx3uPlc, MeteringPlc), (Scale, WeighScale), (Flowmeter, FlowMeter), (Vfd, PumpDrive)])
def test_every_driver_has_every_protocol_member(driver, protocol):
    members = {n for n in dir(protocol) if not n.startswith("_")}
    assert members and all(hasattr(driver, n) or n in ("name", "link", "settings")
                           for n in members), members - set(dir(driver))


@pytest.mark.parametrize("rig", ["granular", "liquid"])
def test_the_simulated_benchs_devices_satisfy_the_protocols(rig, short_dir, monkeypatch):
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    cfg = dataclasses.replace(Config(), bench=BenchSection(rig=rig))
    t = [0.0]
    devices = open_devices(cfg, lambda: t[0])
    try:
        if rig == "granular":
            assert isinstance(devices.plc, MeteringPlc)
            assert isinstance(devices.scale, WeighScale)
        else:
            assert isinstance(devices.flowmeter, FlowMeter)
            assert isinstance(devices.vfd, PumpDrive)
    finally:
        devices.close()
