"""``fertibench commission`` end to end (issue 13): ``--yes --json`` on the simulated
bench, the report, ``--status``; a bench marked ``simulated = false`` on a standalone
``fertibench sim-plc`` refuses ``run`` until commissioned; a PLC with another program is
refused at connect with both versions named."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

from app.cli import main
from app.engine.launcher import stop_engine


def test_commission_yes_json_on_the_simulated_bench(env, capsys):
    assert main(["commission", "--yes", "--json", "--options", '{"ramp_from_v": 1.4}']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["passed"] is True and out["status"] == "completed"
    assert {"name", "passed", "measured"} <= set(out["steps"][0])
    assert abs(out["watchdog_trip_ms"] - out["configured_watchdog_ms"]) <= 100
    assert main(["commission", "--status", "--json"]) == 0
    state = json.loads(capsys.readouterr().out)
    assert state["state"] == "passed" and state["run_id"] == out["run_id"]
    assert main(["report", out["run_id"], "--format", "html"]) == 0
    html = capsys.readouterr().out
    assert "Commissioning" in html and "heartbeat watchdog trip" in html
    assert main(["report", out["run_id"], "--format", "json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["summary"]["watchdog_trip_ms"] == out["watchdog_trip_ms"]


def test_commission_refuses_bad_options_before_starting(env, capsys):
    assert main(["commission", "--yes", "--options", '{"da_tolerance_v": 0}']) == 2
    assert "options.da_tolerance_v: must be within [0.001, 1] V" in capsys.readouterr().err


def test_a_plc_with_another_program_is_refused_at_connect(env, capsys):
    cfg = env / "wrong.toml"
    cfg.write_text("[simulator]\nplc_program_version = 107\n")
    assert main(["engine", "--config", str(cfg), "--time-scale", "max"]) == 2
    err = capsys.readouterr().err
    assert "connect refused" in err and "1.07" in err and "2.00" in err


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_real_bench_on_sim_plc_refuses_run_until_commissioned(env):
    """The whole flow through processes: ``sim-plc --hands`` as the PLC, ``run`` refused,
    ``commission`` answered on its terminal by a technician (this test: it turns the
    rollers through sim-plc's hands and types the DA that the PLC reports), ``run``."""
    port = _free_port()
    e = dict(os.environ)
    plc = subprocess.Popen([sys.executable, "-m", "app.cli", "sim-plc", "--hands", "--port",
                            str(port)], env=e, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                           text=True)
    cfg = env / "real.toml"
    cfg.write_text(f"[bench]\nsimulated = false\n[devices.plc.link]\nport = {port}\n")
    run = [sys.executable, "-m", "app.cli", "run", "--config", str(cfg), "--mode", "manual",
           "--voltage-v", "2", "--duration-s", "1", "--json"]
    try:
        assert "simulated FX3U" in plc.stdout.readline()
        refused = subprocess.run(run, env=e, capture_output=True, text=True, timeout=60)
        assert refused.returncode == 2
        assert "commissioning: this bench has not been commissioned" in refused.stderr
        from app import config
        from app.engine.ipc import IpcClient
        from app.engine.launcher import ensure_engine

        sock, _ = ensure_engine(config.load(cfg), str(cfg), None)
        with IpcClient(sock, timeout_s=30) as client:
            client.call("take_control")
            client.subscribe()
            run_id = client.call("procedure_start", procedure="commission", options={
                "ramp_from_v": 1.5, "ramp_hold_s": 8.0, "da_points_v": [1.0, 2.5]})["run_id"]
            summary = _technician(client, run_id, plc, port)
        assert summary["passed"] is True, [s for s in summary["steps"] if not s["passed"]]
        ok = subprocess.run(run, env=e, capture_output=True, text=True, timeout=60)
        assert ok.returncode == 0, ok.stderr
        assert json.loads(ok.stdout)["status"] == "completed"
    finally:
        stop_engine("default")
        plc.terminate()
        plc.wait(10)


def _technician(client, run_id, plc, port):
    from devices.fx3u import Fx3uPlc
    from devices.modbus import ModbusLink, ModbusSettings

    with ModbusLink(ModbusSettings(port=port, name="voltmeter")) as link:
        meter = Fx3uPlc(link, name="voltmeter")
        last = None
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            msg = client.poll(0.5)
            if msg is not None and msg.type == "event" and msg.event == "run_ended":
                return client.call("status")["last_procedure"]["summary"]
            if msg is None or msg.type != "telemetry":
                continue
            req = (msg.data.get("procedure") or {}).get("awaiting")
            if not req or req["prompt"] != last:
                last = None
            if not req or req["prompt"] == last:
                continue
            last = req["prompt"]
            if "reading" in req["accepts"]:
                data = {"value": meter.read_inputs().da_applied_v}
                client.call("procedure_input", run_id=run_id, kind="reading", data=data)
                continue
            if req["point_key"] in ("wheel_1", "wheel_2", "shaft"):
                plc.stdin.write(f"turn {req['point_key']} 1 0.5\n")
                plc.stdin.flush()
                assert plc.stdout.readline().strip() == "ok"
                time.sleep(0.8)
            client.call("procedure_input", run_id=run_id, kind="confirm", data={})
    raise AssertionError("commissioning did not end in time")
