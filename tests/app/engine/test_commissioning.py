"""Commissioning (issue 13): the PLC program version at connect, the commission
procedure on the simulated bench, the record per device configuration, the gate on a
real bench and its override."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import pytest

from app import config
from app.engine.ipc import IpcClient
from app.engine.ipc_protocol import IpcError
from app.engine.service import EngineService
from app.engine.store import Store
from devices.fx3u import DaScaling, Fx3uPlc, Fx3uRegisterMap
from devices.modbus import ModbusLink, ModbusSettings
from devices.sim.bench import SimulatedBench

#: Quicker motor thresholds (the default ramp starts 0.3 V below the stop voltage).
FAST = {"ramp_from_v": 1.4}


def answer_all(client: IpcClient, run_id: str, *, hands=None, timeout_s: float = 120.0,
               refuse: tuple[str, ...] = ()) -> dict[str, Any]:
    """Play the technician: confirm every step, type the proposed reading (or
    ``hands(request)``'s), record failures instead of repeating; until the run ends."""
    last = None  # the prompt answered last (telemetry repeats it until it is taken)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = client.poll(0.5)
        if msg is not None and msg.type == "event" and msg.event == "run_ended" \
                and msg.data.get("run_id") == run_id:
            return client.call("status")["last_procedure"]
        if msg is None or msg.type != "telemetry":
            continue
        proc = msg.data.get("procedure") or {}
        req = proc.get("awaiting")
        if not req or req["prompt"] != last:
            last = None
        if not req or req["prompt"] == last:
            continue
        last = req["prompt"]
        data = {"point_key": req["point_key"]} if req["point_key"] else {}
        if hands is not None:
            reply = hands(req)
            if reply is not None:
                client.call("procedure_input", run_id=run_id, kind=reply[0],
                            data={**data, **reply[1]})
                continue
        if "reading" in req["accepts"]:
            client.call("procedure_input", run_id=run_id, kind="reading",
                        data={**data, "value": req["proposed"]["value"]})
        else:
            client.call("procedure_input", run_id=run_id, kind="confirm", data=data)
    raise AssertionError("the commissioning did not end in time")


@pytest.fixture
def sim_engine(short_dir):
    svc = EngineService(config.Config(), time_scale="max", socket=short_dir / "e.sock",
                        data=short_dir / "data").start_background()
    try:
        with IpcClient(short_dir / "e.sock", timeout_s=30) as client:
            client.call("take_control")
            client.subscribe()
            yield svc, client
    finally:
        svc.stop()


def test_commissioning_the_simulated_bench_passes_and_is_recorded(sim_engine, short_dir):
    svc, client = sim_engine
    run_id = client.call("procedure_start", procedure="commission", options=FAST,
                         operator="Li Wei")["run_id"]
    last = answer_all(client, run_id)
    s = last["summary"]
    assert last["status"] == "completed" and s["passed"] is True, s["failed_steps"]
    names = [st["name"] for st in s["steps"]]
    assert names == ["link", "watchdog", "wheel_1", "wheel_2", "shaft", "da:0.000",
                     "da:1.000", "da:2.500", "da:5.000", "motor", "scale_zero",
                     "scale_mass", "scale_tare"]
    assert all({"name", "passed", "measured"} <= set(st) for st in s["steps"])
    # the trip time on the PLC's own clock: within 100 ms of the configured 250 ms
    assert abs(s["watchdog_trip_ms"] - 250) <= 100
    steps = {st["name"]: st["measured"] for st in s["steps"]}
    assert steps["watchdog"]["da_before_v"] == 1.0 and steps["watchdog"]["da_after_v"] == 0
    assert steps["wheel_1"]["pulses"] == 16 and steps["shaft"]["pulses"] == 4
    assert steps["motor"]["stop_v"] == pytest.approx(1.5)
    assert steps["scale_mass"]["check_weight_g"] == pytest.approx(1000.0, abs=0.5)
    status = client.call("status")
    state = status["commissioning"]
    assert state["state"] == "passed" and state["run_id"] == run_id
    assert state["devices_hash"] == config.Config().devices_hash
    with Store(short_dir / "data" / "fertibench.sqlite") as store:
        (rec,) = store.commissioning("default")
        assert rec.state == "passed" and rec.operator == "Li Wei"
        assert len(store.points(run_id)) == len(names)  # every step stored as it ended
        # one roller turned by hand is not the two wheel sensors disagreeing (the walk)
        assert [a.code for a in store.alarms(run_id)] == []
    assert status["alarms"] == [] or all(a["acknowledged"] for a in status["alarms"])


def test_a_stuck_roller_fails_its_step_and_the_commissioning(sim_engine):
    svc, client = sim_engine
    client.call("sim_faults", wheel_2_stuck=True)
    run_id = client.call("procedure_start", procedure="commission", options=FAST)["run_id"]
    last = answer_all(client, run_id)  # a failed step is recorded, not repeated
    s = last["summary"]
    assert s["passed"] is False and s["failed_steps"] == ["wheel_2"]
    (wheel_2,) = [st for st in s["steps"] if st["name"] == "wheel_2"]
    assert wheel_2["measured"]["pulses"] == 0 and "0 pulses, expected 16" in wheel_2["message"]
    assert client.call("status")["commissioning"]["state"] == "failed"


def test_a_typed_reading_out_of_the_band_fails_and_can_be_repeated(sim_engine):
    svc, client = sim_engine
    seen = []

    def hands(req):
        if req["point_key"] == "da:2.500" and "reading" in req["accepts"]:
            seen.append(req["prompt"])
            return "reading", {"value": 2.4 if len(seen) == 1 else 2.51}
        if "repeat" in req["accepts"]:
            return "repeat", {}
        return None

    run_id = client.call("procedure_start", procedure="commission",
                         options={**FAST, "da_points_v": [2.5]})["run_id"]
    s = answer_all(client, run_id, hands=hands)["summary"]
    (da,) = [st for st in s["steps"] if st["name"] == "da:2.500"]
    assert len(seen) == 2 and da["passed"] and da["measured"]["voltmeter_v"] == 2.51


def test_bad_options_and_readings_are_refused_with_their_names(sim_engine):
    svc, client = sim_engine
    with pytest.raises(IpcError, match=r"options.watchdog_tolerance_ms: must be within "
                                       r"\[10, 1000\] ms"):
        client.call("procedure_start", procedure="commission",
                    options={"watchdog_tolerance_ms": 5})
    with pytest.raises(IpcError, match="watchdog_test_v must be below the stop voltage"):
        client.call("procedure_start", procedure="commission",
                    options={"watchdog_test_v": 2.0})
    run_id = client.call("procedure_start", procedure="commission",
                         options={**FAST, "da_points_v": [1.0]})["run_id"]

    def hands(req):
        if "reading" in req["accepts"]:
            for bad, msg in (("nan", "value must be within"), ("1,0", "value must be a number"),
                             (99, r"value must be within \[-1, 12\] V")):
                with pytest.raises(IpcError, match=msg):
                    client.call("procedure_input", run_id=run_id, kind="reading",
                                data={"value": bad})
        return None

    answer_all(client, run_id, hands=hands)


def test_an_engine_refuses_a_plc_with_another_program(short_dir):
    cfg = config.loads("[simulator]\nplc_program_version = 199\n")
    with pytest.raises(ValueError, match=r"connect refused: plc: the PLC runs program version "
                                         r"1\.99 \(D215\), this fertibench needs 2\.00"):
        EngineService(cfg, time_scale="max", socket=short_dir / "e.sock",
                      data=short_dir / "data").start_background()


def test_a_plc_reloaded_with_another_program_stops_the_bench(sim_engine):
    svc, client = sim_engine
    engine, plc = svc.engine, svc.devices.sim.plc
    client.call("set_mode", mode="manual", voltage_v=3.0)
    plc.program_version = 150  # someone downloads another program
    engine.submit(lambda: setattr(engine.rig, "program_ok", False))
    deadline = time.monotonic() + 10
    while client.call("status")["mode"] != "stop" and time.monotonic() < deadline:
        time.sleep(0.05)
    status = client.call("status")
    assert status["mode"] == "stop" and "1.50" in status["program_refusal"]
    assert any("1.50" in a["message"] and "2.00" in a["message"] for a in status["alarms"])
    beat = plc.server.get_registers(Fx3uRegisterMap().heartbeat, 1, 1)
    time.sleep(0.3)
    assert plc.server.get_registers(Fx3uRegisterMap().heartbeat, 1, 1) == beat  # untouched
    client.call("ack_alarm", all=True)
    with pytest.raises(IpcError, match="1.50"):
        client.call("set_mode", mode="manual", voltage_v=3.0)
    plc.program_version = 200  # the right program again
    deadline = time.monotonic() + 10
    while client.call("status")["program_refusal"] and time.monotonic() < deadline:
        time.sleep(0.05)
    assert client.call("status")["program_refusal"] is None


@pytest.fixture
def real_bench(short_dir):
    """A bench marked ``simulated = false`` whose PLC is a simulated FX3U served apart."""
    sim = SimulatedBench("granular", now_s=time.monotonic).start()
    sim.start_ticking()
    cfg = config.loads(f"[bench]\nsimulated = false\n[devices.plc.link]\nport = {sim.plc_port}\n")
    svc = EngineService(cfg, socket=short_dir / "e.sock", data=short_dir / "data")
    svc.start_background()
    try:
        with IpcClient(short_dir / "e.sock", timeout_s=30) as client:
            client.call("take_control")
            client.subscribe()
            yield svc, client, sim, cfg
    finally:
        svc.stop()
        sim.stop()


def test_a_real_bench_refuses_runs_until_commissioned_or_overridden(real_bench, short_dir):
    svc, client, sim, cfg = real_bench
    state = client.call("status")["commissioning"]
    assert state["state"] == "none" and not state["allows_runs"]
    for call in (lambda: client.call("set_mode", mode="manual", voltage_v=2.0),
                 lambda: client.call("set_mode", mode="auto", rate_kg_ha=300.0),
                 lambda: client.call("procedure_start", procedure="calibrate-speed")):
        with pytest.raises(IpcError, match=r"commissioning: this bench has not been "
                                           r"commissioned .*fertibench commission"):
            call()
    with pytest.raises(IpcError, match="reason must say why"):
        client.call("commission_override", reason="  ")
    out = client.call("commission_override", reason="PLC swapped, checked by hand",
                      operator="Zhang")["commissioning"]
    assert out["state"] == "overridden" and out["allows_runs"]
    assert client.call("set_mode", mode="manual", voltage_v=2.0)["run_id"]
    client.call("set_mode", mode="stop")
    with Store(short_dir / "data" / "fertibench.sqlite") as store:
        (rec,) = store.commissioning("default", cfg.devices_hash)
        assert rec.reason == "PLC swapped, checked by hand" and rec.operator == "Zhang"
    # another device configuration is another commissioning
    other = dataclasses.replace(cfg, devices=dataclasses.replace(
        cfg.devices, plc=dataclasses.replace(cfg.devices.plc, device_id=2)))
    assert other.devices_hash != cfg.devices_hash


def test_a_real_bench_commissioned_by_hand_may_run(real_bench):
    """The technician turns the rollers (the simulator's hands) and reads a voltmeter
    (the PLC's DA, read apart over Modbus) on a bench the engine cannot simulate."""
    svc, client, sim, cfg = real_bench
    link = ModbusLink(ModbusSettings(port=sim.plc_port, name="voltmeter"))
    meter = Fx3uPlc(link, Fx3uRegisterMap(), DaScaling(), "voltmeter")

    def hands(req):
        key = req["point_key"]
        if key in ("wheel_1", "wheel_2", "shaft") and "confirm" in req["accepts"] \
                and "repeat" not in req["accepts"]:
            sim.hand_turn(key, 1.0, 0.5)
            time.sleep(0.8)
            return "confirm", {}
        if "reading" in req["accepts"]:
            assert "value" not in req["proposed"]  # no simulated voltmeter on a real bench
            return "reading", {"value": meter.read_inputs().da_applied_v}
        return None

    with link:
        run_id = client.call("procedure_start", procedure="commission", options={
            **FAST, "ramp_from_v": 1.5, "ramp_hold_s": 8.0, "da_points_v": [1.0, 2.5]}
                             )["run_id"]
        s = answer_all(client, run_id, hands=hands, timeout_s=180)["summary"]
    assert s["passed"] is True, [st for st in s["steps"] if not st["passed"]]
    assert "scale_zero" not in [st["name"] for st in s["steps"]]  # no scale configured
    assert client.call("status")["commissioning"]["state"] == "passed"
    assert client.call("set_mode", mode="manual", voltage_v=2.0)["run_id"]
    client.call("set_mode", mode="stop")


def test_commissioning_the_liquid_rig_checks_meter_and_drive(short_dir):
    cfg = config.loads('[bench]\nrig = "liquid"\n')
    svc = EngineService(cfg, time_scale="max", socket=short_dir / "e.sock",
                        data=short_dir / "data").start_background()
    try:
        with IpcClient(short_dir / "e.sock", timeout_s=30) as client:
            client.call("take_control")
            client.subscribe()
            run_id = client.call("procedure_start", procedure="commission")["run_id"]
            s = answer_all(client, run_id, timeout_s=60)["summary"]
            assert s["passed"] is True, s["failed_steps"]
            steps = {st["name"]: st["measured"] for st in s["steps"]}
            assert list(steps) == ["flowmeter", "vfd_link", "vfd_comms_loss", "vfd_run_stop"]
            assert steps["flowmeter"]["device_id"] == 1 and steps["flowmeter"]["baudrate"] > 0
            assert steps["vfd_comms_loss"]["stops"] is True
            run = steps["vfd_run_stop"]
            assert run["output_hz"] == pytest.approx(100.0) and run["stop_s"] is not None
            assert run["flow_m3_h"] >= 0.02
            status = client.call("status")
            assert status["commissioning"]["state"] == "passed"
            assert status["mode"] == "stop"
    finally:
        svc.stop()


@pytest.mark.parametrize("rig", ["granular", "liquid"])
def test_a_reconnection_checks_the_program_again_on_either_rig(short_dir, rig):
    """After a comms outage the engine re-reads the PLC's program version (granular) and
    has nothing to check on the liquid rig (bench/faults.py found it crashing there)."""
    cfg = config.loads(f'[bench]\nrig = "{rig}"\n')
    svc = EngineService(cfg, time_scale="max", socket=short_dir / "e.sock",
                        data=short_dir / "data").start_background()
    try:
        with IpcClient(short_dir / "e.sock", timeout_s=30) as client:
            client.call("take_control")
            client.call("sim_faults", outage_s=0.5)
            deadline = time.monotonic() + 20
            seen_lost = False
            while time.monotonic() < deadline:
                status = client.call("status")
                lost = any(a["code"] == "COMMS_LOST" for a in status["alarms"])
                seen_lost = seen_lost or lost
                if seen_lost and all(d["ok"] for d in status["devices"].values()):
                    break
                time.sleep(0.05)
            assert seen_lost, "the outage was not seen"
            time.sleep(0.5)
            status = client.call("status")
            assert status["running"] and status["program_refusal"] is None
            assert svc.engine.rig.program_ok
    finally:
        svc.stop()
