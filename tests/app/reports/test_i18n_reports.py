"""Reports in 中文 and English: the same stored run rendered in either language, the
report naming the language it was rendered in, ``fertibench report RUN --lang zh``.

The runs are the deterministic sample runs of ``conftest.py`` (seeded fake bench, fixed
clock). English is today's English (the committed samples, test_samples.py); Chinese
headings are asserted as exact strings, and no Latin word is left in a Chinese report's
visible text but units, symbols, formula/table references and machine names.
"""

from __future__ import annotations

import html as html_lib
import json
import re
from pathlib import Path

import pytest

from app.cli import main
from app.engine import history
from app.engine.paths import DATA_DIR_ENV
from app.engine.recorder import read_cycle_log
from app.engine.store import Store
from app.i18n import language
from app.reports import default_store_path, render
from tests.app.reports.conftest import MATERIAL, OPERATOR, SAMPLES, fixed_clock, make_sample

ROOT = Path(__file__).resolve().parents[3]

#: The θ table of a constant-speed run (its runs) and its statistics, in Chinese.
ZH_RUNS_HEAD = ("<h2>各次试验</h2>\n<table>\n<thead><tr><th>作业速度 [km/h]</th>"
                "<th>目标 [g/min]</th><th>重复</th><th>施肥量 [kg/ha]</th><th>接样时间 [s]</th>"
                "<th>理论值 [g]</th><th>称重 [g]</th><th>排肥精度 θ [%]</th>"
                '<th class="text">称重方式</th></tr></thead>')
ZH_STATS_HEAD = ("<h2>各设定重复统计</h2>\n<table>\n<thead><tr><th>作业速度 [km/h]</th>"
                 "<th>目标 [g/min]</th><th>n</th><th>平均 [g/min]</th><th>标准差 [g/min]</th>"
                 "<th>变异系数 CV [%]</th><th>平均排肥精度 θ [%]</th></tr></thead>")
EN_RUNS_HEAD = ("<h2>Runs</h2>\n<table>\n<thead><tr><th>speed [km/h]</th>"
                "<th>target [g/min]</th><th>rep.</th><th>rate [kg/ha]</th><th>catch [s]</th>"
                "<th>theoretical [g]</th><th>weighed [g]</th><th>θ [%]</th>"
                '<th class="text">weight</th></tr></thead>')
ZH_MD_RUNS_HEAD = ("| 作业速度 [km/h] | 目标 [g/min] | 重复 | 施肥量 [kg/ha] | 接样时间 [s] | "
                   "理论值 [g] | 称重 [g] | 排肥精度 θ [%] | 称重方式 |")

#: Latin words a Chinese report may show: units, symbols, acronyms, the papers' formula
#: and table references (G17, L31), controller and product names.
ALLOWED = {
    "g", "s", "ms", "mm", "kg", "V", "h", "min", "r", "km", "ha", "m", "n", "q", "L", "c0", "K",
    "T", "J", "e", "R", "Vc", "CV", "NY", "UTC", "PLC", "DA", "PID", "BP", "ITAE", "IAE",
    "fertibench", "G",
}
_REFERENCE = re.compile(r"^[GL]\d+$")  # G3, G17, L31: the papers' equations


def _inputs(sample):
    return (*sample.inputs(), read_cycle_log(sample.log_path))


def _visible(text: str, fmt: str) -> str:
    if fmt == "html":
        text = re.sub(r"<style>.*?</style>", " ", text, flags=re.S)
        text = re.sub(r"<[^>]+>", " ", text)
        text = html_lib.unescape(text)
    else:
        text = re.sub(r"<!--.*?-->", " ", text)
        text = text.replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&")
        text = re.sub(r"\\(.)", r"\1", text)
    return text


def untranslated(text: str, fmt: str, own: list[str]) -> list[str]:
    """Latin words of a report's visible text outside :data:`ALLOWED` (``own``: the
    run's own values -- its id, operator, material, point keys -- removed first)."""
    visible = _visible(text, fmt)
    for value in sorted(own, key=len, reverse=True):
        visible = visible.replace(value, " ")
    words = re.findall(r"[A-Za-z][A-Za-z0-9]*", visible)
    return sorted({w for w in words if w not in ALLOWED and not _REFERENCE.match(w)})


def _own_values(sample) -> list[str]:
    run = sample.store.run(sample.run_id)
    keys = [p.point_key for p in sample.store.points(sample.run_id)]
    notes = [str(p.data.get("note")) for p in sample.store.points(sample.run_id)
             if isinstance(p.data, dict) and p.data.get("note")]
    # A flowmeter point's note is the engine's text as stored (it carries no code yet).
    return [sample.run_id, OPERATOR, MATERIAL, str(run.config_hash), "0.1.0",
            str(run.meta["bench"]), *keys, *notes]


def test_constant_speed_html_in_chinese_has_the_theta_table_headed_in_chinese(samples):
    text = render(*_inputs(samples["constant-speed"]), "html", "zh")
    assert '<html lang="zh-CN">' in text
    assert '<meta name="fertibench-language" content="zh">' in text
    assert '<p class="language">语言：中文</p>' in text
    assert ZH_RUNS_HEAD in text and ZH_STATS_HEAD in text
    assert "<h1>恒速台架试验（G §5.2，排肥精度 θ G17）</h1>" in text
    assert "<h2>结论</h2>" in text and '<span class="verdict pass">合格</span>' in text
    assert '<tr><th class="text">平均排肥精度 θ</th><td>97.95</td><td class="text">%</td></tr>' \
        in text
    # the header: labels, a machine word and the date (Babel, zh_CN)
    assert '<tr><th>试验台</th><td class="text">bench-1</td></tr>' in text
    assert '<tr><th>状态</th><td class="text">已完成</td></tr>' in text
    assert '<tr><th>日期（UTC）</th><td class="text">2025年3月1日 08:00:34</td></tr>' in text
    assert '<tr><th>标定版本</th><td class="text">未记录</td></tr>' in text
    # the θ plot's title and axis
    assert "每次试验的排肥精度 θ" in text and "模拟作业速度 [km/h]" in text
    # numbers keep their formats
    assert "<td>98.00</td>" in text and "Runs" not in text and "speed [km/h]" not in text


def test_constant_speed_markdown_in_chinese(samples):
    text = render(*_inputs(samples["constant-speed"]), "md", "zh")
    lines = text.splitlines()
    assert lines[:4] == ["# 恒速台架试验（G §5.2，排肥精度 θ G17）", "", "语言：中文",
                         "<!-- fertibench-language: zh -->"]
    assert ZH_MD_RUNS_HEAD in lines and "## 各次试验" in lines and "**合格**" in lines
    assert "| 2 | 719 | 1 | 342.4 | 10.0 | 119.83 | 122.23 | 98.00 | 电子秤 |" in lines


def test_english_is_todays_english_plus_the_language_line(samples):
    inputs = _inputs(samples["constant-speed"])
    text = render(*inputs, "html", "en")
    assert text == render(*inputs, "html")  # the process language: English in the tests
    assert '<html lang="en">' in text and '<p class="language">Language: English</p>' in text
    assert '<meta name="fertibench-language" content="en">' in text and EN_RUNS_HEAD in text
    assert '<tr><th>Date (UTC)</th><td class="text">2025-03-01T08:00:34.000+00:00</td></tr>' \
        in text
    md = render(*inputs, "md", "en").splitlines()
    assert md[2] == "Language: English"
    assert ("| speed [km/h] | target [g/min] | rep. | rate [kg/ha] | catch [s] | "
            "theoretical [g] | weighed [g] | θ [%] | weight |") in md


@pytest.mark.parametrize("fmt", ["html", "md"])
def test_the_same_run_re_renders_in_the_other_language(samples, fmt):
    inputs = _inputs(samples["constant-speed"])
    zh, en = render(*inputs, fmt, "zh"), render(*inputs, fmt, "en")
    assert zh != en
    assert render(*inputs, fmt, "zh") == zh and render(*inputs, fmt, "en") == en
    with language("zh"):  # no lang: the current language decides
        assert render(*inputs, fmt) == zh
        assert render(*inputs, fmt, "en") == en
    assert render(*inputs, fmt) == en


@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_machine_formats_keep_english_headers_in_any_language(samples, fmt):
    inputs = _inputs(samples["constant-speed"])
    with language("zh"):
        assert render(*inputs, fmt) == render(*inputs, fmt, "en")
    assert render(*inputs, fmt, "zh") == render(*inputs, fmt, "en")


@pytest.mark.parametrize("kind", list(SAMPLES))
@pytest.mark.parametrize("fmt", ["html", "md"])
def test_no_latin_words_left_in_a_chinese_report(samples, kind, fmt):
    sample = samples[kind]
    text = render(*_inputs(sample), fmt, "zh")
    assert untranslated(text, fmt, _own_values(sample)) == []
    # the check would see an untranslated report
    english = render(*_inputs(sample), fmt, "en")
    assert len(untranslated(english, fmt, _own_values(sample))) > 10


def test_calibration_and_flowmeter_reports_in_chinese(samples):
    speed = render(*_inputs(samples["calibrate-speed"]), "html", "zh")
    assert "<h1>转速标定 n(Vc)（G3）与停转阈值</h1>" in speed
    assert "<h2>n(Vc) 数据点</h2>" in speed and "控制电压 Vc [V]" in speed
    discharge = render(*_inputs(samples["calibrate-discharge"]), "md", "zh")
    assert "# 排肥量标定 q(n, L)（G4）" in discharge and "| 开度 | 10, 30 mm（网格） |" in discharge
    flow = render(*_inputs(samples["flowmeter-accuracy"]), "md", "zh")
    assert "# 流量计精度试验（G 表3）" in flow
    assert "| 误差限（本软件默认值，论文最大 1.57 %） | 3 | % |" in flow


@pytest.fixture
def bench_db(tmp_path, monkeypatch):
    monkeypatch.setenv(DATA_DIR_ENV, str(tmp_path / "data"))
    with Store(default_store_path(), utc_now=fixed_clock()) as store:
        return make_sample(store, tmp_path, "constant-speed", "C-1")


def test_cli_report_lang_zh_html_end_to_end(bench_db, tmp_path, capsys):
    out = tmp_path / "C-1.zh.html"
    assert main(["report", "C-1", "--lang", "zh", "--format", "html", "--out", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    assert ZH_RUNS_HEAD in text and '<html lang="zh-CN">' in text and "语言：中文" in text
    # --lang anywhere on the line; the same run again in English
    assert main(["--lang", "en", "report", "C-1", "--format", "md"]) == 0
    md = capsys.readouterr().out
    assert md.startswith("# Constant-speed bench test") and "Language: English" in md
    assert main(["report", "--lang=zh", "C-1", "--format", "md"]) == 0
    assert "| 作业速度 [km/h] |" in capsys.readouterr().out
    # CSV stays machine-readable in Chinese
    assert main(["report", "C-1", "--lang", "zh", "--format", "csv"]) == 0
    csv = capsys.readouterr().out
    assert "# Procedure: Constant-speed bench test" in csv and "theta_pct" in csv


def test_cli_errors_follow_the_language(bench_db, capsys):
    assert main(["report", "C-1", "--lang", "zh", "--format", "pdf"]) == 2
    assert "--format 必须是 html, md, csv, json 之一，收到 'pdf'" in capsys.readouterr().err
    assert main(["report", "NOPE", "--lang", "zh"]) == 2
    assert "RUN_ID 'NOPE'：" in capsys.readouterr().err
    assert main(["report", "C-1", "--format", "pdf"]) == 2
    assert "--format must be one of html, md, csv, json, got 'pdf'" in capsys.readouterr().err


def test_engine_writes_the_report_in_the_clients_language(samples, tmp_path):
    sample = samples["constant-speed"]
    en = history.write_report(sample.store, sample.run_id, tmp_path)
    zh = history.write_report(sample.store, sample.run_id, tmp_path, "zh")
    assert en.name == f"{sample.run_id}.html" and zh.name == f"{sample.run_id}.zh.html"
    assert ZH_RUNS_HEAD in zh.read_text(encoding="utf-8")
    assert EN_RUNS_HEAD in en.read_text(encoding="utf-8")


def test_compare_bench_report_in_chinese():
    from app.engine.procedures.compare_summary import summarize_compare
    from tests.app.reports.test_compare_report import liquid_run

    run, points = liquid_run()
    summary = summarize_compare([p["data"] for p in points], ("pid", "bp-pid", "ba-bp-pid"),
                                (0.3, 0.6, 0.8), "liquid", 0.02)
    result = {"summary": summary, "passed": summary["passed"]}
    md = render(run, points, result, None, "md", "zh")
    lines = md.splitlines()
    assert "# 台架控制器对比：从静止开始的阶跃" in lines
    assert ("| 控制器 | 工况 | 信号 | 上升时间 [s] | 峰值时间 [s] | 调节时间 [s] | 超调量 [%] | "
            "稳态误差 [m³/h] | IAE | ITAE | J | 备注 |") in lines
    assert "## 阶跃 0 → 0.3 m³/h（L 表2 格式）" in lines
    assert "| 0.3 m³/h | ba-bp-pid | 真值 | ba-bp-pid, pid, bp-pid |" in lines
    assert "| 总体最优 | ba-bp-pid |  |" in lines
    names = [run["id"], run["operator"], run["material"], "cfg-sample", "0.1.0", "bench-1",
                 "ba-bp-pid",
             "bp-pid", "pid", "Cohen-Coon", "control.plants.LiquidLine", "∫ t·|e| dt"]
    for fmt, text in (("md", md), ("html", render(run, points, result, None, "html", "zh"))):
        assert untranslated(text, fmt, names) == [], fmt
    html = render(run, points, result, None, "html", "zh")
    assert "阶跃 0 → 0.6 m³/h：响应叠加" in html and "阶跃后时间 [s]" in html


def _identify_run() -> dict:
    return {"id": "I-1", "kind": "identify", "rig": "granular",
            "started_at": "2025-03-01T08:00:00+00:00", "ended_at": None, "status": "completed",
            "config_hash": "cfg-id", "calibration_version": 2, "seed": 1, "operator": None,
            "material": None, "meta": {}, "log_path": None}


def test_identify_report_in_chinese():
    summary = {"rig": "granular", "gain": 20.5, "offset_rpm": -10.25, "lag_s": 0.3125,
               "dead_zone_v": 0.5, "start_voltage_v": 0.625, "delay_s": 0.05, "r2": 0.99912,
               "ci": {"gain": 0.125}, "records": 3, "r2_min": 0.99, "plant_model_version": 2,
               "activated": True, "override_reason": None}
    md = render(_identify_run(), [], {"summary": summary, "passed": True}, None, "md", "zh")
    lines = md.splitlines()
    assert "## 辨识的被控对象模型" in lines and "| 参数 | 辨识值 | ± 95 % | 单位 |" in lines
    assert "| n(Vc) 增益 | 20.5 | 0.12 | r/min/V |" in lines
    assert "| 死区（停转电压） | 0.5 | – | V |" in lines and "| 已投入使用 | 是 |  |" in lines
    assert untranslated(md, "md", ["I-1", "cfg-id"]) == []
    partial = render(_identify_run(), [], None, None, "md", "zh").splitlines()
    assert "**不合格**" in partial and "- 未拟合模型（试验未完成其记录）" in partial
    assert "无已保存的结果：汇总由目前已保存的数据点计算。" in partial


def test_sequence_report_in_chinese():
    from tests.app.reports.test_sequence_report import POINTS, ROWS, RUN

    md = render(RUN, POINTS, None, ({}, [], ROWS), "md", "zh")
    lines = md.splitlines()
    assert "| 步骤 | 标签 | 目标 | 单位 | 类型 | 保持 [s] | 起始 [r/min] | 目标转速 [r/min] |" in lines
    assert "| 1 |  | 30 | r/min | 转速 | 2 | 0.00 | 30.00 |" in lines
    assert "## 阶跃响应（转速趋向目标转速）" in lines and "- 1 步未完成" in lines
    assert "| 2 |  | 3 | V | 26.430 | 0.185 | – | – |" in lines
    html = render(RUN, POINTS, None, ({}, [], ROWS), "html", "zh")
    assert "序列：转速随时间变化（阴影为各步）" in html and "真值（模拟器）" in html
    for fmt, text in (("md", md), ("html", html)):
        assert untranslated(text, fmt, [RUN["id"], "s.toml"]) == [], fmt
    # English: the step kind stays the machine name it always showed
    assert "| 1 |  | 30 | r/min | speed\\_rpm | 2 | 0.00 | 30.00 |" in render(
        RUN, POINTS, None, ({}, [], ROWS), "md", "en")


def _reproduction():
    from app.reports.reproduce import PaperTable, Reproduction, Section

    table = PaperTable("granular-table-1", "G Table 1", [["θ", "98.1 %", "98.0 %", "97.9 %", "–"]])
    return Reproduction(seed=3, sections=[Section("granular", "G", ["seed 3"], [table], [])],
                        budgets=[("BA", "1000", "5")])


def test_reproduce_frame_in_chinese():
    from app.reports.reproduce import render_html, render_md

    with language("zh"):
        html = render_html(_reproduction())
        md = render_md(_reproduction())
    assert '<html lang="zh-CN">' in html and '<p class="language">语言：中文</p>' in html
    assert "<h1>论文复现</h1>" in html and "寻优预算：论文与本软件" in html
    assert ("<thead><tr><th>量</th><th>论文</th><th>本软件：论文模型</th>"
            "<th>本软件：模拟试验台</th><th>说明</th></tr></thead>") in html
    assert "<footer>fertibench 复现；同一随机种子结果确定。</footer>" in html
    assert md.splitlines()[:3] == ["# 论文复现", "", "语言：中文"]
    assert "| 寻优 | 论文 | 本软件 |" in md.splitlines()
    english = render_html(_reproduction())
    assert '<html lang="en">' in english and "<h1>The papers reproduced</h1>" in english
    assert "<th>quantity</th>" in english and "Language: English" in english


def test_engine_texts_stored_with_their_code_render_in_the_reports_language(samples):
    """A stored summary's reasons (and a commission step's title/message) carry their
    code (``*_msg``, app.engine._json.with_codes): the report renders them in its
    language; a text stored without one is shown as stored."""
    from app.engine._json import loads, with_codes
    from control.text import Msg

    sample = samples["constant-speed"]
    run, points, result = sample.inputs()
    summary = loads(json.dumps(with_codes(
        {**result.summary, "passed": False,
         "reasons": [Msg("{missing} run(s) missing", missing=3), "as stored"]})))
    failed = {"summary": summary, "passed": False}
    md = render(run, points, failed, None, "md", "zh").splitlines()
    assert "- 缺少 3 次试验" in md and "- as stored" in md and "**不合格**" in md
    assert "- 3 run(s) missing" in render(run, points, failed, None, "md", "en").splitlines()
    commission = {"id": "K-1", "kind": "commission", "rig": "granular", "status": "failed",
                  "meta": {}}
    step = with_codes({"key": "link", "title": Msg("Steps"), "passed": False, "measured": {},
                       "message": Msg("{missing} step(s) not done", missing=2)})
    result = {"summary": {"steps": [step], "steps_planned": 1}, "passed": False}
    text = render(commission, [], result, None, "md", "zh").splitlines()
    assert "- 步骤：2 步未完成" in text and "| 步骤 | 否 |  | 2 步未完成 |" in text


def test_a_partial_reports_reasons_render_in_its_language(samples):
    """A run without a stored result (aborted) is summarised by the report itself: its
    reasons are messages, rendered in the report's language (the walk at 80x24 found
    them English: "theta below 95 % in 1 of 1 run(s)")."""
    sample = samples["constant-speed"]
    run, points, _result = sample.inputs()
    from dataclasses import replace

    point = next(p for p in points if "theta_pct" in p.data)
    data = {**point.data, "theta_pct": 50.0}  # one catch far off: θ below 95 %
    data["weighed_g"] = data["expected_g"] * 0.5
    low = [replace(point, data=data)]
    md = "\n".join(render(run, low, None, None, "md", "zh").splitlines())
    assert "排肥精度 θ 低于 95 %" in md, md
    assert "theta below" not in md and "run(s) missing" not in md
