"""The engine as a real process: SIGTERM leaves outputs safe and records closed; a
client killed with SIGKILL mid-run leaves the run going."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from app.engine.ipc import IpcClient
from app.engine.launcher import wait_for_socket
from app.engine.recorder import read_cycle_log
from app.engine.store import Store
from devices.fx3u import DaScaling, Fx3uPlc, Fx3uRegisterMap
from devices.modbus import ModbusLink, ModbusSettings


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def env(short_dir):
    e = {**os.environ, "FERTIBENCH_RUNTIME_DIR": str(short_dir / "run"),
         "FERTIBENCH_DATA_DIR": str(short_dir / "data")}
    (short_dir / "data").mkdir()
    return short_dir, e


def spawn(args, env, **kw):
    return subprocess.Popen([sys.executable, "-m", "app.cli", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, **kw)


def stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    proc.stdout.close()


def test_sigterm_leaves_plc_outputs_safe_and_records_closed(env):
    root, e = env
    port = free_port()
    plc = spawn(["sim-plc", "--port", str(port)], e)
    cfg = root / "real.toml"
    cfg.write_text(f"[bench]\nsimulated = false\n[devices.plc.link]\nport = {port}\n")
    engine = None
    try:
        time.sleep(0.2)
        wait_port(port)
        engine = spawn(["engine", "--config", str(cfg)], e)
        sock = root / "run" / "default.sock"
        wait_for_socket(sock, 20, engine)
        with IpcClient(sock) as c:
            c.call("take_control")
            c.call("commission_override", reason="test: a standalone simulated FX3U")
            run_id = c.call("set_mode", mode="manual", voltage_v=4.0)["run_id"]
            time.sleep(1.0)
        link = ModbusLink(ModbusSettings(port=port, name="check"))
        with link:
            driver = Fx3uPlc(link, Fx3uRegisterMap(), DaScaling(), "check")
            assert driver.read_inputs().da_applied_v == pytest.approx(4.0)
            engine.send_signal(signal.SIGTERM)
            assert engine.wait(15) == 0
            r = driver.read_inputs()
            assert r.da_applied_v == 0.0  # the engine commanded the safe state on exit
            mode = link.read_holding(Fx3uRegisterMap().control_mode, 1)[0]
            assert mode == 0
        store = Store(root / "data" / "fertibench.sqlite")
        try:
            run = store.run(run_id)
            assert run.status == "aborted" and run.ended_at
        finally:
            store.close()
        _, _, rows = read_cycle_log(root / "data" / "runs" / f"{run_id}.csv")
        assert len(rows) >= 8  # ~1 s at 100 ms, flushed and closed
    finally:
        if engine is not None:
            stop(engine)
        stop(plc)


def wait_port(port, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise AssertionError(f"port {port} did not open")


CLIENT = """
import sys, time
from app.engine.ipc import IpcClient
c = IpcClient(sys.argv[1])
c.call("take_control")
c.call("set_mode", mode="manual", rate_kg_h=100.0)
print("driving", flush=True)
time.sleep(60)
"""


def test_sigkill_of_a_client_mid_run_leaves_the_run_going(env):
    root, e = env
    engine = spawn(["engine", "--time-scale", "2"], e)
    try:
        sock = root / "run" / "default.sock"
        wait_for_socket(sock, 20, engine)
        client = subprocess.Popen([sys.executable, "-c", CLIENT, str(sock)], env=e,
                                  stdout=subprocess.PIPE, text=True)
        assert client.stdout.readline().strip() == "driving"
        client.send_signal(signal.SIGKILL)
        client.wait()
        client.stdout.close()
        time.sleep(0.5)
        with IpcClient(sock) as c:
            status = c.call("status")
            assert status["mode"] == "manual" and status["run_id"]
            c.call("take_control")  # released by the dead client's disconnect
            c.call("shutdown")
        assert engine.wait(15) == 0
    finally:
        stop(engine)
