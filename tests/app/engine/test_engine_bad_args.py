"""Bad command arguments over the engine socket are refused by name (issue 11): a
one-line error naming the argument and its range, nothing applied, the engine and the
simulator's ticker still running."""

from __future__ import annotations

import threading
import time

import pytest

from app.config import Config
from app.engine.ipc import EngineError, IpcClient
from app.engine.service import EngineService


@pytest.fixture
def engine(short_dir, monkeypatch):
    """An engine in real time (the simulator then runs its own ticker thread)."""
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    svc = EngineService(Config(), time_scale=None, socket=short_dir / "e.sock",
                        data=short_dir / "data").start_background()
    try:
        with IpcClient(svc.socket_path) as client:
            client.call("take_control")
            yield client
    finally:
        svc.stop()


def refused(client: IpcClient, cmd: str, **args) -> str:
    with pytest.raises(EngineError) as info:
        client.call(cmd, **args)
    message = str(info.value)
    assert "\n" not in message and "internal error" not in message, message
    return message


def test_constant_voltage_above_the_calibration_is_unreachable_not_a_crash(engine):
    check = engine.call("check_target", kind="voltage_v", value=7.0)
    assert check == {"reachable": False, "target_speed_rpm": None, "target_voltage_v": None,
                     "target_flow_g_min": None,
                     "reason": "voltage_v must be within [0, 5] V (calibration.max_voltage_v), "
                               "got 7 V",
                     "reason_msg": {"t": "voltage_v must be within [0, {vmax:g}] V "
                                         "(calibration.max_voltage_v), got {value:g} V",
                                    "a": {"vmax": 5.0, "value": 7.0}}}  # its code: each client's language
    assert engine.call("check_target", kind="voltage_v", value=3.0)["reachable"] is True


def test_resume_of_an_unknown_run_is_named(engine):
    assert refused(engine, "procedure_start", resume_run_id="no-such-run") == \
        "resume_run_id: unknown run id 'no-such-run' (not in this bench's store)"
    assert engine.call("status")["mode"] == "stop"


def test_out_of_range_targets_name_the_argument_and_range(engine):
    assert refused(engine, "set_mode", mode="manual", rate_kg_h=-1) == \
        "rate_kg_h must be a finite number within [0, 10000], got -1"
    # 1e308 kg/h overflowed the rate formula and named an internal field.
    assert refused(engine, "set_mode", mode="manual", rate_kg_h=1e308) == \
        "rate_kg_h must be a finite number within [0, 10000], got 1e+308"
    assert refused(engine, "set_mode", mode="manual", speed_rpm=1e9).startswith(
        "speed_rpm must be a finite number within [0, 1000]")
    assert refused(engine, "sim_set", ground_speed_kmh=31) == \
        "ground_speed_kmh must be a finite number within [0, 30], got 31"


@pytest.mark.parametrize(("faults", "message"), [
    ({"wheel_1_slip": "abc"}, "wheel_1_slip must be in [0, 1], got 'abc'"),
    ({"wheel_1_slip": -1}, "wheel_1_slip must be in [0, 1], got -1"),
    ({"wheel_1_slip": 1e308}, "wheel_1_slip must be in [0, 1], got 1e+308"),
    ({"outage_s": "abc"}, "outage_s must be in [0, 3600] s, got 'abc'"),
    ({"outage_s": -1}, "outage_s must be in [0, 3600] s, got -1"),
    ({"delay_s": 1e308}, "delay_s must be in [0, 10] s, got 1e+308"),
    ({"drop_probability": True}, "drop_probability must be in [0, 1], got True"),
    ({"shaft_stuck": "abc"}, "shaft_stuck must be true or false, got 'abc'"),
    ({"hopper_empty": 1}, "hopper_empty must be true or false, got 1"),
    ({"scale_error_reply": 5}, "scale_error_reply must be a scale error code such as 'ES', "
                               "or null, got 5"),
    ({"scale_error_reply": "XX"}, "error_reply must be one of"),
    ({"wheel_1_slip": 0.5, "bogus": 1}, "sim_faults: unknown argument(s) ['bogus']; "
                                         "allowed: ['clear', 'corrupt_probability'"),
    ({"clear": True, "hopper_empty": True}, "sim_faults: clear must be true and given alone"),
])
def test_every_fault_argument_is_checked_and_nothing_is_applied(engine, faults, message):
    before = engine.call("status")["t_s"]
    assert refused(engine, "sim_faults", **faults).startswith(message)
    # nothing applied (not even the valid wheel_1_slip), and the simulator still ticks
    now = engine.call("sim_faults", drop_probability=0.0)["faults"]
    assert now["sensors"]["wheel_1_slip"] == 1.0 and not now["modbus_outage"]
    ticker = [t for t in threading.enumerate() if t.name == "sim-bench-ticker"]
    assert ticker and ticker[0].is_alive()
    deadline = time.monotonic() + 5.0
    while engine.call("status")["t_s"] <= before + 0.2:
        assert time.monotonic() < deadline, "the engine clock stopped"
        time.sleep(0.05)

