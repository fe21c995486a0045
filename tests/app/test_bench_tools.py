"""init writes a template that loads to the default; probe reports every sim device ok."""

import json
import tomllib

import pytest

from app.cli import main
from app.config import Config, loads
from app.template import template


def test_template_loads_to_exactly_the_embedded_default():
    text = template()
    assert loads(text).as_dict() == Config().as_dict()
    assert "# Weigh scale" in text and "[devices.plc.registers]" in text
    tomllib.loads(text)


def test_init_writes_and_refuses_to_overwrite(tmp_path, capsys):
    path = tmp_path / "bench.toml"
    assert main(["init", str(path)]) == 0
    assert loads(path.read_text()).hash == Config().hash
    assert main(["init", str(path)]) == 2
    assert "exists; use --force" in capsys.readouterr().err
    assert main(["init", str(path), "--force"]) == 0


def test_probe_json_reports_every_simulated_device_through_its_protocol(capsys):
    assert main(["probe", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["simulated"] and out["rig"] == "granular"
    assert [(d["name"], d["transport"], d["ok"]) for d in out["devices"]] == [
        ("plc", "modbus-tcp", True), ("scale", "serial", True)]
    for d in out["devices"]:
        assert set(d) == {"name", "kind", "transport", "ok", "reading", "latency_ms", "error"}


def test_probe_text_is_nothing_cut_at_80_columns(tmp_path, capsys, monkeypatch):
    """Issue 12, item 8: every reading and the whole error, on lines of <= 80 columns."""
    monkeypatch.setenv("COLUMNS", "80")
    cfg = tmp_path / "real.toml"
    cfg.write_text('[bench]\nsimulated = false\n[devices.plc.link]\nport = 1\n'
                   'timeout_s = 0.05\nretries = 0\n')
    assert main(["probe"]) == 0
    text = capsys.readouterr().out
    for name in ("shaft_pulses = ", "wheel_pulses_1 = ", "watchdog_tripped = ", "mass_g = "):
        assert name in text
    assert main(["probe", "--config", str(cfg)]) == 1
    text = capsys.readouterr().out
    assert "plc: " in text and "FAIL" in text and "error: plc" in text
    assert max(len(line) for line in text.splitlines()) <= 80


def test_probe_liquid_rig(tmp_path, capsys):
    cfg = tmp_path / "liquid.toml"
    cfg.write_text('[bench]\nrig = "liquid"\n')
    assert main(["probe", "--config", str(cfg), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [(d["name"], d["transport"], d["ok"]) for d in out["devices"]] == [
        ("flowmeter", "modbus-rtu", True), ("vfd", "modbus-rtu", True)]


def test_probe_real_device_unreachable_reports_not_ok(tmp_path, capsys):
    cfg = tmp_path / "real.toml"
    cfg.write_text('[bench]\nsimulated = false\n[devices.plc.link]\nport = 1\n'
                   'timeout_s = 0.05\nretries = 0\n')
    assert main(["probe", "--config", str(cfg), "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    plc = out["devices"][0]
    assert plc["ok"] is False and "plc" in plc["error"]


def test_bad_config_is_a_one_line_error(tmp_path, capsys):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[machine]\ngate_mm = -3\n")
    assert main(["probe", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err.strip()
    assert "machine.gate_mm: must be within [1, 100] mm, got -3" in err and "\n" not in err


@pytest.mark.parametrize("port", ["0", "70000"])
def test_sim_plc_rejects_bad_port(port, capsys):
    assert main(["sim-plc", "--port", port]) == 2
