"""``fertibench status`` says the lab's state (issue 17): an engine with a lab on a real
PostgreSQL server (tests/lab/pg_local.py) shows ``synced``; with the server stopped,
``unreachable`` with the backlog that grows while it is down; with no engine, what the
store recorded."""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import pytest

from app import config as config_mod
from app.cli import main
from app.engine.ipc import IpcClient
from app.engine.service import EngineService
from app.i18n import field
from tests.lab.conftest import make_bench
from tests.lab.pg_local import LocalPostgres, wait_for


@pytest.fixture
def server():
    """A server of this test's own (it is stopped in the middle)."""
    pg = LocalPostgres().start()
    yield pg
    pg.destroy()


@pytest.fixture
def root(monkeypatch):
    path = Path(tempfile.mkdtemp(prefix="fbl-", dir="/tmp"))  # short: Unix sockets
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(path / "run"))
    yield path
    shutil.rmtree(path, ignore_errors=True)


def _lab(client: IpcClient) -> dict:
    return client.call("status")["lab"]


def _status_lines(capsys, *args: str) -> list[str]:
    capsys.readouterr()
    assert main(["--lang", "en", "status", *args]) == 0
    return capsys.readouterr().out.splitlines()


def test_status_shows_synced_then_unreachable_with_the_backlog(server, root, monkeypatch,
                                                               capsys):
    bench = make_bench(root, "labbench", server.create_database("lab1"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(bench.data))
    where = f"{server.root}/lab1"  # host/db (the port is in the query: not shown)
    cfg = config_mod.load(str(bench.config))
    svc = EngineService(cfg, time_scale="max", socket=root / "e.sock",
                        data=bench.data).start_background()
    try:
        with IpcClient(svc.socket_path) as client:
            wait_for(lambda: _lab(client)["state"] == "synced", 30.0, "the first sync")
            lab = _lab(client)
            assert lab["lab"] == where and lab["backlog"] == 0 and lab["last_sync_at"]
            lines = _status_lines(capsys, "--config", str(bench.config))
            assert f"  lab {where}: synced, backlog 0, last sync {lab['last_sync_at']}" \
                in lines, lines

            server.stop()
            client.call("take_control")  # a run while the lab is down: its records wait
            client.call("set_mode", mode="manual", rate_kg_h=100.0)
            client.call("set_mode", mode="stop")
            wait_for(lambda: _lab(client)["state"] == "unreachable"
                     and _lab(client)["backlog"] > 0, 30.0, "the shipper to find it down")
            before = _lab(client)
            lines = _status_lines(capsys, "--config", str(bench.config))
            after = _lab(client)
            assert (before["backlog"], before["failing_since"]) == \
                (after["backlog"], after["failing_since"])
            expected = (f"  lab {where}: unreachable since {after['failing_since']}, "
                        f"backlog {after['backlog']}, last sync {lab['last_sync_at']} -- "
                        f"{field(after, 'last_error')}")
            assert expected in lines, (expected, lines)
            assert "is unreachable" in expected
            backlog = after["backlog"]
    finally:
        svc.stop()
    # no engine: the store's record (the engine's last records queued at its stop)
    lines = _status_lines(capsys, "--config", str(bench.config))
    assert lines[0].startswith("no engine running for bench 'labbench'"), lines
    assert lines[1].startswith(f"  lab {where}: failing since "), lines
    assert "(recorded by the store) -- " in lines[1] and "is unreachable" in lines[1]
    out = json.loads("\n".join(_status_lines(capsys, "--config", str(bench.config),
                                             "--json")))
    assert out["running"] is False and out["lab"]["source"] == "store"
    assert out["lab"]["backlog"] >= backlog and out["lab"]["failing_since"]
    assert f"backlog {out['lab']['backlog']}, last sync {lab['last_sync_at']}" in lines[1]


def test_status_without_a_lab_says_nothing_of_one(root, monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(root / "data"))
    config = tmp_path / "bench.toml"
    config.write_text('[bench]\nname = "nolab"\n', encoding="utf-8")
    cfg = config_mod.load(str(config))
    svc = EngineService(cfg, time_scale="max", socket=root / "e.sock",
                        data=root / "data").start_background()
    try:
        lines = _status_lines(capsys, "--config", str(config))
        assert lines[0].startswith("engine pid "), lines
        assert not any(line.startswith("  lab") for line in lines), lines
    finally:
        svc.stop()
    lines = _status_lines(capsys, "--config", str(config))
    assert len(lines) == 1 and lines[0].startswith("no engine running"), lines
    out = json.loads("\n".join(_status_lines(capsys, "--config", str(config), "--json")))
    assert out["lab"] == {"configured": False}
