"""The protocol's declarations (app.engine.ipc_schema) against what the engine really
does: its handler's commands, its control set, its refusals of undeclared arguments, its
live telemetry on both rigs, the events it publishes, and the generated document."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from app.config import BenchSection, Config
from app.engine import ipc_doc
from app.engine import ipc_schema as schema
from app.engine.handler import EngineHandler
from app.engine.ipc import EngineError, IpcClient
from app.engine.ipc_protocol import SERVER_COMMANDS
from app.engine.service import EngineService
from devices.sim import faults as sim_faults

ROOT = Path(__file__).resolve().parents[3]


def test_every_handler_command_is_declared_and_nothing_else():
    handled = {n.removeprefix("cmd_") for n in dir(EngineHandler) if n.startswith("cmd_")}
    declared = {n for n, c in schema.COMMANDS.items() if not c.server}
    assert handled == declared
    assert {n for n, c in schema.COMMANDS.items() if c.server} == SERVER_COMMANDS


def test_the_control_set_is_the_declared_one():
    assert EngineHandler.CONTROL_COMMANDS == {
        n for n, c in schema.COMMANDS.items() if c.control}


def test_sim_faults_declares_the_simulator_fault_names():
    declared = {a.name for a in schema.COMMANDS["sim_faults"].args} - {"clear"}
    assert declared == {*sim_faults.FAULT_RANGES, *sim_faults.FLAG_FAULTS,
                        *sim_faults.TEXT_FAULTS}


def test_every_published_event_is_declared():
    pattern = re.compile(r'(?:publish\("event", |_publish\(|_publish_event\()"([a-z_]+)"')
    published = set()
    for path in (ROOT / "app").rglob("*.py"):
        published |= set(pattern.findall(path.read_text(encoding="utf-8")))
    assert "alarm" in published and "run_ended" in published  # the pattern finds them
    assert published - {"events_dropped"} <= set(schema.EVENTS), published - set(schema.EVENTS)


def test_the_document_is_generated_from_the_declarations():
    doc = (ROOT / "docs" / "engine-protocol.md").read_text(encoding="utf-8")
    assert doc == ipc_doc.spliced(doc), (
        "docs/engine-protocol.md is stale: python -m app.engine.ipc_doc --write "
        "docs/engine-protocol.md")
    for name in schema.COMMANDS:
        assert f"| `{name}` |" in doc
    with pytest.raises(ValueError, match="markers"):
        ipc_doc.spliced("no markers here")


def test_set_mode_arguments_follow_the_mode():
    c = schema.COMMANDS["set_mode"]
    assert c.allowed({"mode": "stop"}) == {"mode"}
    assert {"mode", "rate_kg_h", "duration_s", "stop_on_disconnect"} <= c.allowed(
        {"mode": "manual"})
    assert "rate_kg_h" not in c.allowed({"mode": "auto"})
    assert c.allowed({"mode": "fly"}) == {"mode"}


@pytest.fixture(params=["granular", "liquid"])
def engine(request, short_dir, monkeypatch):
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    cfg = dataclasses.replace(Config(), bench=BenchSection(rig=request.param))
    svc = EngineService(cfg, time_scale="max", socket=short_dir / "e.sock",
                        data=short_dir / "data").start_background()
    try:
        with IpcClient(svc.socket_path) as client:
            client.call("take_control")
            yield request.param, svc, client
    finally:
        svc.stop()


def test_live_telemetry_has_exactly_the_declared_keys(engine):
    rig, svc, _ = engine
    data = svc.engine.telemetry()
    want = set(schema.CoreTelemetry.__annotations__)
    if rig == "granular":
        want |= set(schema.GranularTelemetry.__annotations__) | set(schema.SIM_GRANULAR_KEYS)
    else:
        want |= set(schema.LiquidTelemetry.__annotations__)
    assert set(data) == want
    assert set(data["lateness_ms"]) == set(schema.LatenessMs.__annotations__)
    assert set(data["commissioning"]) == set(schema.CommissioningTelemetry.__annotations__)


def test_an_undeclared_argument_is_refused_naming_the_allowed_ones(engine):
    _, _, client = engine
    for name, c in schema.COMMANDS.items():
        if name == "shutdown" or c.server:
            continue
        args = {"mode": "stop"} if c.variants else {}
        with pytest.raises(EngineError) as info:
            client.call(name, **args, bogus_arg=1)
        message = str(info.value)
        assert "bogus_arg" in message and "allowed" in message, (name, message)
    with pytest.raises(EngineError, match="shutdown: unknown argument"):
        client.call("shutdown", leave_running=False)
    assert client.call("status")["running"] is True


def test_the_tui_fakes_telemetry_uses_declared_keys():
    from tests.app.tui.fakes import frozen_telemetry

    declared = {*schema.CoreTelemetry.__annotations__, *schema.GranularTelemetry.__annotations__,
                *schema.SIM_GRANULAR_KEYS}
    for frame in frozen_telemetry(frames=2):
        assert set(frame) <= declared, set(frame) - declared


def test_argument_ranges_are_declared_once_and_read_by_handler_and_cli():
    from app.commands.engine_cmds import _RATE_KG_H
    from app.engine.ipc_schema import arg_bound

    b = arg_bound("set_mode", "rate_kg_h")
    assert (b.lo, b.hi, b.unit) == (0.0, 10_000.0, "kg/h") and _RATE_KG_H is b
    assert "[0, 10000] kg/h" in ipc_doc._args_cell(schema.COMMANDS["set_mode"])
    with pytest.raises(KeyError, match="declares no range"):
        arg_bound("set_mode", "speed_source")
