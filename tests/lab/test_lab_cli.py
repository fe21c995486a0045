"""The lab's read side on the command line: ``history --lab``, ``report RUN --lab``,
``lab export``, and their one-line refusals (no lab configured, lab unreachable, bad
input), against a real PostgreSQL."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from app.engine.store import Store
from tests.lab.conftest import make_bench


@pytest.fixture(autouse=True)
def _dirs(tmp_path, monkeypatch):
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(tmp_path / "no-bench"))
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(tmp_path / "run"))


def _cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(["--lang", "en", *argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_history_lab_json_has_both_benches_runs_with_their_points(two, capsys):
    cfg = str(two.benches["bench-a"].config)
    code, out, err = _cli(capsys, "history", "--lab", "--config", cfg, "--json")
    assert (code, err) == (0, "")
    runs = json.loads(out)["runs"]
    assert [(r["bench"], r["id"], len(r["points"])) for r in runs] == [
        ("bench-a", "S-2", 8), ("bench-b", "B-free", 3), ("bench-a", "A-free", 3),
        ("bench-b", "S-1", 6), ("bench-a", "S-1", 8)]
    with Store(two.benches["bench-b"].store) as store:
        s1 = next(r for r in runs if (r["bench"], r["id"]) == ("bench-b", "S-1"))
        assert [p["id"] for p in s1["points"]] == [p.id for p in store.points("S-1")]
        assert [p["data"] for p in s1["points"]] == [p.data for p in store.points("S-1")]
        assert s1["started_at"] == store.run("S-1").started_at
    code, out, err = _cli(capsys, "history", "--lab", "--config", cfg, "--json",
                          "--bench", "bench-b", "--limit", "1")
    assert [(r["bench"], r["id"]) for r in json.loads(out)["runs"]] == [("bench-b", "B-free")]


def test_history_lab_table_has_a_bench_column(two, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "160")
    code, out, err = _cli(capsys, "history", "--lab", "--config",
                          str(two.benches["bench-b"].config))
    assert (code, err) == (0, "")
    assert "Runs in the lab " in out
    cells = [[c.strip() for c in line.split("│")[1:3]] for line in out.splitlines()
             if line.startswith("│ bench-")]
    assert cells == [["bench-a", "S-2"], ["bench-b", "B-free"], ["bench-a", "A-free"],
                     ["bench-b", "S-1"], ["bench-a", "S-1"]]
    assert "theta_mean_pct=97.95" in out


@pytest.mark.parametrize("fmt", ["html", "json", "md", "csv"])
def test_report_lab_renders_the_same_report_as_on_the_bench(two, capsys, monkeypatch, fmt):
    bench = two.benches["bench-a"]
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(bench.data))
    code, local, err = _cli(capsys, "report", "S-1", "--format", fmt)
    assert (code, err) == (0, "")
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(bench.data.parent / "elsewhere"))
    code, remote, err = _cli(capsys, "report", "S-1", "--lab", "--bench", "bench-a",
                             "--config", str(two.benches["bench-b"].config), "--format", fmt)
    assert (code, err) == (0, "")
    assert remote == local
    assert len(remote) > 1000


def test_report_lab_refuses_a_run_of_two_benches_without_bench(two, capsys):
    cfg = str(two.benches["bench-a"].config)
    code, out, err = _cli(capsys, "report", "S-1", "--lab", "--config", cfg)
    assert (code, out) == (2, "")
    assert err.count("\n") == 1
    assert err.startswith("fertibench report: error: RUN_ID 'S-1' is a run of several benches")
    assert "say which with --bench (its name or bench id)" in err
    code, out, err = _cli(capsys, "report", "nope", "--lab", "--config", cfg)
    assert code == 2 and "no such run in the lab" in err and "history --lab" in err
    code, out, err = _cli(capsys, "report", "S-1", "--lab", "--config", cfg, "--bench", "c")
    assert code == 2 and "its benches: bench-a, bench-b" in err


def test_lab_export_writes_the_csvs_and_refuses_a_non_empty_dir(two, capsys, tmp_path):
    cfg = str(two.benches["bench-a"].config)
    out_dir = tmp_path / "export"
    code, out, err = _cli(capsys, "lab", "export", "--out", str(out_dir), "--config", cfg)
    assert (code, err) == (0, "")
    assert out.splitlines()[0] == f"wrote 7 CSV file(s) into {out_dir}:"
    assert "  procedure_points.csv   28 row(s)" in out.splitlines()
    code, out, err = _cli(capsys, "lab", "export", "--out", str(out_dir), "--config", cfg)
    assert (code, out) == (2, "")
    assert "is not empty" in err and "--force" in err and err.count("\n") == 1
    code, out, err = _cli(capsys, "lab", "export", "--out", str(out_dir), "--config", cfg,
                          "--force", "--json", "--bench", "bench-b", "--since", "2026-12-01")
    assert code == 0
    assert json.loads(out) == {"out": str(out_dir), "tables": {
        "benches": 1, "runs": 2, "calibrations": 0, "procedure_points": 9,
        "procedure_results": 1, "alarms": 2, "commissioning": 0}}
    header = (out_dir / "runs.csv").read_text(encoding="utf-8").splitlines()[0]
    assert header.startswith("bench_id,bench_name,id,kind,rig,started_at,")


@pytest.mark.parametrize(("argv", "message"), [
    (["lab", "export", "--out", "X", "--since", "last week"],
     "--since must be an ISO 8601 date or time (UTC)"),
    (["history", "--lab", "--bench", "b" * 200], "--bench must be a bench name or id of 1 to 128"),
    (["history", "--lab", "--limit", "0"], "--limit must be a whole number within [1, 100000]"),
    (["history", "--bench", "bench-a"], "--bench is only used with --lab"),
    (["report", "S-1", "--config", "x.toml"], "--config is only used with --lab"),
    (["report", "--lab"], "RUN_ID is required with --lab"),
])
def test_bad_input_is_one_line_naming_the_option(two, capsys, tmp_path, argv, message):
    argv = [a.replace("X", str(tmp_path / "x")) for a in argv]
    code, out, err = _cli(capsys, *argv, "--config", str(two.benches["bench-a"].config)) \
        if "--config" not in argv else _cli(capsys, *argv)
    assert code == 2 and out == ""
    assert message in err and err.count("\n") == 1


def test_no_lab_configured_names_the_setting(capsys, tmp_path):
    cfg = tmp_path / "plain.toml"
    cfg.write_text('[bench]\nname = "solo"\n', encoding="utf-8")
    for argv in (["history", "--lab"], ["report", "R", "--lab"],
                 ["lab", "export", "--out", str(tmp_path / "o")]):
        code, out, err = _cli(capsys, *argv, "--config", str(cfg))
        assert (code, out) == (2, "")
        assert err == (f"fertibench {argv[0]}: error: no lab database configured: set [lab] "
                       "database_url in the bench config and give it with --config FILE\n")


def test_an_unreachable_lab_is_one_line(capsys, tmp_path):
    bench = make_bench(tmp_path, "far", "postgresql://postgres@127.0.0.1:1/lab",
                       "connect_timeout_s = 1.0\n")
    for argv in (["history", "--lab"], ["report", "R", "--lab"],
                 ["lab", "export", "--out", str(tmp_path / "o")]):
        code, out, err = _cli(capsys, *argv, "--config", str(bench.config))
        assert (code, out) == (2, "")
        assert err.startswith(f"fertibench {argv[0]}: error: 127.0.0.1:1/lab is unreachable: ")
        assert err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_a_stopped_lab_server_is_one_line(two, pg_server, capsys):
    cfg = str(two.benches["bench-a"].config)
    pg_server.stop()
    try:
        code, out, err = _cli(capsys, "history", "--lab", "--config", cfg)
    finally:
        pg_server.start()
    assert (code, out) == (2, "")
    assert "is unreachable: " in err and err.count("\n") == 1
    code, out, err = _cli(capsys, "history", "--lab", "--config", cfg, "--json")
    assert code == 0 and len(json.loads(out)["runs"]) == 5  # the data survived the restart


@pytest.mark.parametrize("lang, title, heads", [
    ("en", "Runs in the lab ", ["run", "bench", "status", "result"]),
    ("zh", "中的试验", ["试验", "试验台", "状态", "结果"]),
])
def test_history_lab_table_at_80_columns(two, capsys, monkeypatch, lang, title, heads):
    """80 columns: the compact layout, its headers those of the local table."""
    from rich.cells import cell_len

    monkeypatch.setenv("COLUMNS", "80")
    code = main(["--lang", lang, "history", "--lab", "--config",
                 str(two.benches["bench-b"].config)])
    out = capsys.readouterr().out
    assert code == 0 and title in out
    lines = out.splitlines()
    assert max(cell_len(line) for line in lines) <= 80
    assert [c.strip() for c in [line for line in lines if line.startswith("┃")][0]
            .split("┃")[1:-1]] == [heads[0], "", "", ""]
    assert [c.strip() for c in [line for line in lines if line.startswith("┃")][1]
            .split("┃")[1:-1]][1:] == heads[1:]
    cells = [[c.strip() for c in line.split("│")[1:3]] for line in lines
             if line.startswith("│ ") and " bench-" in line]
    assert cells == [["S-2", "bench-a"], ["B-free", "bench-b"], ["A-free", "bench-a"],
                     ["S-1", "bench-b"], ["S-1", "bench-a"]]


def test_report_lab_names_the_bench_its_run_came_from(lab_url, tmp_path, capsys, monkeypatch):
    """A run whose meta names no bench (recorded before it did): the lab's report shows
    the lab's name of its bench, in every format; the bench's own report cannot know."""
    from tests.app.reports.conftest import make_sample
    from tests.lab.two_benches import ship

    bench = make_bench(tmp_path, "bench-old", lab_url)
    with Store(bench.store) as store:
        make_sample(store, bench.data, "flowmeter-accuracy", "F-1", bench=None)
    ship(bench)
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(bench.data))
    code, local, err = _cli(capsys, "report", "F-1", "--format", "md")
    assert (code, err) == (0, "") and "| Bench | not recorded |" in local.splitlines()
    expected = {"md": "| Bench | bench-old |", "csv": "# Bench: bench-old",
                "html": "<tr><th>Bench</th><td class=\"text\">bench-old</td></tr>",
                "json": '    "Bench": "bench-old",'}
    for fmt, line in expected.items():
        code, out, err = _cli(capsys, "report", "F-1", "--lab", "--config", str(bench.config),
                              "--format", fmt)
        assert (code, err) == (0, "") and line in out.splitlines(), fmt
    code = main(["--lang", "zh", "report", "F-1", "--lab", "--config", str(bench.config),
                 "--format", "md"])
    assert code == 0 and "| 试验台 | bench-old |" in capsys.readouterr().out.splitlines()
