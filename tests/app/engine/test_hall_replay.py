"""What runs in the engine is the controller that is tuned: a recorded engine cycle log,
replayed through the compiled controller, gives every commanded voltage again; the
sensor-faithful kernel, replaying the session's targets on the simulator's plant,
predicts the true speed the engine produced; every cycle row carries the truth."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from app.config import Config, SimulatorSection
from app.engine.ipc import IpcClient
from app.engine.recorder import read_cycle_log
from app.engine.service import EngineService
from control import hall_kernel as hk
from control import hall_sim as hs
from control.calibration import PAPER_CALIBRATION
from control.hall_control import (
    HALL_DEFAULT,
    HallController,
    HallReading,
    model_vector,
    segment_params,
)
from devices.sim import noise


def _wait(client: IpcClient, t_s: float) -> None:
    deadline = time.monotonic() + 60
    while client.call("status")["t_s"] < t_s:
        assert time.monotonic() < deadline, "engine clock stalled"
        time.sleep(0.005)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """One engine session at --time-scale max: 100 kg/h, then 50 kg/h, stop, 19 r/min,
    on a noise-free simulator (the kernel's plant has no speed or edge noise)."""
    d = tmp_path_factory.mktemp("replay")
    cfg = dataclasses.replace(Config(), simulator=SimulatorSection(**noise.OFF))
    svc = EngineService(cfg, time_scale="max", socket=d / "e.sock", data=d / "data")
    svc.start_background()
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            _wait(c, 1.0)
            c.call("set_mode", mode="manual", rate_kg_h=100.0)
            _wait(c, c.call("status")["t_s"] + 8.0)
            c.call("set_mode", mode="manual", rate_kg_h=50.0)
            _wait(c, c.call("status")["t_s"] + 8.0)
            c.call("set_mode", mode="stop")
            _wait(c, c.call("status")["t_s"] + 4.0)
            c.call("set_mode", mode="manual", speed_rpm=19.0)
            _wait(c, c.call("status")["t_s"] + 8.0)
            c.call("set_mode", mode="stop")
        offsets = svc.devices.sim.physics.settings.magnet_offsets
    finally:
        svc.stop()
    logs = sorted((d / "data" / "runs").glob("session-*.csv.gz"))
    _, _, rows = read_cycle_log(logs[-1])
    return rows, offsets


def segment_sequence(rows: list[dict]) -> np.ndarray:
    """The controller's parameters per cycle: the segment of the closed-loop target, and
    while stopped the last one it had (its correction still weighs the edges of a
    spin-down; before any target, the top segment)."""
    current = segment_params(HALL_DEFAULT.segments[-1])
    out = []
    for r in rows:
        if r["control_mode"] == hk.MODE_CLOSED:
            current = segment_params(HALL_DEFAULT.segments[r["segment"]])
        out.append(current)
    return np.array(out)


def test_replaying_the_cycle_log_reproduces_every_voltage(session):
    rows, _ = session
    c = HallController(HALL_DEFAULT)
    closed = 0
    for r in rows:
        reading = HallReading(r["plc_clock_ms"], r["shaft_count_raw"], r["shaft_period_raw"],
                              r["shaft_edge_raw"])
        mode = r["control_mode"]
        if mode == hk.MODE_CLOSED:
            c.set_target_rpm(r["target_speed_rpm"])
        u = c.cycle(reading, mode, open_voltage_v=r["voltage_v"])
        if mode == hk.MODE_CLOSED:
            closed += 1
            assert u == pytest.approx(r["voltage_v"], abs=1e-9), f"cycle {r['cycle']}"
        assert c.predicted_rpm == pytest.approx(r["predicted_speed_rpm"], abs=1e-9)
    assert closed > 200


def test_rows_carry_the_truth_and_the_kernel_predicts_it(session):
    """The kernel's closed loop (same compiled controller, simulated Hall edges and PLC
    registers) on the simulator's plant follows the engine's true speed; the ITAE of the
    19 r/min step from rest agrees within 5 %."""
    rows, offsets = session
    assert all(r["true_shaft_speed_rpm"] is not None for r in rows)
    targets = np.array([r["target_speed_rpm"] if r["control_mode"] == hk.MODE_CLOSED else 0.0
                        for r in rows])
    truth = np.array([r["true_shaft_speed_rpm"] for r in rows])
    # The default simulator: gain 0.985 about the calibration's zero-speed voltage.
    plant = hs.HallPlant(0.985, 0.0, 1.0, tuple(offsets), phase=0.0)
    gains = segment_sequence(rows)
    n_kernel, _ = hs.simulate_sequence(model_vector(PAPER_CALIBRATION), plant, gains,
                                       targets)
    first = int(np.flatnonzero(targets == 19.0)[0])
    window = slice(first, first + 70)
    t = np.arange(70) * 0.1
    itae_engine = np.trapezoid(t * np.abs(19.0 - truth[window]), t)
    itae_kernel = np.trapezoid(t * np.abs(19.0 - n_kernel[window]), t)
    assert itae_kernel == pytest.approx(itae_engine, rel=0.05)
    # The whole session: same registers, same controller, same truth.
    np.testing.assert_allclose(n_kernel, truth, atol=1e-6)


