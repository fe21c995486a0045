"""``fertibench history``'s table at 80 and 160 columns, in English and Chinese: the run
id whole, no column squeezed below a readable width, headers and words translated."""

from __future__ import annotations

import pytest
from rich.cells import cell_len

from app.cli import main
from app.engine.paths import DATA_DIR_ENV
from app.engine.store import Store
from app.reports import default_store_path

IDS = ("constant-speed-20261218-071500-77aa", "flowmeter-accuracy-20261218-070102-9c2e",
       "constant-speed-20261218-065334-4435", "calibrate-speed-20261218-061210-0a1f")


@pytest.fixture
def runs(tmp_path, monkeypatch):
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path))
    with Store(default_store_path()) as s:
        s.create_run(IDS[3], "calibrate-speed", rig="granular", config_hash="c",
                     operator="Li Wei", material="urea 46 % N",
                     started_at="2026-12-18T06:12:10.000+00:00")
        s.set_result(IDS[3], {"slope": 9.8765, "intercept": -3.21, "r2": 0.99912,
                              "stop_voltage_v": 0.42}, True)
        s.end_run(IDS[3], "completed")
        s.create_run(IDS[2], "constant-speed", rig="granular", config_hash="c",
                     operator="Li Wei", material="urea 46 % N granules",
                     started_at="2026-12-18T06:53:34.120+00:00")
        s.set_result(IDS[2], {"theta_mean_pct": 97.95, "theta_min_pct": 96.1,
                              "cv_pct": 1.234}, False)
        s.end_run(IDS[2], "completed")
        s.create_run(IDS[1], "flowmeter-accuracy", rig="granular", config_hash="c",
                     operator="Zhang San", started_at="2026-12-18T07:01:02.000+00:00")
        s.end_run(IDS[1], "aborted")
        s.create_run(IDS[0], "constant-speed", rig="granular", config_hash="c",
                     operator="Li Wei", material="urea",
                     started_at="2026-12-18T07:15:00.000+00:00")


def _table(capsys, monkeypatch, columns: int, lang: str) -> tuple[list[str], list[int]]:
    monkeypatch.setenv("COLUMNS", str(columns))
    assert main(["--lang", lang, "history"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert max(cell_len(line) for line in lines) <= columns
    top = next(line for line in lines if line.startswith("┏"))
    return lines, [cell_len(seg) - 2 for seg in top[1:-1].split("┳")]


def _first_cells(lines: list[str]) -> list[str]:
    return [line.split("│")[1].strip() for line in lines if line.startswith("│")]


def test_80_columns_compact_the_id_whole_and_the_headline_below_it(runs, capsys, monkeypatch):
    lines, widths = _table(capsys, monkeypatch, 80, "en")
    # the run column takes what status and result leave: 80 - 9 - 10 - 4 borders - 6 pad
    assert widths == [51, len("completed"), len("not passed")]
    assert [line.split("┃")[1:-1] for line in lines if line.startswith("┃")] == [
        [" run".ljust(53), " " * 11, " " * 12],
        ["   headline".ljust(53), " status    ", " result     "]]
    assert _first_cells(lines) == [
        IDS[0], IDS[1], IDS[2], "theta_mean_pct=97.95 theta_min_pct=96.10", "cv_pct=1.234",
        IDS[3], "slope=9.8765 intercept=-3.210 r2=0.99912", "stop_voltage_v=0.42"]
    assert "│   theta_mean_pct=97.95" in "\n".join(lines)  # indented below its id
    rows = [[c.strip() for c in line.split("│")[1:-1]] for line in lines
            if line.startswith("│ ") and line.split("│")[1].strip() in IDS]
    assert rows == [[IDS[0], "running", "–"], [IDS[1], "aborted", "–"],
                    [IDS[2], "completed", "not passed"], [IDS[3], "completed", "passed"]]


def test_80_columns_in_chinese(runs, capsys, monkeypatch):
    lines, widths = _table(capsys, monkeypatch, 80, "zh")
    assert widths == [80 - 6 - 6 - 10, 6, 6]
    heads = [[c.strip() for c in line.split("┃")[1:-1]] for line in lines
             if line.startswith("┃")]
    assert heads == [["试验", "", ""], ["主要指标", "状态", "结果"]]
    assert "Runs in" not in lines[0]
    rows = [[c.strip() for c in line.split("│")[1:-1]] for line in lines
            if line.startswith("│ ") and line.split("│")[1].strip() in IDS]
    assert rows == [[IDS[0], "运行中", "–"], [IDS[1], "已中止", "–"],
                    [IDS[2], "已完成", "未通过"], [IDS[3], "已完成", "通过"]]


@pytest.mark.parametrize("lang, heads, kinds", [
    ("en", ["run", "procedure", "started (UTC)", "status", "operator", "material", "result",
            "headline"], ["constant-speed", "flowmeter-accuracy", "constant-speed",
                          "calibrate-speed"]),
    ("zh", ["试验", "试验程序", "开始 (UTC)", "状态", "操作员", "物料", "结果", "主要指标"],
     ["恒速试验", "流量计精度", "恒速试验", "转速标定"]),
])
def test_160_columns_every_field_none_squeezed(runs, capsys, monkeypatch, lang, heads, kinds):
    lines, widths = _table(capsys, monkeypatch, 160, lang)
    assert [c.strip() for c in next(line for line in lines if line.startswith("┃"))
            .split("┃")[1:-1]] == heads
    assert widths[0] == len(IDS[1]) and widths[2] == len("2026-12-18 06:53:34")
    assert min(widths) >= 6 and widths[-1] >= len("theta_mean_pct=97.95")
    assert widths[5] >= 10  # material: wraps at words, never below 10 cells
    rows = [[c.strip() for c in line.split("│")[1:-1]] for line in lines
            if line.startswith("│ ") and line.split("│")[1].strip() in IDS]
    assert [r[0] for r in rows] == list(IDS)
    assert [r[1] for r in rows] == kinds
    assert rows[2][2] == "2026-12-18 06:53:34" and rows[2][-1] == "theta_mean_pct=97.95"
    figures = [line.split("│")[-2].strip() for line in lines if line.startswith("│ ")]
    assert "stop_voltage_v=0.42" in figures and "theta_min_pct=96.10" in figures
