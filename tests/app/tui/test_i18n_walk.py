"""What a walk of the HMI in Chinese at 80x24 (tmux, a real engine) found left in English,
kept translated: the end of a run's toast, the keys of Textual's own widgets."""

from __future__ import annotations

from textual.widgets import Select

from app.tui.app import FertibenchApp
from tests.app.tui.fakes import FakeLink
from tests.app.tui.i18n_checks import screen_lines


async def test_a_run_ends_toast_names_its_status_in_the_clients_language():
    link = FakeLink()
    app = FertibenchApp(link, lang="zh")
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause()
        link.event("run_ended", {"run_id": "auto-1", "status": "aborted"})
        await pilot.pause(0.2)
        texts = [str(n.message) for n in app._notifications]
        assert any(t == "试验 auto-1 结束：已中止" for t in texts), texts


async def test_an_open_menus_key_is_translated_in_the_footer():
    app = FertibenchApp(FakeLink(), lang="zh")
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.pause(0.2)
        await pilot.press("f5")
        await pilot.pause(0.3)
        select = app.screen.query(Select).first()
        select.focus()
        await pilot.pause()
        await pilot.press("enter")  # the menu opens: its overlay has the focus
        await pilot.pause(0.3)
        footer = screen_lines(app)[-1]
        assert "esc 关闭" in footer and "Dismiss" not in footer, footer
