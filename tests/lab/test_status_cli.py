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


def _steady_status(client: IpcClient, capsys, config: Path, keys: tuple[str, ...]
                   ) -> tuple[dict, list[str]]:
    """``status``'s lines and the engine's lab state, read just before and after them
    with the same ``keys`` (the shipper syncs every 0.2 s: a pair that differs is read
    again)."""
    for _attempt in range(20):
        before = _lab(client)
        lines = _status_lines(capsys, "--config", str(config))
        after = _lab(client)
        if all(before[k] == after[k] for k in keys):
            return after, lines
    raise AssertionError(f"the lab's {keys} kept changing: {before} / {after}")


def test_status_shows_synced_then_unreachable_with_the_backlog(server, root, monkeypatch,
                                                               capsys):
    bench = make_bench(root, "labbench", server.create_database("lab1"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(bench.data))
    where = f"{server.root}:5432/lab1"  # host:port/db (the socket's port from the query)
    cfg = config_mod.load(str(bench.config))
    svc = EngineService(cfg, time_scale="max", socket=root / "e.sock",
                        data=bench.data).start_background()
    try:
        with IpcClient(svc.socket_path) as client:
            wait_for(lambda: _lab(client)["state"] == "synced", 30.0, "the first sync")
            lab, lines = _steady_status(client, capsys, bench.config,
                                        ("state", "backlog", "last_sync_at"))
            assert lab["lab"] == where and lab["state"] == "synced" and lab["last_sync_at"]
            assert f"  lab {where}: synced, backlog 0, last sync {lab['last_sync_at']}" \
                in lines, lines

            server.stop()
            client.call("take_control")  # a run while the lab is down: its records wait
            client.call("set_mode", mode="manual", rate_kg_h=100.0)
            client.call("set_mode", mode="stop")
            wait_for(lambda: _lab(client)["state"] == "unreachable"
                     and _lab(client)["backlog"] > 0, 30.0, "the shipper to find it down")
            after, lines = _steady_status(client, capsys, bench.config, (
                "state", "backlog", "failing_since", "last_sync_at", "last_error"))
            assert after["state"] == "unreachable" and after["last_sync_at"] == \
                lab["last_sync_at"]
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


def test_the_lab_lines_in_chinese_and_english(capsys):
    """Each state has its own sentence in both languages; the last error is the engine's
    text with its code, rendered in the reader's language."""
    from app.commands.lab import print_lab_line as _print_lab
    from app.i18n import language, render
    from control.text import Msg

    error = Msg("{where} is unreachable: {error}", where="labhost/fertibench",
                error="connection refused")
    down = {"configured": True, "state": "unreachable", "lab": "labhost/fertibench",
            "backlog": 37, "rejected": 2, "last_sync_at": "2026-12-18T06:41:49.108+00:00",
            "failing_since": "2026-12-18T06:45:00.000+00:00", "last_error": str(error),
            "last_error_msg": error.payload()}
    synced = {**down, "state": "synced", "backlog": 0, "rejected": 0, "last_sync_at": None,
              "failing_since": None, "last_error": None, "last_error_msg": None}
    capsys.readouterr()
    with language("zh"):
        _print_lab(down)
        _print_lab(synced)
        _print_lab({"configured": False})
        zh_error = render(error)
    assert capsys.readouterr().out.splitlines() == [
        "  实验室库 labhost/fertibench：自 2026-12-18T06:45:00.000+00:00 起无法连接，积压 37 条，"
        f"上次同步 2026-12-18T06:41:49.108+00:00 -- {zh_error}",
        "  实验室库：2 条记录被实验室库拒收（修复实验室库后运行 fertibench lab sync --retry-rejected）",
        "  实验室库 labhost/fertibench：已同步，积压 0 条，上次同步 无"]
    _print_lab(down)
    _print_lab({**synced, "source": "store"})
    assert capsys.readouterr().out.splitlines() == [
        "  lab labhost/fertibench: unreachable since 2026-12-18T06:45:00.000+00:00, backlog 37, "
        "last sync 2026-12-18T06:41:49.108+00:00 -- labhost/fertibench is unreachable: "
        "connection refused",
        "  lab: 2 record(s) refused by the lab (fix it, then fertibench lab sync "
        "--retry-rejected)",
        "  lab labhost/fertibench: synced, backlog 0, last sync never (recorded by the store)"]
