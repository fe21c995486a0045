"""Schedule versions: which schedule the configured controller runs, the diff, activation
in a running engine, and every run recording the version it ran with."""

from __future__ import annotations

import dataclasses
import time

import pytest

from app.config import Config, ControllerSection, loads
from app.engine.ipc import EngineError, IpcClient
from app.engine.recorder import read_cycle_log
from app.engine.schedules import save_schedule, schedule_diff
from app.engine.service import EngineService, resolve_schedule
from app.engine.store import Store
from control.hall_control import HALL_DEFAULT
from control.pid import PIDGains
from control.schedule import PAPER_TABLE2, GainSchedule, GainSegment


def _softer() -> GainSchedule:
    return GainSchedule([dataclasses.replace(s, gains=PIDGains(0.3, 0.0, 0.0))
                         for s in HALL_DEFAULT.segments])


def test_resolve_schedule_names_its_source(tmp_path):
    with Store(tmp_path / "s.sqlite") as store:
        schedule, meta = resolve_schedule(Config(), store)
        assert schedule is HALL_DEFAULT and meta["schedule_source"] == "built-in HALL_DEFAULT"
        version = save_schedule(store, _softer(), {}, activate=True)
        schedule, meta = resolve_schedule(Config(), store)
        assert schedule == _softer() and meta["schedule_version"] == version
        cfg = loads('[controller]\nkind = "segmented"\nschedule_preset = "paper-table2"\n')
        schedule, meta = resolve_schedule(cfg, store)
        assert schedule is PAPER_TABLE2 and meta["schedule_source"] == "preset paper-table2"
        cfg = dataclasses.replace(Config(), controller=ControllerSection(kind="pid"))
        assert resolve_schedule(cfg, store)[1]["gains"] == {"kp": 0.05, "ki_per_s": 0.1,
                                                            "kd_s": 0.0}
        with pytest.raises(ValueError, match="correction gain"):
            save_schedule(store, PAPER_TABLE2, {})


def test_diff_lists_each_changed_field():
    rows = schedule_diff(HALL_DEFAULT, _softer())
    assert {r["field"] for r in rows} <= {"kp", "ki_per_s", "kd_s"}
    top = [r for r in rows if r["segment"] == "4-5 V" and r["field"] == "kp"]
    assert top == [{"segment": "4-5 V", "field": "kp", "old": 0.4667, "new": 0.3}]
    assert schedule_diff(HALL_DEFAULT, HALL_DEFAULT) == []
    odd = GainSchedule([GainSegment(1.5, 5.0, PIDGains(0.5), 19.0, 1.0)])
    assert schedule_diff(HALL_DEFAULT, odd)[0]["old"] is None  # a segment that is new


def test_activation_switches_the_running_engine_and_runs_record_it(tmp_path):
    svc = EngineService(Config(), time_scale="max", socket=tmp_path / "e.sock",
                        data=tmp_path / "data").start_background()
    try:
        version = save_schedule(svc.store, _softer(), {"method": "test"})
        with IpcClient(svc.socket_path) as c:
            listing = c.call("schedule_versions")
            assert listing["live"] is None and listing["versions"][0]["version"] == version
            assert listing["versions"][0]["diff"]  # against HALL_DEFAULT, which runs
            with pytest.raises(EngineError, match="control"):
                c.call("schedule_activate", version=version)
            c.call("take_control")
            with pytest.raises(EngineError, match="version: no calibration with version 99"):
                c.call("schedule_activate", version=99)
            reply = c.call("schedule_activate", version=version)
            assert reply["controller_running"]["schedule_version"] == version
            assert svc.engine.rig.controller.schedule == _softer()
            run_id = c.call("set_mode", mode="manual", speed_rpm=19.0)["run_id"]
            deadline = time.monotonic() + 30
            while c.call("status")["t_s"] < 3.0:
                assert time.monotonic() < deadline
                time.sleep(0.01)
            c.call("set_mode", mode="stop")
    finally:
        svc.stop()
    meta, _, _ = read_cycle_log(tmp_path / "data" / "runs" / f"{run_id}.csv")
    assert meta["controller"]["schedule_version"] == version
    assert meta["controller"]["schedule"] == _softer().to_dict()


def test_switching_the_controller_kind_brings_its_own_schedule(tmp_path):
    cfg = dataclasses.replace(Config(), controller=ControllerSection(kind="pid"))
    svc = EngineService(cfg, time_scale="max", socket=tmp_path / "e.sock",
                        data=tmp_path / "data").start_background()
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            assert not svc.engine.rig.predictive
            c.call("set_params", controller={"kind": "predictive"})
            assert svc.engine.rig.predictive
            assert svc.engine.rig.controller.schedule is HALL_DEFAULT
            params = c.call("get_params")
            assert params["controller_running"]["schedule_source"] == "built-in HALL_DEFAULT"
            with pytest.raises(EngineError, match="schedule_file: must name a schedule"):
                c.call("set_params", controller={"kind": "segmented"})
    finally:
        svc.stop()
