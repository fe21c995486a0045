"""The records a client reads through the engine (app.engine.history): procedure_runs,
run_points and write_report over the socket, from the engine's own store."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.config import Config
from app.engine.ipc import EngineError, IpcClient
from app.engine.service import EngineService

RUN = "constant-speed-20250101-101500-ab12"
POINT = {"type": "constant_speed", "speed_kmh": 3.0, "target_g_min": 719.0,
         "weighed_g": 118.0, "expected_g": 119.8, "theta_pct": 98.5, "flow_g_min": 708.0,
         "repetition": 1, "target_g": 119.8, "rate_kg_ha": 300.0, "gate_mm": 10.0}


@pytest.fixture
def engine(short_dir, monkeypatch):
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    svc = EngineService(Config(), time_scale="max", socket=short_dir / "e.sock",
                        data=short_dir / "elsewhere").start_background()
    try:
        with IpcClient(svc.socket_path) as client:
            yield svc, client
    finally:
        svc.stop()


def test_runs_points_and_report_come_from_the_engines_store(engine, short_dir):
    svc, client = engine
    with pytest.raises(EngineError, match="no procedure run yet"):
        client.call("write_report")
    store = svc.engine.runbook.store
    store.create_run(RUN, "constant-speed", rig="granular", config_hash="0123abcd",
                     meta={"procedure": "constant-speed"})
    store.add_point(RUN, "constant-speed", "cs:v3:q719", 1, POINT)
    store.add_point(RUN, "constant-speed", "cs:v3:q719:catch", 1, {"catch": True})
    store.end_run(RUN, "aborted")
    runs = client.call("procedure_runs")["runs"]
    assert [(r["id"], r["kind"], r["status"], r["points"]) for r in runs] == [
        (RUN, "constant-speed", "aborted", 1)]  # the catch's own record is not a point
    points = client.call("run_points", run_id=RUN)["points"]
    assert [(p["point_key"], p["repetition"]) for p in points] == [
        ("cs:v3:q719", 1), ("cs:v3:q719:catch", 1)]
    assert points[0]["data"]["theta_pct"] == 98.5
    reply = client.call("write_report")  # the newest procedure run
    path = Path(reply["path"])
    assert reply["run_id"] == RUN and path == short_dir / "elsewhere" / "reports" / f"{RUN}.html"
    assert RUN in path.read_text(encoding="utf-8")


def test_bad_record_requests_name_the_argument(engine):
    _, client = engine
    for args, message in (({"limit": 0}, "limit must be a whole number within [1, 500]"),
                          ({"limit": 1.5}, "limit must be a whole number"),
                          ({"resumable": "yes"}, "resumable must be true or false")):
        with pytest.raises(EngineError, match=message.replace("[", r"\[").replace("]", r"\]")):
            client.call("procedure_runs", **args)
    with pytest.raises(EngineError, match="run_id: no run 'nope'"):
        client.call("run_points", run_id="nope")
    with pytest.raises(EngineError, match="run_id must be a run id"):
        client.call("run_points", run_id=3)
    with pytest.raises(EngineError, match="run_id: no run 'nope'"):
        client.call("write_report", run_id="nope")
    assert client.call("procedure_runs", resumable=False, limit=5) == {"runs": []}
