"""Build a rig's device set from settings: real drivers, or the simulated bench behind
the very same drivers.

:class:`DevicesSettings` is the ``[devices]`` section of the bench config (parsed by
``app.config``); :func:`build_device_set` turns it into a connected :class:`DeviceSet`.
On a simulated bench the factory first starts :class:`devices.sim.bench.SimulatedBench`
and points the settings at it (PLC on 127.0.0.1:<free port>, scale on its pty, RS-485
bus on the null-modem), so the default bench goes through the protocols.

:meth:`DeviceSet.probe` reads each device once and reports what a technician needs
after wiring a bench: name, kind, transport, ok, a reading, latency, the error.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from control.text import Msg
from devices.errors import DeviceConfigError, DeviceError
from devices.flowmeter import Flowmeter, FlowmeterSettings
from devices.fx3u import (
    WATCHDOG_DEFAULT_MS,
    WATCHDOG_MAX_MS,
    WATCHDOG_MIN_MS,
    DaScaling,
    Fx3uPlc,
    Fx3uRegisterMap,
    format_version,
)
from devices.modbus import ModbusLink, ModbusSettings
from devices.protocols import FlowMeter, MeteringPlc, PumpDrive, WeighScale
from devices.scale import Scale, ScaleSettings
from devices.sim.bench import SimulatedBench
from devices.vfd import Vfd, VfdSettings

#: The device name of the PLC's settings errors (the config section they come from).
_PLC_SECTION = "devices.plc"


@dataclass(frozen=True)
class PlcSettings:
    """``[devices.plc]``: the FX3U link, register map and DA scaling."""

    #: 40 ms per try, one retry: a cycle's three exchanges (heartbeat, read, write)
    #: fail within one 100 ms period when the link is gone (the heartbeat's failure ends
    #: the cycle) and a dropped reply costs one retry, not the cycle.
    link: ModbusSettings = field(default_factory=lambda: ModbusSettings(
        name="plc", timeout_s=0.04, retries=1))
    registers: Fx3uRegisterMap = field(default_factory=Fx3uRegisterMap)
    da: DaScaling = field(default_factory=DaScaling)
    device_id: int = 1
    pv_counts_per_rpm: float = 10.0
    #: The ladder's heartbeat watchdog [ms] (D104): with no heartbeat for this long the
    #: PLC forces 0 V by itself (a pulled cable, a hung PC). 50-2000.
    watchdog_ms: int = WATCHDOG_DEFAULT_MS

    def __post_init__(self) -> None:
        w = self.watchdog_ms
        if isinstance(w, bool) or not isinstance(w, int) or not (
                WATCHDOG_MIN_MS <= w <= WATCHDOG_MAX_MS):
            raise DeviceConfigError(_PLC_SECTION, Msg(
                "{name} must be an integer in [{lo}, {hi}] ms, got {value!r}",
                name="watchdog_ms", lo=WATCHDOG_MIN_MS, hi=WATCHDOG_MAX_MS, value=w))


@dataclass(frozen=True)
class ScaleSection:
    """``[devices.scale]``: the weigh scale (port, protocol, capacity ...)."""

    port: str = ""
    protocol: str = "mt-sics"
    capacity_g: float = 6200.0
    baudrate: int = 9600
    bytesize: int = 8
    parity: str = "N"
    stopbits: int = 1
    timeout_s: float = 0.5

    def __post_init__(self) -> None:
        self.settings("unset")  # the driver's own validation, field by field

    def settings(self, port: str | None = None) -> ScaleSettings:
        values = dataclasses.asdict(self)
        values["port"] = port or self.port
        return ScaleSettings(name="scale", **values)


@dataclass(frozen=True)
class LiquidBusSettings:
    """``[devices.bus]`` + meter/VFD maps: both stations share one RS-485 line."""

    #: 50 ms per try, one retry (as the PLC's): a cycle's exchanges (VFD read-back,
    #: flowmeter, VFD write) fit one 100 ms period at 19200 baud and up; a lost line is
    #: COMMS_LOST within ~0.4 s.
    link: ModbusSettings = field(default_factory=lambda: ModbusSettings(
        name="rs485", transport="rtu", serial_port="/dev/ttyUSB0", timeout_s=0.05,
        retries=1))
    flowmeter: FlowmeterSettings = field(default_factory=FlowmeterSettings)
    vfd: VfdSettings = field(default_factory=lambda: VfdSettings(max_frequency_hz=400.0))


@dataclass(frozen=True)
class DevicesSettings:
    """The ``[devices]`` section. Unused parts (the other rig's) are ignored by design:
    one file may describe both rigs of a lab."""

    plc: PlcSettings = field(default_factory=PlcSettings)
    scale: ScaleSection = field(default_factory=ScaleSection)
    bus: LiquidBusSettings = field(default_factory=LiquidBusSettings)


@dataclass
class ProbeResult:
    name: str
    kind: str
    transport: str
    ok: bool
    reading: Any
    latency_ms: float
    error: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class DeviceSet:
    """The connected devices of one rig (either plc+scale, or flowmeter+vfd)."""

    rig: str
    simulated: bool
    plc: MeteringPlc | None = None
    scale: WeighScale | None = None
    flowmeter: FlowMeter | None = None
    vfd: PumpDrive | None = None
    sim: SimulatedBench | None = None
    links: list[ModbusLink] = field(default_factory=list)

    def close(self) -> None:
        """Close every link, then stop the simulator (idempotent)."""
        for link in self.links:
            link.close()
        if self.scale is not None:
            self.scale.close()
        if self.sim is not None:
            self.sim.stop()

    def __enter__(self) -> DeviceSet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def probe(self) -> list[ProbeResult]:
        """Read each device once (see the module docstring)."""
        results = []
        sim = " (simulated)" if self.simulated else ""
        plc, scale, flowmeter, vfd = self.plc, self.scale, self.flowmeter, self.vfd
        if plc is not None:
            link = plc.link.settings
            results.append(_probe(plc.name, "fx3u-plc" + sim, f"modbus-{link.transport}",
                                  lambda: _plc_reading(plc)))
        if scale is not None:
            results.append(_probe(scale.name, f"scale-{scale.settings.protocol}" + sim,
                                  "serial", lambda: _scale_reading(scale)))
        if flowmeter is not None:
            results.append(_probe(flowmeter.name, "flowmeter" + sim,
                                  f"modbus-{flowmeter.link.settings.transport}",
                                  lambda: {"flow_m3_h": flowmeter.read_flow_m3_h()}))
        if vfd is not None:
            results.append(_probe(vfd.name, "vfd" + sim,
                                  f"modbus-{vfd.link.settings.transport}",
                                  lambda: _vfd_reading(vfd)))
        return results


def _plc_reading(plc: MeteringPlc) -> dict[str, Any]:
    version = format_version(plc.check_program())  # ProgramMismatch: probe says FAIL
    r = plc.read_inputs()
    return {"program_version": version, "shaft_pulses": r.shaft_pulses, "wheel_pulses_1": r.wheel_pulses_1,
            "wheel_pulses_2": r.wheel_pulses_2, "plc_clock_ms": r.plc_clock_ms,
            "watchdog_tripped": r.watchdog_tripped}


def _vfd_reading(vfd: PumpDrive) -> dict[str, Any]:
    """Output frequency and the drive's comms-loss stop; ``warning`` where it is off
    (a pulled cable would leave the pump running)."""
    stop = vfd.read_comms_loss_stop()
    out: dict[str, Any] = {"output_frequency_hz": vfd.read_output_frequency_hz(),
                           "comms_loss_stop": stop.describe()}
    if not stop.stops:
        out["warning"] = ("set the drive's comms-loss stop (fertibench sets it when a run "
                          "starts; check its parameters are not locked)")
    return out


def _scale_reading(scale: WeighScale) -> dict[str, Any]:
    r = scale.read()
    return {"mass_g": r.mass_g, "stable": r.stable, "unit": r.unit}


def _probe(name: str, kind: str, transport: str, read: Callable[[], Any]) -> ProbeResult:
    t0 = time.perf_counter()
    try:
        reading = read()
    except DeviceError as exc:
        return ProbeResult(name, kind, transport, False, None,
                           (time.perf_counter() - t0) * 1e3, str(exc))
    return ProbeResult(name, kind, transport, True, reading, (time.perf_counter() - t0) * 1e3)


def build_device_set(settings: DevicesSettings, *, rig: str, simulated: bool,
                     sim: SimulatedBench | None = None) -> DeviceSet:
    """Connect the devices of ``rig``. With ``simulated``, ``sim`` must be a started
    :class:`SimulatedBench` (the caller owns its clock); the set takes ownership of it.

    A device that cannot be reached still gets its driver (so the engine can retry and
    raise the comms alarm); only configuration errors raise here.
    """
    if rig not in ("granular", "liquid"):
        raise ValueError(Msg("rig must be 'granular' or 'liquid', got {rig!r}", rig=rig))
    if simulated and sim is None:
        raise ValueError(Msg("simulated device sets need a started SimulatedBench (sim=...)"))
    devices = DeviceSet(rig=rig, simulated=simulated, sim=sim)
    try:
        if rig == "granular":
            link_settings = settings.plc.link
            scale_port = settings.scale.port
            if simulated and sim is not None:  # (simulated without sim was refused above)
                link_settings = dataclasses.replace(link_settings, transport="tcp",
                                                    host="127.0.0.1", port=sim.plc_port)
                scale_port = sim.scale_port
            if link_settings.name == "modbus":  # the generic default: say which device
                link_settings = dataclasses.replace(link_settings, name="plc")
            link = ModbusLink(link_settings)
            devices.links.append(link)
            devices.plc = Fx3uPlc(link, settings.plc.registers, settings.plc.da, "plc",
                                  device_id=settings.plc.device_id,
                                  pv_counts_per_rpm=settings.plc.pv_counts_per_rpm)
            if scale_port:
                devices.scale = Scale(settings.scale.settings(scale_port))
        else:
            bus = settings.bus.link
            if simulated and sim is not None:
                bus = dataclasses.replace(bus, transport="rtu", serial_port=sim.bus_port)
            link = ModbusLink(bus)
            devices.links.append(link)
            devices.flowmeter = Flowmeter(link, settings.bus.flowmeter, "flowmeter")
            devices.vfd = Vfd(link, settings.bus.vfd, "vfd")
        _connect_quietly(devices)
    except BaseException:
        devices.close()
        raise
    return devices


def _connect_quietly(devices: DeviceSet) -> None:
    """First connection attempt; failures are left to the engine's retry and alarms."""
    for link in devices.links:
        try:
            link.connect()
        except DeviceError:
            pass
    if devices.scale is not None:
        try:
            devices.scale.connect()
        except DeviceError:
            pass
