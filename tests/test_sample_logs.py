"""The committed sample reports (sample_logs/<procedure>/report.*) match what the code
renders now from the committed cycle logs (recorded by sample_logs/regenerate.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.cli import main
from app.reports import render_from_log

ROOT = Path(__file__).resolve().parents[1] / "sample_logs"
SAMPLES = sorted(p.parent.name for p in ROOT.glob("*/cycle_log.csv"))
EXPECTED = {"calibrate-discharge", "calibrate-speed", "constant-speed", "flowmeter-accuracy"}


def test_all_four_procedures_have_samples():
    assert set(SAMPLES) == EXPECTED


@pytest.mark.parametrize("name", SAMPLES)
@pytest.mark.parametrize(("fmt", "file"), [("html", "report.html"), ("md", "report.md")])
def test_committed_report_matches_rendering(name, fmt, file):
    folder = ROOT / name
    committed = (folder / file).read_text(encoding="utf-8")
    assert render_from_log(folder / "cycle_log.csv", fmt) == committed, (
        f"{name}/{file} is stale: run `python sample_logs/regenerate.py --render-only`")


def test_report_from_log_command(capsys):
    log = ROOT / "constant-speed" / "cycle_log.csv"
    assert main(["report", "--from-log", str(log), "--format", "md"]) == 0
    out = capsys.readouterr().out
    assert out == (ROOT / "constant-speed" / "report.md").read_text(encoding="utf-8")
    assert "θ" in out or "theta" in out
