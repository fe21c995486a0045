"""Operator and material (issue 12, item 9): given at a procedure's start, recorded with
the run (store, log header, report), offered again at the next start; config values
are the defaults; bad values are refused naming the field."""

from __future__ import annotations

import pytest

from app.config import Config, loads
from app.engine.ipc import EngineError, IpcClient
from app.engine.recorder import read_cycle_log
from app.engine.service import EngineService
from app.engine.store import Store

QUICK = {"speeds_kmh": [3.0], "targets_g_min": [719.0], "repetitions": 1,
         "min_repetitions": 1, "catch_s": 1.0, "settle_min_s": 0.5, "settle_window_s": 0.5}


def engine(short_dir, monkeypatch, cfg: Config) -> EngineService:
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    return EngineService(cfg, time_scale="max", socket=short_dir / "e.sock",
                         data=short_dir / "data").start_background()


def run_to_end(c: IpcClient, **start) -> str:
    run_id = c.call("procedure_start", procedure="constant-speed", options=QUICK,
                    **start)["run_id"]
    while True:
        msg = c.poll(5.0)
        if msg is not None and msg.type == "event" and msg.event == "run_ended":
            return run_id


def test_operator_and_material_are_recorded_and_offered_again(short_dir, monkeypatch):
    cfg = loads('[bench]\noperator = "config person"\nmaterial = "config urea"\n')
    svc = engine(short_dir, monkeypatch, cfg)
    try:
        with IpcClient(svc.socket_path, timeout_s=30) as c:
            c.call("take_control")
            c.subscribe()
            first = c.call("status")
            assert (first["operator_default"], first["material_default"]) == \
                ("config person", "config urea")
            run_id = run_to_end(c, operator="  Li Wei ", material="urea 46 % N")
            again = c.call("status")
            assert (again["operator_default"], again["material_default"]) == \
                ("Li Wei", "urea 46 % N")
            with pytest.raises(EngineError, match="operator must be text of at most 80"):
                c.call("procedure_start", procedure="constant-speed", options=QUICK,
                       operator="x" * 81)
            with pytest.raises(EngineError, match=r"material must be text .* \(no line breaks"):
                c.call("procedure_start", procedure="constant-speed", options=QUICK,
                       material="urea\nDAP")
            assert c.call("status")["mode"] == "stop"
    finally:
        svc.stop()
    with Store(short_dir / "data" / "fertibench.sqlite") as store:
        run = store.run(run_id)
        log = run.log_path
    assert (run.operator, run.material) == ("Li Wei", "urea 46 % N")
    meta, _, _ = read_cycle_log(log)
    assert (meta["operator"], meta["material"]) == ("Li Wei", "urea 46 % N")


def test_config_rejects_an_operator_with_control_characters():
    with pytest.raises(ValueError, match="bench.operator"):
        loads('[bench]\noperator = "a\\tb"\n')
