"""The engine end to end on the simulated bench, through its socket.

Loop logic runs on the stepped clock (``time_scale="max"``: no sleeps, deterministic
cycles); one short test runs in real time. Faults come from the simulator's injection.
"""

from __future__ import annotations

import csv
import gzip
import re
import socket
import time

import pytest

from app.config import Config, loads
from app.engine.ipc import EngineError, IpcClient
from app.engine.paths import EngineAlreadyRunning
from app.engine.recorder import read_cycle_log
from app.engine.service import EngineService


@pytest.fixture
def env(short_dir, monkeypatch):
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    return short_dir


def start(env, cfg: Config | None = None, time_scale="max") -> EngineService:
    return EngineService(cfg or Config(), time_scale=time_scale, socket=env / "e.sock",
                         data=env / "data").start_background()


def wait_t(client: IpcClient, t_s: float, timeout_s: float = 30.0) -> dict:
    """Telemetry until the engine clock passes ``t_s``; returns the last snapshot."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = client.poll(1.0)
        if msg is not None and msg.type == "telemetry" and msg.data["t_s"] >= t_s:
            return msg.data
    raise AssertionError(f"engine clock did not reach {t_s} s")


def events(client: IpcClient, name: str, timeout_s: float = 10.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = client.poll(0.5)
        if msg is not None and msg.type == "event" and msg.event == name:
            return msg.data
    raise AssertionError(f"no {name} event")


def test_manual_rate_reaches_target_and_every_cycle_is_recorded(env):
    svc = start(env)
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            c.subscribe()
            t0 = c.call("status")["t_s"]
            run_id = c.call("set_mode", mode="manual", rate_kg_h=100.0)["run_id"]
            data = wait_t(c, t0 + 20.0)
            assert data["mode"] == "manual" and data["run_id"] == run_id
            assert data["flow_g_min"] == pytest.approx(data["target_flow_g_min"], rel=0.02)
            c.call("set_mode", mode="stop")
            summary = c.call("run_summary", run_id=run_id)
    finally:
        svc.stop()
    assert summary["status"] == "completed" and abs(summary["error_pct"]) < 1.0
    assert summary["overruns"] == 0 and summary["alarms"] == []
    meta, columns, rows = read_cycle_log(env / "data" / "runs" / f"{run_id}.csv")
    assert meta["config_hash"] == Config().hash and meta["calibration_version"] == 2  # speed v1, discharge v2
    cycles = [r["cycle"] for r in rows]
    assert cycles == list(range(cycles[0], cycles[0] + len(cycles)))  # no cycle missing
    assert summary["cycles"] == len(rows)


def test_unreachable_preset_is_refused_with_the_reason(env):
    svc = start(env)
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            with pytest.raises(EngineError, match=r"needs 64.7 r/min .* > 58.2 r/min"):
                c.call("set_mode", mode="manual", preset_kg_h=200.0)
            check = c.call("check_target", kind="preset", value=200.0)
            assert not check["reachable"] and "64.7" in check["reason"]
            assert c.call("status")["mode"] == "stop"
            with pytest.raises(EngineError, match="preset_kg_h must be one of"):
                c.call("set_mode", mode="manual", preset_kg_h=120.0)
            with pytest.raises(EngineError, match="unknown argument"):
                c.call("set_mode", mode="manual", rate_kg_h=50, colour="red")
    finally:
        svc.stop()


def test_auto_mode_follows_fixed_ground_speed_and_stops_below_minimum(env):
    svc = start(env)
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            c.subscribe()
            t0 = c.call("status")["t_s"]
            c.call("set_mode", mode="auto", rate_kg_ha=300.0, speed_source="fixed",
                   speed_kmh=3.0)
            data = wait_t(c, t0 + 20.0)
            # G2 per motor: Q k_v V B / 0.6 = 300 * 1.05 * 3 * 0.6 / 0.6 = 945 g/min
            assert data["target_flow_g_min"] == pytest.approx(945.0)
            assert data["flow_g_min"] == pytest.approx(945.0, rel=0.02)
            # The total the auto target amounts to (it read 0.0, or a stale manual one):
            # 945 g/min x 2 motors x 60 / 1000 = 113.4 kg/h.
            assert data["target_rate_kg_h"] == pytest.approx(113.4)
            c.call("set_mode", mode="stop")
            data = wait_t(c, data["t_s"] + 0.5)
            assert (data["target_rate_kg_h"], data["target_speed_rpm"], data["error_rpm"]) \
                == (0.0, 0.0, None), "no target (or its error) shown after a stop"
            c.call("set_mode", mode="manual", voltage_v=3.0)
            data = wait_t(c, data["t_s"] + 0.5)
            cal = svc.engine.rig.calibration
            flow = cal.flow_for_speed_g_min(cal.speed_for_voltage_rpm(3.0), 10.0)
            assert data["target_rate_kg_h"] == pytest.approx(flow * 2 * 0.06)
            c.call("set_mode", mode="stop")
            c.call("sim_set", ground_speed_kmh=0.0)
            c.call("set_mode", mode="auto", rate_kg_ha=300.0)  # sensors: standing still
            data = wait_t(c, data["t_s"] + 5.0)
            assert data["target_flow_g_min"] == 0.0 and data["voltage_v"] == 0.0
    finally:
        svc.stop()


def test_comms_outage_goes_safe_within_three_cycles_and_needs_acknowledge(env):
    svc = start(env)
    log = None
    try:
        with IpcClient(svc.socket_path, timeout_s=15) as c:
            c.call("take_control")
            c.subscribe()
            t0 = c.call("status")["t_s"]
            run_id = c.call("set_mode", mode="manual", rate_kg_h=100.0)["run_id"]
            wait_t(c, t0 + 5.0)
            c.call("sim_faults", outage_s=3.0)  # real seconds; a failed cycle takes ~0.4 s
            alarm = events(c, "alarm")
            assert alarm["code"] == "COMMS_LOST" and alarm["severity"] == "stop"
            ended = events(c, "run_ended")
            assert ended["status"] == "failed"
            time.sleep(3.0)  # the outage ends
            data = wait_t(c, c.call("status")["t_s"] + 1.0)
            assert data["comms_ok"] and data["mode"] == "stop" and data["voltage_v"] == 0.0
            sim = svc.devices.sim
            assert sim.plc.applied_raw == 0  # the safe state reached the PLC
            with pytest.raises(EngineError, match="acknowledged"):
                c.call("set_mode", mode="manual", rate_kg_h=100.0)
            c.call("ack_alarm", all=True)
            assert c.call("set_mode", mode="manual", rate_kg_h=100.0)["run_id"]
            c.call("set_mode", mode="stop")
            log = env / "data" / "runs" / f"{run_id}.csv"
    finally:
        svc.stop()
    _, _, rows = read_cycle_log(log)
    failed = [i for i, r in enumerate(rows) if not r["comms_ok"]]
    assert failed, "failed cycles are recorded"
    first = failed[0]
    assert rows[-1]["mode"] == "stop" or len(failed) <= 3
    assert all(not rows[i]["comms_ok"] for i in failed[:3])
    assert "COMMS_LOST" in (rows[-1]["faults"] or "")
    assert len(rows) - first <= 3 + 1  # the run ended within 3 failed cycles


def test_stalled_shaft_sensor_raises_stall_and_stops(env):
    svc = start(env)
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            c.subscribe()
            c.call("sim_faults", shaft_stuck=True)
            c.call("set_mode", mode="manual", rate_kg_h=100.0)
            alarm = events(c, "alarm", 20)
            assert alarm["code"] == "STALL"
            assert c.call("status")["mode"] == "stop"
    finally:
        svc.stop()


def test_second_engine_on_the_same_bench_refuses(env):
    svc = start(env)
    try:
        with pytest.raises(EngineAlreadyRunning, match="pid"):
            EngineService(Config(), time_scale="max", socket=env / "e2.sock",
                          data=env / "data")._build()
    finally:
        svc.stop()


def test_watchers_cannot_drive_and_params_apply_with_diff(env):
    svc = start(env)
    try:
        with IpcClient(svc.socket_path) as a, IpcClient(svc.socket_path) as b:
            a.call("take_control")
            with pytest.raises(EngineError, match="control is held by client"):
                b.call("set_mode", mode="manual", rate_kg_h=50.0)
            assert b.call("status")["mode"] == "stop"
            changed = a.call("set_params", machine={"gate_mm": 20.0})["changed"]
            assert changed == {"machine.gate_mm": [10.0, 20.0]}
            assert a.call("get_params")["machine"]["gate_mm"] == 20.0
            with pytest.raises(EngineError, match=r"machine\.gate_mm: must be within"):
                a.call("set_params", machine={"gate_mm": 500})
            with pytest.raises(EngineError, match="unknown command"):
                a.call("fly")
    finally:
        svc.stop()


def test_real_time_cycles_are_on_schedule(env):
    svc = start(env, time_scale=None)
    try:
        with IpcClient(svc.socket_path) as c:
            c.subscribe()
            time.sleep(2.5)
            data = wait_t(c, 0.0)
    finally:
        svc.stop()
    assert data["overruns"] == 0
    assert data["lateness_ms"]["p99"] is not None and data["lateness_ms"]["p99"] < 20.0


def test_session_log_records_every_cycle_with_header(env):
    svc = start(env)
    try:
        with IpcClient(svc.socket_path) as c:
            c.subscribe()
            wait_t(c, c.call("status")["t_s"] + 3.0)
            session = c.call("status")["session_id"]
    finally:
        svc.stop()
    path = env / "data" / "runs" / f"{session}.csv.gz"  # compressed: every cycle, all day
    lines = gzip.decompress(path.read_bytes()).decode("utf-8").splitlines()
    assert lines[0].startswith("# fertibench cycle log")
    header = next(csv.reader([next(x for x in lines if not x.startswith("#"))]))
    assert header[:3] == ["t_s", "cycle", "mode"]
    _, _, rows = read_cycle_log(path)
    assert len(rows) >= 30


def test_liquid_rig_manual_flow(env):
    cfg = loads('[bench]\nrig = "liquid"\n')
    svc = start(env, cfg)
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            c.subscribe()
            t0 = c.call("status")["t_s"]
            c.call("set_mode", mode="manual", flow_m3_h=0.6)
            data = wait_t(c, t0 + 90.0, timeout_s=60)
            assert data["flow_m3_h"] == pytest.approx(0.6, abs=0.03)
            with pytest.raises(EngineError, match="granular rig only"):
                c.call("set_mode", mode="auto", rate_kg_ha=100)
    finally:
        svc.stop()


def test_plc_side_control_writes_target_and_fx3u_parameters(env):
    cfg = loads('[controller]\nside = "plc"\n')
    svc = start(env, cfg)
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            c.subscribe()
            t0 = c.call("status")["t_s"]
            c.call("set_mode", mode="manual", rate_kg_h=100.0)
            data = wait_t(c, t0 + 30.0)
            plc = svc.devices.sim.plc
            assert plc._pid is not None  # the ladder's PID runs (mode 2)
            assert data["shaft_speed_rpm"] == pytest.approx(data["target_speed_rpm"], rel=0.03)
            assert 0.0 < data["voltage_v"] <= 5.0  # read back from the PLC's DA register
    finally:
        svc.stop()


def test_liquid_bp_pid_runs_and_refuses_granular_controllers(env):
    svc = start(env, loads('[bench]\nrig = "liquid"\n[controller]\nkind = "bp-pid"\n'))
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            c.subscribe()
            t0 = c.call("status")["t_s"]
            c.call("set_mode", mode="manual", flow_m3_h=0.3)
            data = wait_t(c, t0 + 20.0, timeout_s=60)
            assert 0.0 <= data["frequency_hz"] <= 400.0 and data["flow_m3_h"] >= 0.0
            with pytest.raises(EngineError, match="granular rig only"):
                c.call("set_params", controller={"kind": "predictive"})
    finally:
        svc.stop()


@pytest.mark.parametrize("kind", ["pid", "pid-positional", "ba-bp-pid"])
def test_liquid_controllers_hold_the_flow_they_are_asked_for(env, kind):
    """Behaviour, not ranges (issue 14): 0.3 m³/h from rest through the engine, within
    3 % of it after 60 s of bench time and staying there. (BP-PID from its random
    initial weights swings 0-400 Hz on this line -- 0.17, 0.81, 0.66, 0.22 m³/h at 10,
    20, 40, 60 s -- which is the paper's case for the bat algorithm: issue 15.)"""
    svc = start(env, loads(f'[bench]\nrig = "liquid"\n[controller]\nkind = "{kind}"\n'))
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            c.subscribe()
            t0 = c.call("status")["t_s"]
            c.call("set_mode", mode="manual", flow_m3_h=0.3)
            for t in (60.0, 70.0, 80.0):
                data = wait_t(c, t0 + t, timeout_s=120)
                assert data["flow_m3_h"] == pytest.approx(0.3, rel=0.03), (t, data)
    finally:
        svc.stop()


def test_corrupted_replies_never_reach_the_estimators_and_are_flagged(env):
    """5 % of the PLC's TCP replies with one flipped bit (no CRC on TCP): no ground or
    shaft speed beyond the bench's physics, the shaft counter never jumps, every rejected
    read is a flagged row, SENSOR_FAULT is raised; the run goes on."""
    svc = start(env)
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            c.subscribe()
            t0 = c.call("status")["t_s"]
            run_id = c.call("set_mode", mode="manual", rate_kg_h=100.0)["run_id"]
            c.call("sim_faults", corrupt_probability=0.05)
            wait_t(c, t0 + 40.0, timeout_s=120.0)
            c.call("sim_faults", clear=True)
            status = c.call("status")
            alarms = status["alarms"]
            c.call("set_mode", mode="stop")
    finally:
        svc.stop()
    _, _, rows = read_cycle_log(env / "data" / "runs" / f"{run_id}.csv")
    flagged = [r for r in rows if r["rejected"]]
    assert flagged, "some corrupted reads decoded as numbers and were rejected"
    assert all("SENSOR_FAULT" in (r["faults"] or "") for r in flagged)
    assert any(a["code"] == "SENSOR_FAULT" for a in alarms)
    assert max(max(r["speed_1_kmh"] or 0, r["speed_2_kmh"] or 0) for r in rows) < 40.0
    assert max(r["shaft_speed_rpm"] or 0 for r in rows) < 150.0
    pulses = [r["shaft_pulses"] for r in rows if r["shaft_pulses"] is not None]
    assert all(0 <= b - a <= 8 for a, b in zip(pulses, pulses[1:], strict=False))
    assert status["mode"] == "manual", ("the run survived the faults", alarms)


def test_every_plc_watchdog_trip_is_an_alarm_row_and_needs_acknowledgement(env):
    """The PLC's own heartbeat watchdog forced 0 V: the run stops, DEVICE_ERROR is a
    stop-class alarm (the next start is refused until it is acknowledged), and a second
    trip is a second row."""
    svc = start(env)
    try:
        driver = svc.engine.rig.plc
        beat = driver._next_heartbeat
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            c.subscribe()
            for _trip in range(2):
                c.call("set_mode", mode="manual", rate_kg_h=100.0)
                wait_t(c, c.call("status")["t_s"] + 2.0)
                frozen = beat()
                driver._next_heartbeat = lambda frozen=frozen: frozen  # the PC hangs
                alarm = events(c, "alarm", 20)
                driver._next_heartbeat = beat
                assert alarm["code"] == "DEVICE_ERROR" and alarm["severity"] == "stop"
                assert "watchdog" in alarm["message"]
                wait_t(c, c.call("status")["t_s"] + 0.5)
                assert c.call("status")["mode"] == "stop"
                with pytest.raises(EngineError, match="acknowledged"):
                    c.call("set_mode", mode="manual", rate_kg_h=100.0)
                c.call("ack_alarm", all=True)
        trips = [a for a in svc.store.alarms() if a.code == "DEVICE_ERROR"]
    finally:
        svc.stop()
    assert len(trips) == 2


def test_a_run_ends_in_the_engine_at_its_duration_without_its_client(env):
    """The client that started a 3 s run dies at once: the engine still ends the run at
    3 s of bench time, status completed, and says why."""
    svc = start(env)
    try:
        c = IpcClient(svc.socket_path).__enter__()
        c.call("take_control")
        t0 = c.call("status")["t_s"]
        run_id = c.call("set_mode", mode="manual", rate_kg_h=100.0, duration_s=3.0)["run_id"]
        c._sock.shutdown(socket.SHUT_RDWR)  # the client dies without a word
        with IpcClient(svc.socket_path) as w:
            w.subscribe()
            ended = events(w, "run_ended", 30)
            status = w.call("status")
            wait_t(w, status["t_s"] + 0.3)  # the PLC applies the 0 V on its next scan
        assert ended["run_id"] == run_id and ended["status"] == "completed"
        assert ended["ended_by"] == "duration reached"
        assert status["mode"] == "stop" and status["t_s"] - t0 < 3.0 + 2.0
        assert svc.devices.sim.plc.applied_raw == 0
    finally:
        svc.stop()


def test_a_leased_run_stops_within_a_second_of_its_clients_death(env):
    svc = start(env, time_scale=1.0)
    try:
        c = IpcClient(svc.socket_path).__enter__()
        c.call("take_control")
        c.call("set_mode", mode="manual", rate_kg_h=100.0, duration_s=600.0,
               stop_on_disconnect=True)
        with IpcClient(svc.socket_path) as w:
            w.subscribe()
            time.sleep(0.5)
            t_kill = time.monotonic()
            c._sock.shutdown(socket.SHUT_RDWR)  # as a killed process: FIN at once
            ended = events(w, "run_ended", 5)
            stopped_s = time.monotonic() - t_kill
            wait_t(w, w.call("status")["t_s"] + 0.3)
        assert ended["status"] == "aborted" and "disconnected" in ended["ended_by"]
        assert stopped_s < 1.0
        assert svc.devices.sim.plc.applied_raw == 0
    finally:
        svc.stop()


@pytest.mark.parametrize(("extra", "words"), [
    ({"duration_s": 1e308}, "duration_s must be a number in (0, 604800]"),
    ({"duration_s": -1}, "duration_s"),
    ({"duration_s": "abc"}, "duration_s"),
    ({"stop_on_disconnect": "yes"}, "stop_on_disconnect must be true or false"),
])
def test_run_limits_are_validated_and_named(env, extra, words):
    svc = start(env)
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            with pytest.raises(EngineError, match=re.escape(words)):
                c.call("set_mode", mode="manual", rate_kg_h=100.0, **extra)
            assert c.call("status")["mode"] == "stop"
    finally:
        svc.stop()


def test_a_cut_cable_leaves_the_motor_driven_for_at_most_300_ms(env):
    """Real time: the link is cut both ways (the engine's safe write cannot arrive either);
    the PLC's own watchdog (250 ms) zeroes the DA; the alarm reaches a client soon after;
    the link comes back and the engine reconnects."""
    svc = start(env, time_scale=1.0)
    try:
        plc = svc.devices.sim.plc
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            c.subscribe()
            c.call("set_mode", mode="manual", rate_kg_h=100.0)
            time.sleep(2.0)
            assert plc.applied_raw > 0
            t_cut = time.monotonic()
            svc.devices.sim.modbus_faults.start_outage(1.5)
            while plc.applied_raw != 0:
                assert time.monotonic() - t_cut < 2.0, "DA still driven"
                time.sleep(0.002)
            safe_ms = (time.monotonic() - t_cut) * 1000
            alarm = events(c, "alarm", 5)
            alarm_ms = (time.monotonic() - t_cut) * 1000
            time.sleep(1.6)
            data = wait_t(c, c.call("status")["t_s"] + 0.5)
    finally:
        svc.stop()
    print(f"safe output {safe_ms:.0f} ms, alarm {alarm_ms:.0f} ms")
    assert safe_ms <= 300, safe_ms
    assert alarm["code"] == "COMMS_LOST" and alarm_ms <= 1000, alarm_ms
    assert data["comms_ok"]


def test_every_period_has_a_row_even_when_a_cycle_overruns(env):
    """One read stalls 350 ms (a slow device): the three periods without a cycle still get
    their rows at their scheduled times, flagged; the run's statistics skip them."""
    svc = start(env, time_scale=1.0)
    try:
        rig = svc.engine.rig
        real_read, stalls = rig.read, []

        def slow_read(now_s=0.0):
            if not stalls and svc.engine.mode == "manual" and now_s > t_stall:
                stalls.append(now_s)
                time.sleep(0.35)
            return real_read(now_s)

        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            t_stall = c.call("status")["t_s"] + 1.0
            rig.read = slow_read
            run_id = c.call("set_mode", mode="manual", rate_kg_h=100.0)["run_id"]
            time.sleep(2.5)
            c.call("set_mode", mode="stop")
    finally:
        svc.stop()
    _, _, rows = read_cycle_log(env / "data" / "runs" / f"{run_id}.csv")
    t = [r["t_s"] for r in rows]
    gaps = [b - a for a, b in zip(t, t[1:], strict=False)]
    assert stalls and max(gaps) < 0.1 + 0.06, max(gaps)
    filler = [r for r in rows if (r["rejected"] or "").startswith("no cycle")]
    assert len(filler) >= 2 and all(r["overrun"] and not r["comms_ok"] for r in filler)


def test_the_vfd_stops_the_pump_by_itself_when_the_line_is_cut(env):
    """Liquid rig, real time: the drive's own comms-loss stop (set and read back when the
    run started) stops the pump within 300 ms of a cut; the engine's stop cannot arrive."""
    svc = start(env, loads('[bench]\nrig = "liquid"\n'), time_scale=1.0)
    try:
        physics = svc.devices.sim.physics
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            c.subscribe()
            c.call("set_mode", mode="manual", flow_m3_h=0.6)
            time.sleep(1.5)
            assert physics.running
            data = wait_t(c, c.call("status")["t_s"] + 0.2)
            assert data["comms_loss_stop"].startswith("comms-loss stop on")
            t_cut = time.monotonic()
            svc.devices.sim.modbus_faults.start_outage(1.5)
            while physics.running:
                assert time.monotonic() - t_cut < 2.0, "pump still running"
                time.sleep(0.002)
            stop_ms = (time.monotonic() - t_cut) * 1000
            alarm = events(c, "alarm", 5)
    finally:
        svc.stop()
    print(f"VFD stopped {stop_ms:.0f} ms after the cut")
    assert stop_ms <= 300, stop_ms
    assert alarm["code"] == "COMMS_LOST"


@pytest.mark.parametrize("time_scale", [1.0, "max"])
def test_a_dead_simulator_thread_takes_the_bench_to_the_safe_state(env, time_scale):
    """The physics raises (a simulator bug): its devices go silent instead of answering
    frozen values, the run stops, DEVICE_ERROR (stop) says why, no restart."""
    svc = start(env, time_scale=time_scale)
    try:
        sim = svc.devices.sim
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            c.subscribe()
            c.call("set_mode", mode="manual", rate_kg_h=100.0)
            wait_t(c, c.call("status")["t_s"] + 1.0)

            def broken(*_a, **_k):
                raise RuntimeError("physics exploded")

            sim.plc.tick = broken
            alarm = events(c, "alarm", 10)
            assert alarm["code"] == "DEVICE_ERROR" and "physics exploded" in alarm["message"]
            assert alarm["severity"] == "stop"
            deadline = time.monotonic() + 5
            while c.call("status")["mode"] != "stop":
                assert time.monotonic() < deadline
                time.sleep(0.05)
            c.call("ack_alarm", all=True)
            with pytest.raises(EngineError):
                c.call("set_mode", mode="manual", rate_kg_h=100.0)
    finally:
        svc.stop()
    assert sim.failure and sim.modbus_faults.outage_active
