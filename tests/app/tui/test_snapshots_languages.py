"""Every page of the HMI at 80x24 in both languages: snapshots (SVG), and the checks a
snapshot cannot make by itself -- nothing cut (CJK characters are two cells wide) and,
in Chinese, no text left in English.

The Chinese runs are set up as over SSH on a Chinese desktop: ``TERM=xterm-256color``,
``LANG=zh_CN.UTF-8`` and no ``--lang``, so the language comes from the environment
(:func:`app.i18n.resolve_language`). Update the SVGs after an intended change with
``pytest --snapshot-update``.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from typing import Any

import pytest
from textual.widgets import Input

from app.i18n import resolve_language
from app.tui.app import FertibenchApp
from app.tui.procedures.weigh_form import WeighFormScreen
from control.text import Msg
from tests.app.tui.fakes import FakeLink
from tests.app.tui.i18n_checks import cut_texts, screen_lines, untranslated
from tests.app.tui.procedure_fakes import (
    EXPECTED_G,
    POINT_KEY,
    WEIGHT_AWAITED,
    ProcedureFakeLink,
    procedure_info,
    run_what,
)

SIZE = (80, 24)
LANGS = ("en", "zh")


async def _settle(pilot: Any) -> None:
    await pilot.pause()
    await pilot.pause(0.1)  # check_target workers, the manual page's debounce
    await pilot.pause()
    for field in pilot.app.screen.query(Input):  # a steady cursor: deterministic SVGs
        field.cursor_blink = False


def _keys(*keys: str) -> Callable[[Any], Awaitable[None]]:
    async def run_before(pilot: Any) -> None:
        await _settle(pilot)
        if keys:
            await pilot.press(*keys)
            await _settle(pilot)

    return run_before


async def _procedures_running(pilot: Any) -> None:
    await _settle(pilot)
    weighed_g = 118.0
    pilot.app.procedures.add_point(POINT_KEY, 1, {
        "type": "constant_speed", "speed_kmh": 3.0, "target_g_min": 719.0,
        "weighed_g": weighed_g, "expected_g": EXPECTED_G,
        "theta_pct": 100.0 * (1.0 - abs(weighed_g - EXPECTED_G) / EXPECTED_G),
        "weight_source": "typed"})
    await pilot.press("f5")
    pilot.app.refresh_screen()
    await _settle(pilot)


async def _weigh_form(pilot: Any) -> None:
    await _settle(pilot)
    await pilot.press("f5")
    await _settle(pilot)
    assert isinstance(pilot.app.screen, WeighFormScreen)
    pilot.app.screen.query_one("#weigh-value", Input).value = "118"
    await _settle(pilot)


def _running_link() -> ProcedureFakeLink:
    step = Msg("{what}: catching", what=run_what(2, 2, 2))  # the engine's, with its code
    return ProcedureFakeLink(info=procedure_info(None, step=step, countdown_s=6.5,
                                                 points_done=1, points_total=2))


#: page -> (the link, what to do before the picture)
PAGES: dict[str, tuple[Callable[[], Any], Callable[[Any], Awaitable[None]]]] = {
    "auto": (FakeLink, _keys()),
    "manual": (FakeLink, _keys("f2")),
    "parameters": (FakeLink, _keys("f3")),
    "monitoring": (FakeLink, _keys("f4")),
    "procedures": (FakeLink, _keys("f5")),
    "procedures_running": (_running_link, _procedures_running),
    "weigh_form": (lambda: ProcedureFakeLink(WEIGHT_AWAITED), _weigh_form),
    "quit_dialog": (FakeLink, _keys("ctrl+q")),
    "palette": (FakeLink, _keys("ctrl+p")),
}


def _app(lang: str, page: str, monkeypatch: pytest.MonkeyPatch) -> FertibenchApp:
    if lang == "zh":  # as over SSH from a Chinese desktop: the language from LANG
        monkeypatch.setenv("TERM", "xterm-256color")
        monkeypatch.setenv("LANG", "zh_CN.UTF-8")
        monkeypatch.delenv("LC_ALL", raising=False)
        monkeypatch.delenv("LC_MESSAGES", raising=False)
        chosen = resolve_language()
        assert chosen == "zh"
    else:
        chosen = "en"
    return FertibenchApp(PAGES[page][0](), lang=chosen)


#: The palette is checked below (nothing cut, all Chinese) but not pictured: its list
#: fills in asynchronously, so a picture of it depends on the machine's load.
SNAPSHOTS = sorted(set(PAGES) - {"palette"})


@pytest.mark.parametrize("page", SNAPSHOTS)
@pytest.mark.parametrize("lang", LANGS)
def test_snapshot_page_in_each_language(snap_compare, monkeypatch, lang, page):
    assert snap_compare(_app(lang, page, monkeypatch), terminal_size=SIZE,
                        run_before=PAGES[page][1])


@pytest.mark.parametrize("page", sorted(PAGES))
@pytest.mark.parametrize("lang", LANGS)
async def test_nothing_is_cut_and_chinese_is_all_chinese(monkeypatch, lang, page):
    app = _app(lang, page, monkeypatch)
    async with app.run_test(size=SIZE) as pilot:
        await PAGES[page][1](pilot)
        assert not cut_texts(app.screen), cut_texts(app.screen)
        if lang == "zh":
            lines = screen_lines(app)
            assert not untranslated(lines), (untranslated(lines), "\n".join(lines))


async def test_f1_is_auto_and_f2_manual_with_the_four_presets_in_chinese(monkeypatch):
    app = _app("zh", "auto", monkeypatch)
    async with app.run_test(size=SIZE) as pilot:
        await _settle(pilot)
        text = "\n".join(screen_lines(app))
        assert "自动" in text
        await pilot.press("f2")
        await _settle(pilot)
        text = "\n".join(screen_lines(app))
        assert "手动" in text
        for preset in ("200", "150", "100", "50"):
            assert preset in text
