"""The engine's liquid cycle replayed on the simulator's physics, without the serial
link (``fertibench reproduce`` checks that control.liquid_loop is the engine's loop).

Kept beside the physics (devices/sim) so that nothing in ``app`` but the engine's
device setup knows :mod:`devices.sim.physics` (tests/test_layering.py).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from control.liquid_loop import LiquidLoopResult
from control.plants import LiquidLine
from devices.sim.physics import LiquidBench, LiquidBenchSettings


def engine_cycle(controller: Any, target: float, *, line: LiquidLine, noise_m3_h: float,
                 seed: int, sample_time_s: float = 0.1,
                 horizon_s: float = 60.0) -> LiquidLoopResult:
    """As app/engine/rig_liquid.py does every period: read the flowmeter (the
    simulator's :class:`LiquidBench` reading, noise ``noise_m3_h`` rms from
    ``default_rng(seed)``, through the float32 register), ``controller.update(target,
    flow)``, the command as a VFD frequency in whole 0.01 Hz counts (devices.vfd), then
    the bench advances one period. The result holds the simulator's *true* flow."""
    settings = LiquidBenchSettings(line=line, meter_noise_m3_h=noise_m3_h)
    bench = LiquidBench(settings, rng=np.random.default_rng(seed))
    bench.running = True
    ts = sample_time_s
    n = round(horizon_s / ts)
    y, u = np.empty(n + 1), np.empty(n + 1)
    for k in range(n + 1):
        y[k] = bench.true_flow_m3_h
        flow = float(np.float32(bench.read_flow_m3_h()))
        u[k] = controller.update(target, flow)
        hz = u[k] / line.pump_max_m3_h * settings.max_frequency_hz
        bench.frequency_hz = round(hz / 0.01) * 0.01
        bench.tick(ts)
    return LiquidLoopResult(np.arange(n + 1) * ts, y, u, target, ts)
