"""Selecting ``ba-bp-pid`` on a running liquid rig: the bat algorithm (about 8 s of both
CPUs) runs off the control loop -- the selection is refused, naming why, until its
weights exist, and the loop stays on time meanwhile -- then the same selection works."""

from __future__ import annotations

import time

import pytest

from app.config import loads
from app.engine.ipc import EngineError, IpcClient
from app.engine.service import EngineService


@pytest.fixture
def env(short_dir, monkeypatch):
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    return short_dir


def test_ba_bp_pid_is_tuned_off_the_loop(env):
    cfg = loads('[bench]\nrig = "liquid"\n[controller]\nkind = "pid"\n')
    svc = EngineService(cfg, time_scale=1.0, socket=env / "e.sock",
                        data=env / "data").start_background()
    try:
        with IpcClient(svc.socket_path, timeout_s=10.0) as c:
            c.call("take_control")
            c.subscribe()
            with pytest.raises(EngineError, match="computed off the control loop"):
                c.call("set_params", controller={"kind": "ba-bp-pid"})
            deadline, accepted, late_ms = time.monotonic() + 120.0, False, [0.0]
            while time.monotonic() < deadline and not accepted:
                end = time.monotonic() + 1.0
                while time.monotonic() < end:  # the loop's lateness meanwhile
                    msg = c.poll(0.5)
                    if msg is not None and msg.type == "telemetry":
                        late_ms.append((msg.data["lateness_ms"] or {}).get("max") or 0.0)
                try:
                    c.call("set_params", controller={"kind": "ba-bp-pid"})
                    accepted = True
                except EngineError as exc:
                    assert "computed off the control loop" in str(exc)
            assert accepted
            assert c.call("get_params")["controller"]["kind"] == "ba-bp-pid"
        # No cycle waited for the tuning: in the loop it held one cycle for seconds.
        assert max(late_ms) < 1000.0, max(late_ms)
    finally:
        svc.stop()
