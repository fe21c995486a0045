"""Common frame of the PLC-page screens: status bar on top, body, footer with the keys.

The F-keys live here (not on the app) so the footer lists them first and a modal dialog
does not switch pages under itself; F10 STOP is bound again on the app (priority, also
inside dialogs), so it stops from anywhere, even while an ``Input`` has focus.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.css.query import NoMatches
from textual.screen import Screen
from textual.widgets import Footer

from app.i18n import N_
from app.tui.i18n import TranslatedBindings
from app.tui.state import BenchState
from app.tui.widgets import StatusBar

if TYPE_CHECKING:
    from app.tui.app import FertibenchApp

PAGE_BINDINGS: list[BindingType] = [
    Binding("f1", "app.switch_mode('auto')", N_("Auto"), key_display="F1", priority=True),
    Binding("f2", "app.switch_mode('manual')", N_("Manual"), key_display="F2", priority=True),
    Binding("f3", "app.switch_mode('parameters')", N_("Param"), key_display="F3",
            priority=True),
    Binding("f4", "app.switch_mode('monitoring')", N_("Monitor"), key_display="F4",
            priority=True),
    Binding("f10", "app.stop_bench", N_("STOP"), key_display="F10", priority=True),
]


class BenchScreen(TranslatedBindings, Screen[None]):
    """Base of the four pages; subclasses implement ``compose_body`` and ``show_body``."""

    BINDINGS = PAGE_BINDINGS
    PAGE = ""
    #: The widget (CSS selector) that has the focus whenever the page is shown; ``None``:
    #: no widget, so the page's keys (presets 1-4, Rate +/-) act at once. A page never
    #: comes back with the focus left in a field from earlier (typing into "Motor count"
    #: while meaning the gate); Tab then starts from the top.
    HOME_FOCUS: str | None = None
    AUTO_FOCUS = None  # the first show goes through on_screen_resume too
    ready = False
    """True once the page's widgets are mounted (it may be redrawn from then on)."""

    @property
    def bench(self) -> FertibenchApp:
        """The app, typed (it holds the link and the state)."""
        return cast("FertibenchApp", self.app)

    def compose(self) -> ComposeResult:
        yield StatusBar(id="status-bar")
        yield from self.compose_body()
        yield Footer(compact=True)

    def compose_body(self) -> ComposeResult:
        yield from ()

    def on_mount(self) -> None:
        self.ready = True
        self.show_state(self.bench.state)

    def on_screen_resume(self) -> None:
        self.focus_home()
        self.show_state(self.bench.state)

    def focus_home(self) -> None:
        """Put the focus where the page starts (:attr:`HOME_FOCUS`)."""
        if self.HOME_FOCUS is None:
            self.set_focus(None)
            return
        try:
            self.query_one(self.HOME_FOCUS).focus()
        except NoMatches:
            self.set_focus(None)

    def on_unmount(self) -> None:
        self.ready = False

    def show_state(self, state: BenchState) -> None:
        """Redraw from ``state`` (called at most ~10 times a second)."""
        try:
            self.query_one(StatusBar).show(state)
            self.show_body(state)
        except NoMatches:  # the page is being taken down (closing): nothing to draw
            self.ready = False

    def show_body(self, state: BenchState) -> None:
        """Redraw the page's own widgets."""

    def params_changed(self, state: BenchState) -> None:
        """The engine's parameters were (re)read; pages that show them refresh."""
