"""Open a configured bench: the simulated bench (when configured) plus the device set.

Shared by the engine, ``fertibench probe`` and the procedures, so every entry point
builds the devices the same way from the same config.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from app.config import Config
from devices.factory import DeviceSet, build_device_set
from devices.sim.bench import SimulatedBench
from devices.sim.physics import GranularBenchSettings


def make_simulator(cfg: Config, now_s: Callable[[], float], *,
                   plc_port: int = 0) -> SimulatedBench:
    """The simulated bench described by ``[simulator]`` and ``[machine]`` (not started)."""
    s, m, cal = cfg.simulator, cfg.machine, cfg.calibration
    gain = cal.slope_rpm_per_v * s.speed_gain_factor
    # Scaled about the calibration's zero-speed voltage, then shifted by the dead zone
    # (config.SimulatorSection).
    zero_v = -cal.intercept_rpm / cal.slope_rpm_per_v + s.dead_zone_v
    jitter = np.random.default_rng([s.seed, 4]).normal(0.0, s.edge_jitter, 4)
    granular = GranularBenchSettings(
        gain_rpm_per_v=gain, offset_rpm=-gain * zero_v, lag_s=s.lag_s,
        stop_voltage_v=max(0.0, cal.stop_voltage_v + s.dead_zone_v),
        magnet_offsets=tuple(float(x) for x in np.clip(jitter, -0.3, 0.3)),
        discharge_bias=s.discharge_bias, discharge_noise=s.discharge_noise,
        speed_noise=s.speed_noise, speed_noise_tau_s=s.speed_noise_tau_s,
        speed_drift=s.speed_drift, speed_drift_tau_s=s.speed_drift_tau_s,
        edge_noise_ms=s.edge_noise_ms, pulsation=s.pulsation, flutes=s.flutes,
        gate_mm=m.gate_mm, motors=m.motors, roller_diameter_m=m.roller_diameter_m)
    return SimulatedBench(cfg.bench.rig, seed=s.seed, now_s=now_s, granular=granular,
                          scale_protocol=cfg.devices.scale.protocol,
                          scale_noise_g=s.scale_noise_g, scale_settle_s=s.scale_settle_s,
                          scale_stable_noise_g=s.scale_stable_noise_g,
                          scale_capacity_g=cfg.devices.scale.capacity_g, plc_port=plc_port,
                          plc_program_version=s.plc_program_version)


def open_devices(cfg: Config, now_s: Callable[[], float], *,
                 ticking: bool = True) -> DeviceSet:
    """Start the simulator if configured and connect the devices.

    ``ticking`` starts the simulator's own thread (real or scaled clock); pass False
    when a stepped clock drives :meth:`SimulatedBench.advance_to`.
    """
    sim = None
    if cfg.bench.simulated:
        sim = make_simulator(cfg, now_s).start()
        if ticking:
            sim.start_ticking()
    try:
        return build_device_set(cfg.devices, rig=cfg.bench.rig, simulated=cfg.bench.simulated,
                                sim=sim)
    except BaseException:
        if sim is not None:
            sim.stop()
        raise
