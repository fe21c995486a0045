"""F5 (procedures) and its dialogs in Chinese and English at 80x24: the Chinese terms
(排肥精度 θ on the weigh form, 试验程序, 开度, 接样 ...), no Latin word left untranslated on
the page (the status bar and the footer belong to the other pages' checks), nothing cut
in either language; engine texts sent with their code (``step_msg``, ``prompt_msg``)
shown in the client's language; a language switch redraws the points table."""

from __future__ import annotations

from typing import Any

import pytest
from rich.cells import cell_len
from textual.widgets import Input, Static

from app.i18n import language
from app.tui.app import FertibenchApp
from app.tui.procedures.activate import ActivateScreen
from app.tui.procedures.dialogs import OverrideScreen
from app.tui.procedures.guided import GuidedScreen
from app.tui.procedures.overlay import render_overlay
from app.tui.procedures.scatter import Axis, FitPoint, render_fit, render_theta
from app.tui.procedures.screen import ProceduresScreen
from app.tui.procedures.weigh_form import WeighFormScreen
from control.text import Msg
from tests.app.tui.conftest import screen_is, wait_for
from tests.app.tui.fakes import FakeLink, flat_text
from tests.app.tui.fit_fakes import calibration_link, discharge_request
from tests.app.tui.i18n_checks import ALLOWED_LATIN, cut_texts, screen_lines, untranslated
from tests.app.tui.procedure_fakes import (
    EXPECTED_G,
    POINT_KEY,
    SCALE_POLLING,
    WEIGHT_AWAITED,
    ProcedureFakeLink,
    procedure_info,
)
from tests.app.tui.test_compare_overlay import _row

SIZE = (80, 24)
#: The fakes' identifiers on the page: the point key ``cs:v3:q719`` and the run id's tail
#: ``101500-ab12`` (names, not words), and the unit ms.
ALLOWED = ALLOWED_LATIN | {"cs", "ab", "ms"}


def page_lines(app: Any) -> list[str]:
    """The screen without its status bar (first row) and footer (last row)."""
    return screen_lines(app)[1:-1]


def _point(weighed_g: float) -> dict[str, Any]:
    theta = 100.0 * (1.0 - abs(weighed_g - EXPECTED_G) / EXPECTED_G)
    return {"type": "constant_speed", "speed_kmh": 3.0, "target_g_min": 719.0,
            "weighed_g": weighed_g, "expected_g": EXPECTED_G, "theta_pct": theta,
            "weight_source": "typed"}


def _with_code(awaiting: dict[str, Any], prompt: Msg) -> dict[str, Any]:
    """The request as the engine sends it: the prompt's text and its code."""
    return {**awaiting, "prompt": str(prompt), "prompt_msg": prompt.payload()}


async def _f5(pilot, app) -> ProceduresScreen:
    await wait_for(pilot, lambda: app.state.connected, what="connected")
    await pilot.press("f5")
    await screen_is(pilot, app, ProceduresScreen, what="F5")
    app.refresh_screen()
    await pilot.pause(0.2)
    return app.screen


async def test_f5_idle_in_chinese():
    app = FertibenchApp(FakeLink(), lang="zh")
    async with app.run_test(size=SIZE) as pilot:
        await _f5(pilot, app)
        text = flat_text(app)
        for zh in ("F5 试验程序 · 由引擎运行（F10 停止）· ^g 辨识→整定→验证", "恒速试验",
                   "启动 ^s", "中止 ^b", "继续 ^r", "报告 ^o", "速度 [km/h]", "目标 [g/min]",
                   "开度 [mm]", "重复次数", "接样时长 [s]", "使用电子秤", "无试验程序",
                   "状态", "空闲", "步骤：—（无试验程序运行）", "试验点", "误差%", "备注"):
            assert zh in text, zh
        assert untranslated(page_lines(app), ALLOWED) == []
        assert cut_texts(app.screen) == []


async def test_f5_running_with_its_points_in_chinese():
    step = Msg("caught, weighing…")  # a text with its code: rendered here, not as sent
    info = procedure_info(None, step=str(step), step_msg=step.payload(), countdown_s=6.5,
                          points_done=1, points_total=2)
    app = FertibenchApp(ProcedureFakeLink(info=info), lang="zh")
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(pilot, lambda: app.state.connected and app.procedures.info,
                       what="telemetry")
        app.procedures.add_point(POINT_KEY, 1, _point(118.0))
        await _f5(pilot, app)
        text = flat_text(app)
        for zh in ("运行中", "│ 计时 6.5 s", "点数 1/2", "步骤：已接样，称量中…",
                   "cs:v3:q719 1 118.0 119.8 98.47 1.53 3 km/h, 719 g/min, 键入",
                   "接样 · ┄ 合格 ≥ 95 %"):
            assert zh in text, zh
        assert "caught" not in text
        assert untranslated(page_lines(app), ALLOWED) == []
        assert cut_texts(app.screen) == []


async def _weigh_form(pilot, app) -> WeighFormScreen:
    await wait_for(pilot, lambda: app.state.connected and app.procedures.info,
                   what="telemetry")
    await pilot.press("f5")
    await wait_for(pilot, lambda: isinstance(app.screen, WeighFormScreen)
                   and bool(app.screen.query("#weigh-feedback")), what="weigh form")
    await pilot.pause()
    return app.screen


async def test_weigh_form_in_chinese_previews_the_precision():
    awaiting = _with_code(WEIGHT_AWAITED, Msg("Weigh the catch"))
    app = FertibenchApp(ProcedureFakeLink(awaiting), lang="zh")
    async with app.run_test(size=SIZE) as pilot:
        form = await _weigh_form(pilot, app)
        form.query_one("#weigh-value", Input).value = "118"
        await pilot.pause()
        feedback = str(form.query_one("#weigh-feedback", Static).render())
        # θ = 100·(1 − |118 − 119.83| / 119.83) = 98.47 %, off G2 1.53 %
        assert feedback == ("排肥精度 θ 98.47 %  偏离 G2 1.53 %（G1 118 g，期望 G2 "
                            "119.8 g）")
        text = flat_text(app)
        for zh in ("称量接样", "试验点 cs:v3:q719 #1 · 期望质量 G2 119.8 g · 秤量程 6200 g",
                   "接样质量 [g]", "发送 ⏎", "取消"):
            assert zh in text, zh
        assert "typed weights" not in text  # the prompt as rendered from its code
        assert untranslated(page_lines(app), ALLOWED) == []
        assert cut_texts(app.screen) == []
        form.query_one("#weigh-value", Input).value = ""
        await pilot.pause()
        assert str(form.query_one("#weigh-feedback", Static).render()) == "输入接样质量（g）"


async def test_weigh_form_in_chinese_while_the_scale_is_read():
    awaiting = _with_code(SCALE_POLLING, Msg("Weigh the catch"))
    app = FertibenchApp(ProcedureFakeLink(awaiting), lang="zh")
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(pilot, lambda: app.state.connected and app.procedures.info,
                       what="telemetry")
        await pilot.press("f5")
        await screen_is(pilot, app, ProceduresScreen, what="F5")
        assert "需要输入" not in flat_text(app)
        assert "质量（可选，正在读取电子秤…）：^n 手动输入" in flat_text(app)
        await pilot.press("ctrl+n")
        await screen_is(pilot, app, WeighFormScreen, what="weigh form")
        await pilot.pause()
        scale = str(app.screen.query_one("#weigh-scale", Static).render())
        assert scale == ("正在读取电子秤…（不稳定读数不作最终值）\n"
                         "电子秤读数 87.4 g（不稳定，非最终值）")
        assert untranslated(page_lines(app), ALLOWED) == []
        assert cut_texts(app.screen) == []


@pytest.mark.parametrize("lang", ["en", "zh"])
async def test_nothing_is_cut_on_f5_and_the_weigh_form(lang):
    info = procedure_info(None, step="run 2/2 (3 km/h, 719 g/min, #2): catching",
                          countdown_s=6.5, points_done=1, points_total=2)
    app = FertibenchApp(ProcedureFakeLink(info=info), lang=lang)
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(pilot, lambda: app.state.connected and app.procedures.info,
                       what="telemetry")
        app.procedures.add_point(POINT_KEY, 1, _point(118.0))
        await _f5(pilot, app)
        assert cut_texts(app.screen) == []
    app = FertibenchApp(ProcedureFakeLink(WEIGHT_AWAITED), lang=lang)
    async with app.run_test(size=SIZE) as pilot:
        form = await _weigh_form(pilot, app)
        for typed in ("118", "240", "abc"):  # θ preview, the ±50 % warning, a refusal
            form.query_one("#weigh-value", Input).value = typed
            await pilot.pause()
            assert cut_texts(app.screen) == [], typed


@pytest.mark.parametrize("lang", ["en", "zh"])
async def test_nothing_is_cut_in_the_dialogs(lang):
    outlier = {"accepts": ["override", "repeat"], "prompt": "outlier(s) at q:L20:n27",
               "required": True, "point_key": None, "repetition": None, "expected_g": None,
               "proposed": {"problems": ["outlier(s) at q:L20:n27"],
                            "repeatable": ["q:L20:n27"]}}
    for link, screen_type, keys in (
            (ProcedureFakeLink(outlier), OverrideScreen, ()),
            (calibration_link(discharge_request()), ActivateScreen, ()),
            (calibration_link(discharge_request()), ActivateScreen, ("v",)),
            (FakeLink(), GuidedScreen, ("ctrl+g",))):
        app = FertibenchApp(link, lang=lang)
        async with app.run_test(size=SIZE) as pilot:
            await wait_for(pilot, lambda a=app: a.state.connected, what="connected")
            await pilot.press("f5")
            for key in keys:
                await pilot.pause(0.2)
                await pilot.press(key)
            await screen_is(pilot, app, screen_type, what=screen_type.__name__)
            await pilot.pause(0.2)
            assert cut_texts(app.screen) == [], (screen_type.__name__, keys)
            if lang == "zh":
                text = flat_text(app)
                title = {OverrideScreen: "保存此标定需要强制确认",
                         ActivateScreen: "启用标定版本 6？",
                         GuidedScreen: "辨识 → 整定 → 验证"}[screen_type]
                assert title in text
                if screen_type is GuidedScreen:
                    assert "→ 辨识试验台（模型辨识程序）" in text
                    assert untranslated(page_lines(app), ALLOWED) == []
                if screen_type is ActivateScreen and not keys:
                    assert "排肥量 q [g/min]" in text and "转速 n [r/min]" in text
                    assert "开度 L [mm]:" in text and "残差 = 实测 − 拟合 [g/min]" in text


async def test_a_language_switch_redraws_the_points_table():
    app = FertibenchApp(ProcedureFakeLink(info=procedure_info(None, points_done=1)))
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(pilot, lambda: app.state.connected and app.procedures.info,
                       what="telemetry")
        app.procedures.add_point(POINT_KEY, 1, _point(118.0))
        await _f5(pilot, app)
        assert "point rep G1 [g] G2 [g] θ % err % notes" in flat_text(app)
        await app.switch_language("zh")
        await pilot.pause(0.3)
        text = flat_text(app)
        assert "试验点 次 G1 [g] G2 [g] θ % 误差% 备注" in text
        assert "cs:v3:q719 1 118.0 119.8 98.47 1.53 3 km/h, 719 g/min, 键入" in text
        await app.switch_language("en")
        await pilot.pause(0.3)
        assert "cs:v3:q719 1 118.0 119.8 98.47 1.53 3 km/h, 719 g/min, typed" in \
            flat_text(app)


def test_the_plots_measure_chinese_in_cells():
    """A CJK character takes two cells: the plots' rows keep their width in Chinese."""
    with language("zh"):
        theta = render_theta([98.0, 99.5, 94.0], 95.0, 60, 6, slots=4).plain.split("\n")
        points = [FitPoint(float(x), 10.0 * x, 10.0 * x, 0.0, False, g)
                  for g in (10.0, 20.0) for x in range(1, 5)]
        fit = render_fit(points, 70, 8, x=Axis("shaft speed n", "r/min"),
                         y=Axis("discharge q", "g/min"),
                         group=Axis("gate L", "mm")).plain.split("\n")
        overlay = render_overlay([_row("pid", 6.5, [0.0, 3.0, 6.5, 6.5]),
                                  _row("predictive", 6.5, [0.0, 6.0, 6.5, 6.5])],
                                 30, 8).plain.split("\n")
    assert "接样 · ┄ 合格 θ ≥ 95 % · 已称 3/4" in theta[-1]
    assert all(cell_len(line) <= 60 for line in theta), [cell_len(x) for x in theta]
    assert cell_len(theta[-1]) == 60
    assert fit[0].startswith("排肥量 q [g/min]") and "开度 L [mm]:" in fit[0]
    assert cell_len(fit[0]) == 70 and "转速 n [r/min]" in fit[-1]
    assert all(cell_len(line) <= 70 for line in fit)
    # "0 s   阶跃至 6.5 r/min（真值）   1.5 s" is 38 cells: cut to the plot's 30
    assert overlay[-2] == "0 s   阶跃至 6.5 r/min（真值）"
    assert overlay[-1] == "━ pid  ━ predictive  ┄ 目标"
