"""``fertibench report`` and ``fertibench history``."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from app.engine.paths import DATA_DIR_ENV
from app.engine.store import Store
from app.reports import default_store_path
from tests.app.reports.conftest import fixed_clock, make_sample


@pytest.fixture
def bench_db(tmp_path, monkeypatch):
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path / "data"))
    path = default_store_path()
    assert path == tmp_path / "data" / "fertibench.sqlite"
    with Store(path, utc_now=fixed_clock()) as store:
        sample = make_sample(store, tmp_path, "flowmeter-accuracy", "F-1")
        store.create_run("M-1", "manual", rig="granular", config_hash="c",
                         material="[bold]x[/bold]")
    return sample


def test_report_to_stdout_and_file(bench_db, capsys, tmp_path):
    assert main(["report", "F-1", "--format", "md"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("# Flowmeter accuracy test") and "| 27 |" in out
    target = tmp_path / "F-1.html"
    assert main(["report", "F-1", "--out", str(target)]) == 0
    html = target.read_text(encoding="utf-8")
    assert "<svg" in html and "n:27 #1: flow during the catch" in html  # log found via the run
    assert main(["report", "--from-log", str(bench_db.log_path), "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)["procedure"] == "flowmeter-accuracy"
    assert main(["report", "F-1", "--from-log", str(bench_db.log_path), "--format", "csv"]) == 0


@pytest.mark.parametrize("argv, message", [
    (["report", "NOPE"], "RUN_ID 'NOPE': no such run"),
    (["report", "F-1", "--format", "pdf"], "--format must be one of html, md, csv, json"),
    (["report"], "RUN_ID is required"),
    (["report", "--from-log", "/nonexistent.csv"], "--from-log: no such file"),
    (["report", "M-1"], "reports exist for"),
    (["history", "--limit", "0"], "--limit must be a whole number within [1, 100000]"),
    (["history", "--limit", "many"], "--limit must be a whole number"),
])
def test_errors_are_one_line_with_exit_2(bench_db, capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_from_log_must_match_the_run_id(bench_db, capsys):
    assert main(["report", "X-9", "--from-log", str(bench_db.log_path)]) == 2
    assert "is the log of run 'F-1', not 'X-9'" in capsys.readouterr().err


def test_report_without_database(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path / "empty"))
    assert main(["report", "F-1"]) == 2
    assert "no bench database" in capsys.readouterr().err
    assert not default_store_path().exists()  # a report never creates the database
    assert main(["history"]) == 0
    assert "no runs yet" in capsys.readouterr().out


def test_history_table_and_json(bench_db, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")  # rich wraps cells to the terminal width
    assert main(["history", "--json", "--limit", "5"]) == 0
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert [r["id"] for r in runs] == ["M-1", "F-1"]
    assert runs[1]["passed"] is True and runs[0]["passed"] is None
    assert set(runs[1]["headline"]) == {"error_max_pct", "error_mean_pct"}
    assert main(["history"]) == 0
    out = capsys.readouterr().out
    assert "F-1" in out and "passed" in out and "[bold]x[/bold]" in out


def test_history_never_cuts_a_run_id_at_80_columns(tmp_path, monkeypatch, capsys):
    """The id is what `report` takes: at 80 columns the other columns wrap, not the id."""
    from app.engine.store import Store

    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path))
    monkeypatch.setenv("COLUMNS", "80")
    run_id = "constant-speed-20261217-140054-13a8"
    with Store(default_store_path()) as store:
        store.create_run(run_id, "constant-speed", rig="granular", config_hash="c",
                         operator="a" * 30, material="fertiliser 46 % N urea granules")
    assert main(["history"]) == 0
    assert run_id in capsys.readouterr().out
