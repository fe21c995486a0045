"""The engine's warning checks end to end on the simulated bench (issue 14, "tests that
can fail": disabling WHEEL_DISAGREE, OFF_RATE or TARGET_LIMITED left every test green).
Each test makes the condition happen on the simulator and asserts the alarm, and that
it does not come without the condition."""

from __future__ import annotations

import time

import pytest

from app import config
from app.engine.ipc import IpcClient
from app.engine.service import EngineService


def engine(short_dir, text: str = ""):
    svc = EngineService(config.loads(text), time_scale="max", socket=short_dir / "e.sock",
                        data=short_dir / "data")
    return svc.start_background()


def codes_within(client: IpcClient, bench_s: float, wall_s: float = 30.0) -> set[str]:
    """Alarm codes seen in ``bench_s`` seconds of bench time from now."""
    start = client.call("status")["t_s"]
    seen: set[str] = set()
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        status = client.call("status")
        seen |= {a["code"] for a in status["alarms"]}
        if status["t_s"] - start >= bench_s:
            return seen
        time.sleep(0.02)
    raise AssertionError(f"the bench clock did not advance {bench_s} s in {wall_s} s")


@pytest.fixture
def client_for(short_dir):
    started = []

    def make(text: str = "") -> IpcClient:
        svc = engine(short_dir, text)
        started.append(svc)
        client = IpcClient(short_dir / "e.sock", timeout_s=30)
        started.append(client)
        client.call("take_control")
        return client

    yield make
    for part in reversed(started):
        (part.close if isinstance(part, IpcClient) else part.stop)()


@pytest.mark.parametrize("slip", [1.0, 0.5])
def test_wheel_sensors_that_disagree_raise_wheel_disagree(client_for, slip):
    client = client_for()
    client.call("sim_set", ground_speed_kmh=4.0)
    client.call("sim_faults", wheel_1_slip=slip)  # roller 1 sees half the travel
    seen = codes_within(client, 6.0)
    assert ("WHEEL_DISAGREE" in seen) == (slip != 1.0), seen


def test_an_unreachable_auto_target_is_held_and_raises_target_limited(client_for):
    client = client_for()
    client.call("sim_set", ground_speed_kmh=2.0)
    client.call("set_mode", mode="auto", rate_kg_ha=300.0)  # reachable at 2 km/h
    assert "TARGET_LIMITED" not in codes_within(client, 4.0)
    client.call("sim_set", ground_speed_kmh=12.0)  # 3600 g/min a motor: beyond 5 V
    assert "TARGET_LIMITED" in codes_within(client, 3.0)
    status = client.call("status")
    assert status["mode"] == "auto"  # held at the limit, not stopped
    client.call("set_mode", mode="stop")


@pytest.mark.parametrize("gain", [0.985, 0.6])
def test_a_plant_too_weak_for_the_target_raises_off_rate(client_for, gain):
    """A motor 40 % weaker than its calibration cannot reach 150 kg/h even at 5 V: the
    flow stays far below the target (the default simulator's 1.5 % does not)."""
    client = client_for(f"[simulator]\nspeed_gain_factor = {gain}\n")
    client.call("set_mode", mode="manual", rate_kg_h=150.0)
    seen = codes_within(client, 15.0)
    assert ("OFF_RATE" in seen) == (gain < 0.9), seen
    client.call("set_mode", mode="stop")
