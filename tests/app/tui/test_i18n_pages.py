"""F1-F4 and their dialogs in 中文 and English at 80x24 (issue 16): every text translated
(no Latin word left but units, symbols and key names), nothing cut by its box, the PLC
pages' Chinese names (自动, 手动 with the four presets), the footer keys, and a language
switch on a running app that recomposes the pages without touching the engine link."""

from __future__ import annotations

import re
from typing import Any

import pytest

from app.i18n import render
from app.tui.app import FertibenchApp
from app.tui.dialogs import ConfirmScreen, PeopleScreen, PromptScreen, QuitScreen, SegmentEditScreen
from app.tui.screens.auto import AutoScreen
from app.tui.screens.manual import ManualScreen, check_text
from app.tui.screens.monitoring import MonitoringScreen
from app.tui.screens.parameters import ParametersScreen
from app.tui.screens.schedule_versions import VersionPickScreen
from app.tui.widgets import status_text
from control.text import Msg
from tests.app.tui.conftest import screen_is, wait_for
from tests.app.tui.fakes import CLIENT_ID, FakeLink, flat_text, screen_text
from tests.app.tui.i18n_checks import cut_texts, screen_lines, untranslated

SIZE = (80, 24)
PAGES = (("f1", AutoScreen), ("f2", ManualScreen), ("f3", ParametersScreen),
         ("f4", MonitoringScreen))
#: An alarm code (OFF_RATE, ENGINE_LINK) is the engine's identifier, shown as it is in
#: both languages (like a PLC's alarm number); its message is translated.
_CODE = re.compile(r"\b[A-Z][A-Z0-9]*(?:_[A-Z0-9]+)+\b")
#: Symbols of the pages that are not in the shared allow-list: the sample time Ts, the
#: lateness unit ms.
_SYMBOLS = {"Ts", "ms"}


class CountingLink(FakeLink):
    """A fake link that counts its (re)connections (``start``)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.starts = 0

    def start(self, app: Any) -> None:
        self.starts += 1
        super().start(app)


def zh_link(**kwargs: Any) -> CountingLink:
    """The fake engine as a Chinese page sees it: its alarm message sent with its code
    (``message_msg``, as the engine's ``with_codes`` does), three motors so that every
    preset is reachable (the reason of an unreachable one is the calibration's text,
    translated by its own part; its rendering is checked on its own below)."""
    link = CountingLink(**kwargs)
    link.params["machine"]["motors"] = 3
    message = Msg("connection to the engine lost: {reason}; retrying",
                  reason=Msg("not connected to the engine (reconnecting)"))
    link.alarms = [{**link.alarms[0], "code": "ENGINE_LINK", "message": str(message),
                    "message_msg": message.payload()}]
    return link


#: A command in backticks (`fertibench attach`) is typed as it is, in both languages.
_COMMAND = re.compile(r"`[^`]*`")


def latin_left(app: Any) -> list[str]:
    text = _COMMAND.sub("", "\n".join(_CODE.sub("", line) for line in screen_lines(app)))
    lines = text.splitlines()
    return [w for w in untranslated(lines) if w not in _SYMBOLS]


async def _settle(pilot: Any, app: Any) -> None:
    """Let the page's engine calls (check_target, parameters) come back and redraw."""
    for _unused in range(4):
        await pilot.pause(0.1)
    await app.workers.wait_for_complete()
    await pilot.pause(0.1)


@pytest.mark.parametrize(("key", "page"), PAGES)
async def test_page_in_chinese_is_translated_and_nothing_is_cut(key, page):
    app = FertibenchApp(zh_link(), lang="zh")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press(key)
        await screen_is(pilot, app, page)
        await _settle(pilot, app)
        assert latin_left(app) == [], screen_text(app)
        assert cut_texts(app.screen) == [], screen_text(app)
        text = flat_text(app)
        # the status bar and the footer of every page
        assert "颗粒 仿真 │ 手动 │ 引擎正常 │ 设备正常 │ 报警 1 │ 试验 12" in text, text
        for footer in ("F1 自动", "F2 手动", "F3 参数", "F4 监控", "F10 停止", "^q 退出",
                       "F5 程序", "^p 命令"):
            assert footer in text, (footer, text)
        assert max(len(line) for line in screen_lines(app)) <= SIZE[0]


async def test_f1_auto_in_chinese():
    app = FertibenchApp(zh_link(), lang="zh")
    async with app.run_test(size=SIZE) as pilot:
        await screen_is(pilot, app, AutoScreen)
        await _settle(pilot, app)
        text = flat_text(app)
        for words in ("F1 自动控制 · 施肥量随实测作业速度调节", "目标施肥量 Q 300.0 kg/ha",
                      "排肥口开度 L 10.0 mm", "电机数 N 3", "排肥轴转速 32.6 r/min", "控制电压 3.38 V",
                      "采用速度 V —（自动未运行）", "速度来源", "测速轮", "启动自动 [s]",
                      "停止 [F10]", "s 启动"):
            assert words in text, (words, text)


async def test_f2_manual_in_chinese_shows_the_four_presets():
    app = FertibenchApp(zh_link(), lang="zh")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f2")
        await screen_is(pilot, app, ManualScreen)
        await _settle(pilot, app)
        text = flat_text(app)
        assert "F2 手动控制" in text and "手动" in text
        for i, kg in enumerate((200, 150, 100, 50), start=1):
            assert f"[{i}] {kg:>3} kg/h".replace("  ", " ") in text, (kg, text)
        for words in ("[1] 200 kg/h 可达 43.4 r/min 4.05 V", "自由排肥量 [kg/h]", "恒定电压 [V]", "实际排肥量",
                      "排肥轴转速 32.6 r/min（目标 32.7）"):
            assert words in text, (words, text)


def test_an_unreachable_target_says_why_in_the_clients_language():
    """The engine's reason comes with its code (``reason_msg``): rendered in Chinese."""
    from app.i18n import language

    check = {"reachable": False, "reason": "target not reachable",
             "reason_msg": Msg("target not reachable").payload()}
    with language("zh"):
        assert check_text(check).plain == "不可达：目标不可达"
    assert check_text(check).plain == "NO: target not reachable"


async def test_f3_parameters_in_chinese_labels_and_a_validation_error():
    app = FertibenchApp(zh_link(), lang="zh")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f3")
        await screen_is(pilot, app, ParametersScreen)
        await _settle(pilot, app)
        text = flat_text(app)
        for words in ("F3 参数调节", "机具", "目标施肥量 Q [kg/ha] 300 [0, 5000] kg/ha",
                      "单电机作业幅宽 B [m]", "电机数 N 3 [1, 16]", "控制器 默认", "前馈 开",
                      "应用 [ctrl+s]", "撤销 [ctrl+r]", "无更改", "^s 应用"):
            assert words in text, (words, text)
        app.screen.query_one("#f-machine-gate_mm").value = "abc"
        await pilot.pause(0.2)
        error = str(app.screen.query_one("#f-machine-gate_mm-error").render())
        assert error == "✗ machine.gate_mm 须为 [1, 100] mm 内的数值，实际为 'abc'"
        assert "1 项待应用，1 项无效" in flat_text(app)
        await pilot.press("ctrl+s")  # refused before anything is sent: a toast, the log
        await wait_for(pilot, lambda: bool(app.state.refusals), what="refusal")
        assert app.state.refusals[-1] == ("参数设置: 1 项输入无效：machine.gate_mm 须为 "
                                          "[1, 100] mm 内的数值，实际为 'abc'")
        assert "参数设置被拒绝" in [n.title for n in app._notifications], "toast"
        assert "未应用，请先修正：machine.gate_mm" in flat_text(app)


async def test_f3_lower_sections_and_apply_confirmation_in_chinese():
    app = FertibenchApp(zh_link(controller=CLIENT_ID), lang="zh")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f3")
        await screen_is(pilot, app, ParametersScreen)
        await _settle(pilot, app)
        app.screen.query_one("#param-scroll").scroll_end(animate=False)
        await pilot.pause(0.3)
        assert latin_left(app) == [] and cut_texts(app.screen) == [], screen_text(app)
        text = flat_text(app)
        for words in ("调度变量 控制电压（分段单位 V）",
                      "# 下限 上限 kp ki 1/s kd s 参考 修正", "编辑行 [Enter]",
                      "载入文件 [ctrl+o]", "报警阈值", "通信中断判定 [周期] 3 [1, 100] 周期",
                      "电子秤不稳定判定 [s]"):
            assert words in text, (words, text)
        app.screen.query_one("#f-machine-gate_mm").value = "12"
        await pilot.pause(0.2)
        await pilot.press("ctrl+s")
        await _dialog_checks(app, pilot, ConfirmScreen, [
            "将 1 项更改应用到引擎？", "排肥口开度 L (machine.gate_mm): 10 → 12 mm",
            "应用 [y]", "取消 [n]"])
        await pilot.press("y")
        await wait_for(pilot, lambda: "引擎已应用：machine.gate_mm 10 → 12" in flat_text(app),
                       what="applied")


async def test_f4_monitoring_in_chinese_alarm_message_rendered_from_its_code():
    app = FertibenchApp(zh_link(), lang="zh")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f4")
        await screen_is(pilot, app, MonitoringScreen)
        await _settle(pilot, app)
        text = flat_text(app)
        for words in ("作业速度 4.02 km/h", "周期延迟 p50/99/max 0.4/1.8/3.1 ms",
                      "状态 时间 s 级别 代码 信息", "未确认 97.5 警告 ENGINE_LINK",
                      "ENGINE_LINK: 与引擎的连接已断开：未连接引擎（正在重连）；正在重试",
                      "报警 1 条未确认，0 条已确认", "设备：PLC正常 电子秤正常", "a 确认",
                      "┄ 目标 ━ 实际 [g/min]", "━ 电压 [V]"):
            assert words in text, (words, text)


@pytest.mark.parametrize(("key", "page"), PAGES)
async def test_page_in_english_nothing_is_cut(key, page):
    app = FertibenchApp(FakeLink(), lang="en")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press(key)
        await screen_is(pilot, app, page)
        await _settle(pilot, app)
        assert cut_texts(app.screen) == [], screen_text(app)
        text = flat_text(app)
        assert "F1 Auto" in text and "F2 Manual" in text and "F10 STOP" in text, text


async def test_switching_language_on_a_running_app_keeps_the_link():
    link = CountingLink()
    link.params["machine"]["motors"] = 3  # every preset reachable (see zh_link)
    app = FertibenchApp(link, lang="en")
    async with app.run_test(size=SIZE) as pilot:
        await screen_is(pilot, app, AutoScreen)
        await _settle(pilot, app)
        assert "F1 AUTO · rate follows the measured ground speed" in flat_text(app)
        await pilot.press("f2")  # F2 exists before the switch: it is recomposed too
        await screen_is(pilot, app, ManualScreen)
        await _settle(pilot, app)
        assert "Free rate [kg/h]" in flat_text(app)
        await pilot.press("f1")
        await screen_is(pilot, app, AutoScreen)
        status_calls = len(link.sent("status"))
        await app.switch_language("zh")
        await _settle(pilot, app)
        text = flat_text(app)
        assert "F1 自动控制 · 施肥量随实测作业速度调节" in text, text
        assert "目标施肥量 Q 300.0 kg/ha" in text and "F1 自动" in text, text
        assert latin_left(app) == [] and cut_texts(app.screen) == [], screen_text(app)
        # the same link, not restarted, no new connection, the state not re-read
        assert app.link is link and link.starts == 1 and link.connected
        assert len(link.sent("status")) == status_calls
        # the other pages follow: F2 and F3 (filled again from the mirrored state)
        await pilot.press("f2")
        await screen_is(pilot, app, ManualScreen)
        await _settle(pilot, app)
        text = flat_text(app)
        assert "自由排肥量 [kg/h] 0-1000 kg/h 启动" in text and "[2] 150 kg/h 可达" in text, text
        assert latin_left(app) == [] and cut_texts(app.screen) == [], screen_text(app)
        await pilot.press("f3")
        await screen_is(pilot, app, ParametersScreen)
        await _settle(pilot, app)
        assert "目标施肥量 Q [kg/ha] 300" in flat_text(app)
        await app.switch_language("en")
        await _settle(pilot, app)
        assert "Target rate Q [kg/ha] 300" in flat_text(app)
        assert "F3 Param" in flat_text(app) and link.starts == 1


async def test_palette_language_entry_switches(fake_link):
    from app.tui.palette import entries

    app = FertibenchApp(fake_link, lang="en")
    async with app.run_test(size=SIZE) as pilot:
        await screen_is(pilot, app, AutoScreen)
        names = {name: callback for name, _help, callback in entries(app)}
        assert "Page: Auto (F1)" in names and "Manual preset 200 kg/h" in names
        names["Language: 中文"]()
        await wait_for(pilot, lambda: "F1 自动控制" in flat_text(app), what="Chinese F1")
        zh_names = [name for name, _help, _cb in entries(app)]
        assert "页面：自动（F1）" in zh_names and "手动预设 200 kg/h" in zh_names
        assert "语言：English" in zh_names and "停止试验台（F10）" in zh_names


def test_status_bar_fits_80_columns_in_chinese_counting_cells():
    from rich.cells import cell_len

    from app.i18n import language
    from app.tui.state import BenchState
    from tests.app.tui.fakes import frozen_telemetry

    state = BenchState(connected=True, client_id=3, controller=3)
    frame = frozen_telemetry(frames=1)[0]
    state.update_telemetry({**frame, "mode": "procedure", "time_scale": "max",
                            "clock_held": True, "run_id": "constant-speed-20261212-081500-ab12"})
    state.status = {"simulated": True}
    with language("zh"):
        text = status_text(state, 80).plain
        assert cell_len(text) <= 80, text
        assert "试验程序" in text or "程序" in text, text
        assert "控制 本机" in text and "报警 1" in text, text
    state.connected = False
    state.connection_note = Msg("LOST, retry {attempt} in {retry_in_s:g} s", attempt=3,
                                retry_in_s=1.0)
    with language("zh"):
        assert "引擎已断开，第 3 次重试 1 s 后" in status_text(state, 120).plain
    assert "eng LOST, retry 3 in 1 s" in status_text(state, 120).plain


# -- dialogs ---------------------------------------------------------------------------


async def _dialog_checks(app: Any, pilot: Any, screen_type: type, words: list[str]) -> None:
    await screen_is(pilot, app, screen_type)
    await pilot.pause(0.1)
    assert cut_texts(app.screen) == [], screen_text(app)
    text = flat_text(app)
    for word in words:
        assert word in text, (word, text)


async def test_start_confirmation_and_quit_dialog_in_chinese():
    app = FertibenchApp(zh_link(mode="stop", controller=CLIENT_ID), lang="zh")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f2")
        await screen_is(pilot, app, ManualScreen)
        await _settle(pilot, app)
        await pilot.press("3")
        await _dialog_checks(app, pilot, ConfirmScreen, [
            "启动手动（预设 100 kg/h）？", "试验台将退出停止状态：排肥电机将转动。",
            "引擎将开始一次新试验。", "启动 [y]", "取消 [n]"])
        assert latin_left(app) == [], screen_text(app)
        await pilot.press("y")
        await wait_for(pilot, lambda: "正在运行预设 100 kg/h" in flat_text(app),
                       what="running")
        await pilot.press("ctrl+q")
        await _dialog_checks(app, pilot, QuitScreen, [
            "试验 12 正在进行（手动模式）。", "停止试验台 [s]", "保持运行 [l]", "取消 [c]"])
        assert latin_left(app) == [], screen_text(app)
        await pilot.press("c")


async def test_take_control_dialog_in_chinese():
    app = FertibenchApp(zh_link(controller=7), lang="zh")
    async with app.run_test(size=SIZE) as pilot:
        await screen_is(pilot, app, AutoScreen)
        await _settle(pilot, app)
        await pilot.press("ctrl+t")
        await _dialog_checks(app, pilot, ConfirmScreen, [
            "控制权在客户端 7手中。", "是否接管？对方将立即失去控制权。", "接管 [y]",
            "不接管 [n]"])
        await pilot.press("n")
        await wait_for(pilot, lambda: not isinstance(app.screen, ConfirmScreen))


@pytest.mark.parametrize("lang", ["zh", "en"])
async def test_other_dialogs_fit_in_both_languages(lang):
    zh = lang == "zh"
    link = zh_link() if zh else FakeLink()
    link.schedule_listing = {"live": 2, "kind": "predictive", "versions": [
        {"version": 2, "active": True, "created_at": "2026-12-12T08:15:00", "note": "robust",
         "diff": []}]}
    app = FertibenchApp(link, lang=lang)
    async with app.run_test(size=SIZE) as pilot:
        await screen_is(pilot, app, AutoScreen)
        await _settle(pilot, app)
        units = {"unit": "V", "kp": "V/(r/min)", "ki": "1/s × kp", "kd": "s × kp"}
        dialogs = [
            (PeopleScreen("Start the procedure", "Li", "urea"),
             ["操作员", "物料", "Enter 继续，Tab 切换输入框，Esc 取消"] if zh
             else ["Operator", "Material", "Escape to cancel"]),
            (SegmentEditScreen(0, {"low": 0.0, "high": 1.0, "kp": 0.1}, units),
             ["分段 1", "下限 [V]", "参考转速 [r/min（空：无）]", "确定", "取消"] if zh
             else ["Segment 1", "Low [V]", "Reference [r/min (blank: none)]"]),
            (PromptScreen("Load gain schedule (TOML from fertibench tune --out)"),
             ["载入增益调度表", "Enter 确认，Esc 取消"] if zh
             else ["Load gain schedule", "Enter to accept, Escape to cancel"]),
            (VersionPickScreen(link.schedule_listing),
             ["调度表版本（在用：2）", "v2 （在用）"] if zh
             else ["Schedule versions (live: 2)", "v2 (live)"]),
        ]
        for dialog, words in dialogs:
            app.push_screen(dialog)
            await _dialog_checks(app, pilot, type(dialog), words)
            app.pop_screen()
            await pilot.pause(0.1)


async def test_people_dialog_says_a_too_long_name_in_chinese():
    app = FertibenchApp(zh_link(), lang="zh")
    async with app.run_test(size=SIZE) as pilot:
        await screen_is(pilot, app, AutoScreen)
        app.push_screen(PeopleScreen("Start the procedure"))
        await screen_is(pilot, app, PeopleScreen)
        app.screen.query_one("#people-operator").value = "x" * 81
        await pilot.pause(0.2)
        error = str(app.screen.query_one("#people-error").render())
        # the rule is the engine's (person_text): its template is the engine helper's to
        # translate; the field's name is this dialog's
        assert error.startswith("操作员"), error
        assert render(Msg("{name} is required", name="操作员")) == "操作员 为必填项"


async def test_command_palette_in_chinese_textuals_own_entries_too():
    app = FertibenchApp(zh_link(), lang="zh")
    async with app.run_test(size=SIZE) as pilot:
        await screen_is(pilot, app, AutoScreen)
        await pilot.press("ctrl+p")
        await wait_for(pilot, lambda: "页面：自动（F1）" in flat_text(app), what="palette")
        assert "搜索命令…" in flat_text(app)
        assert latin_left(app) == [] and cut_texts(app.screen) == [], screen_text(app)
        names = {c.title: c.help for c in app.get_system_commands(app.screen)}
        assert names["截图"] == "将当前屏幕保存为 SVG 截图" and names["按键"]
        # no theme picker (theme names are no technician's words) and no quit that skips
        # the question about an active run (the bench's own Quit asks)
        assert "主题" not in names and "退出" not in names
        await pilot.press(*"语言")
        await wait_for(pilot, lambda: "语言：English" in flat_text(app), what="language entry")
        await pilot.press("escape")


async def test_start_confirmation_take_over_and_quit_dialogs_fit_in_english():
    app = FertibenchApp(FakeLink(mode="stop", controller=7), lang="en")
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f2")
        await screen_is(pilot, app, ManualScreen)
        await _settle(pilot, app)
        await pilot.press("3")
        await _dialog_checks(app, pilot, ConfirmScreen, [
            "Start manual preset 100 kg/h?", "The engine starts a new run.", "Start [y]",
            "Cancel [n]"])
        await pilot.press("y")
        await wait_for(pilot, lambda: "Control is held by" in flat_text(app), what="take over")
        await _dialog_checks(app, pilot, ConfirmScreen, [
            "Control is held by client 7.", "Take over [y]", "Leave it [n]"])
        await pilot.press("y")
        await wait_for(pilot, lambda: "running preset 100 kg/h" in flat_text(app),
                       what="running")
        await pilot.press("ctrl+q")
        await _dialog_checks(app, pilot, QuitScreen, [
            "Run 12 is active (mode MANUAL).", "Stop bench [s]", "Leave running [l]"])
        await pilot.press("c")
