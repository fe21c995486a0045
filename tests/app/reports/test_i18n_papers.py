"""``fertibench reproduce`` in 中文: the papers' tables, figures and explanations rendered
in Chinese (HTML and Markdown), their numbers still computed; English unchanged.

One build (seed 0; the bat algorithm at 50 iterations: the texts do not depend on its
budget) rendered once per language and format. Chinese strings are asserted exactly; no
Latin word is left in the visible text but units, symbols, the papers' equation
references and the program's own names (modules, commands, controller kinds, options),
listed in :data:`NAMES`.
"""

from __future__ import annotations

import re
from html import escape
from pathlib import Path

import pytest

from app.cli import main
from app.commands.reproduce import build, with_engine_table
from app.i18n import language
from app.reports.reproduce import Reproduction, render_html, render_md
from control.calibration import PAPER_CALIBRATION, OutOfRange
from tests.app.reports.test_i18n_reports import untranslated
from tests.app.reports.test_reproduce_engine import ROWS

ROOT = Path(__file__).resolve().parents[3]

#: Names a Chinese reproduction shows as they are: code (modules, functions, options,
#: config keys), commands, controller machine names, the methods' acronyms and the
#: papers' symbols (Kp, Ku, f, A of the bat algorithm, N motors, log10, arctan, float32).
NAMES = [
    "control.liquid_loop.simulate_positional_pid", "control.granular.minimum_time_bound_s",
    "devices.sim.physics.LiquidBench", "control.accuracy.error_pct", "control.pid.PID",
    "LiquidRig._make_controller", "LiquidRig.compute", "LiquidRig", "devices.sim.physics",
    "control.liquid_loop", "control.hall_sim", "control.granular", "control.tuning",
    "control.bat", "control/", "app/engine/rig_liquid.py", "bench/kernel_grid.py",
    "docs/control.md", "app.config", "controller.kind", "HALL_DEFAULT", "output_limits",
    "pump_max", "dt_s", "ki_per_s", "kd_s", "[controller] kp", "e_k-1", "e_k", "update",
    "fertibench compare --rig liquid", "fertibench compare", "compare-bench",
    "fertibench procedure constant-speed", "fertibench reproduce --format html",
    "pid-positional", "pid/segmented", "paper-table2", "pso-ga-pid", "pso-pid", "ga-pid",
    "predictive", "pso-ga", "pso", "ga", "pid", "BA-BP-PID", "PSO-GA-PID", "PSO-GA", "PSO",
    "GA", "BA", "Cohen-Coon", "Rastrigin", "RS-485", "float32", "log10", "arctan", "rad/s",
    "Hz", "Kp", "Ki", "Kd", "Ku", "Ti", "Td", "K1", "f", "A", "N",
    "fertibench compare-bench", "HTML",  # the report format the Markdown intro names
    # compare-bench's own text for a row (it comes without a code)
    ROWS[2]["unreachable"], escape(ROWS[2]["unreachable"]),
]

#: The Cohen-Coon row's explanation: the formula's Kp 1.057 and the ultimate gain 1.671
#: computed (hand values in test_reproduce.py), the paper's 1.71 printed.
ZH_COHEN_COON = ("T/(K τ) (4/3 + τ/(4T)) = 3.63/6 × (1.3333 + 0.2521) = 1.057；论文所列 1.71 "
                 "高于精确纯滞后被控对象的纯比例临界增益 1.671：采用该值的任何 PID 在此都不稳定")
EN_COHEN_COON = ("T/(K tau) (4/3 + tau/(4T)) = 3.63/6 x (1.3333 + 0.2521) = 1.057; the printed "
                 "1.71 is above the P-only ultimate gain 1.671 of the exact-delay plant: no PID "
                 "with it is stable there")


@pytest.fixture(scope="module")
def rep() -> Reproduction:
    return with_engine_table(build(0, ba_iterations=50), ROWS)


@pytest.fixture(scope="module")
def zh(rep) -> dict[str, str]:
    with language("zh"):
        return {"html": render_html(rep), "md": render_md(rep)}


def test_html_in_chinese_titles_headers_and_explanations(zh):
    html = zh["html"]
    assert '<html lang="zh-CN">' in html
    assert '<h2 id="granular">颗粒肥试验台：分段 PSO-GA-PID（G）</h2>' in html
    assert '<h2 id="liquid">液体肥试验台：BA 优化的 BP-PID（L）</h2>' in html
    assert '<h3 id="liquid-cohen-coon">L §2.1 Cohen-Coon 整定参数（L9）</h3>' in html
    assert '<h3 id="granular-table-2">G 表2：分段 PID 参数</h3>' in html
    assert f'<td class="explanation">{ZH_COHEN_COON}</td>' in html
    assert "<td>临界增益 Ku（纯比例）</td><td>未给出</td><td>1.671，0.369 rad/s</td>" in html
    assert ("<thead><tr><th>控制器</th><th>目标 [r/min]</th><th>调节时间 [s]</th>"
            "<th>超调量 [%]</th><th>稳态误差 [r/min]</th><th>ITAE</th><th>说明</th>"
            "</tr></thead>") in html
    # the 1.5 V stop, Table 2 never settling, the bound, the 200 kg/h preset, dead time
    assert ("回归式在 1.5 V 时给出 3.25 r/min，而非 3：稳定在 3 r/min 需要 1.48 V，低于 1.5 V "
            "停转电压，因此 3 r/min 的分段参考转速（表2）超出范围；本软件在 6.5 r/min 整定最低分段"
            ) in html
    assert "<td>调节时间 10 s 内未稳定，超调量 0.1 %，最后 3 s 峰峰值 6.4 %</td>" in html
    assert "；论文的 0.36 s 低于该下限：其仿真未加限幅</td>" in html
    assert ("拒绝：200 kg/h 预设 需要 64.7 r/min（5.41 V）&gt; 5 V 时可达的 58.2 r/min"
            "（差 6.5 r/min）") in html
    assert "<li>纯滞后时间：试验台与表2-4 取 τ = 6 s（L1，辨识得到的被控对象）；" in html
    # a figure: its title, axes and legend in the SVG
    assert "转速与控制电压的关系（G 表1，G3）" in html and "控制电压 Vc [V]" in html
    assert "论文实测值" in html and "由静止满 5 V（极限）" in html


def test_markdown_in_chinese(zh):
    lines = zh["md"].splitlines()
    assert "### G 表1：控制电压与转速" in lines and "### G 表3：排肥量测量精度" in lines
    assert "| 5 V 时转速 n [r/min] | 58 | 58.23 | 58.00（霍尔计数 60 s） | 回归残差 -0.23 r/min（R² 0.9998） |" in lines
    assert ("| 设定值 | BA-BP-PID ITAE | 增量式 PID ITAE | 位置式 PID ITAE | ITAE 优势：相对增量式 "
            "/ 相对位置式 | 优势放大倍数 | 调节时间优势：增量式 / 位置式 |") in lines
    kp = next(x for x in lines if x.startswith("| Kp |"))
    assert kp == f"| Kp | 1.71 | 1.057 | 1.057（引擎的 pid） | {ZH_COHEN_COON} |"
    assert ("**图：精确纯滞后（τ 6 s）下的 Cohen-Coon，0.6 m³/h**（时间 [s] 对 流量 [m³/h]）。"
            "各组参数下的增量式 PID（L7-8）。") in lines
    assert any(x.startswith("- 公式 Kp 1.057：301 个点") for x in lines)
    assert any(x.startswith("| 位置式 PID（公平基准） | 论文中无 | 上升时间 ") for x in lines)


def _without_names(text: str) -> str:
    """``text`` without the :data:`NAMES` standing as whole words (ASCII boundaries:
    a CJK neighbour is a boundary), so that ``f`` or ``ga`` never hides inside a word."""
    for name in sorted(NAMES, key=len, reverse=True):
        text = re.sub(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])", " ", text)
    return text


@pytest.mark.parametrize("fmt", ["html", "md"])
def test_no_latin_words_left(zh, fmt):
    assert untranslated(_without_names(zh[fmt]), fmt, []) == []


def test_english_unchanged(rep, zh):
    html, md = render_html(rep), render_md(rep)
    assert '<html lang="en">' in html and f'<td class="explanation">{EN_COHEN_COON}</td>' in html
    assert "<thead><tr><th>controller</th><th>target [r/min]</th>" in html
    assert f"| Kp | 1.71 | 1.057 | 1.057 (the engine's pid) | {EN_COHEN_COON} |" in md.splitlines()
    assert "### G Table 2: the segmented gains" in md.splitlines()
    # the refusal is the calibration's own English text
    need = rep.facts["preset_200_needs_rpm"]
    with pytest.raises(OutOfRange) as exc:
        PAPER_CALIBRATION.check_reachable_speed(need, what="200 kg/h preset")
    assert f"<td>{escape(f'refused: {exc.value}')}</td>" in html
    # the same object renders the same bytes whatever was rendered in between
    with language("zh"):
        render_md(rep)
    assert render_html(rep) == html and render_md(rep) == md
    assert not re.search(r"[\u4e00-\u9fff]", html + md.replace("中文", ""))


def test_cli_lang_zh_writes_the_chinese_report(rep, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("app.commands.reproduce.build", lambda seed: rep)
    out = tmp_path / "r.md"
    assert main(["--lang", "zh", "reproduce", "--out", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    assert text.splitlines()[:3] == ["# 论文复现", "", "语言：中文"]
    assert "## 颗粒肥试验台：分段 PSO-GA-PID（G）" in text
    assert capsys.readouterr().out.startswith(f"已写入 {out}（md，")
    assert main(["--lang", "zh", "reproduce", "--out", str(tmp_path)]) == 2
    assert f"--out {tmp_path}：是目录，请给出文件名" in capsys.readouterr().err


