"""``FertibenchApp``: the bench HMI, a pure client of the engine.

The engine link is injected (``FertibenchApp(link)``): ``EngineLink`` for a real engine,
a fake in tests. The app keeps a ``BenchState`` mirror fed by the link's messages and
redraws the visible page from it (telemetry arrives at most ~10 times a second); all
state lives in the engine. Pages are Textual modes switched with F1-F4 like the PLC's
tabs, F5 the bench procedures (bound here, on the app); F10 is STOP from anywhere; Ctrl+Q closes (asking what to do with an active run);
Ctrl+P opens the command palette with the same actions.
"""

from __future__ import annotations

import logging
from collections.abc import Coroutine, Iterable
from pathlib import Path
from typing import Any, ClassVar

from textual import events
from textual.app import App, ScreenStackError, SystemCommand
from textual.binding import Binding
from textual.command import CommandPalette
from textual.screen import ModalScreen, Screen

from app.engine.ipc import EngineError, EngineTimeout, EngineUnavailable
from app.i18n import N_, _, field, language_name, render, set_language
from app.tui.i18n import TranslatedBindings, recompose_all, translate_bindings
from app.tui.link import (
    EngineConnectionLost,
    EngineConnectionRestored,
    EngineEvent,
    Link,
    TelemetryUpdated,
)
from app.tui.operations import Operations
from app.tui.palette import BenchCommands
from app.tui.procedures.model import ProcedureTracker
from app.tui.procedures.options import word
from app.tui.procedures.screen import ProceduresScreen
from app.tui.screens.auto import AutoScreen
from app.tui.screens.base import BenchScreen
from app.tui.screens.manual import ManualScreen
from app.tui.screens.monitoring import MonitoringScreen
from app.tui.screens.parameters import ParametersScreen
from app.tui.state import BenchState
from control.text import Msg

log = logging.getLogger(__name__)

PAGES = {"auto": N_("Auto"), "manual": N_("Manual"), "parameters": N_("Parameters"),
         "monitoring": N_("Monitoring"), "procedures": N_("Procedures")}

#: Textual's own palette entries (title, help), marked here for the catalog: shown in the
#: current language by :meth:`FertibenchApp.get_system_commands`.
SYSTEM_COMMAND_TEXTS = (
    N_("Theme"), N_("Change the current theme"),
    N_("Quit"), N_("Quit the application as soon as possible"),
    N_("Keys"), N_("Hide the keys and widget help panel"),
    N_("Show help for the focused widget and a summary of available keys"),
    N_("Minimize"), N_("Minimize the widget and restore to normal size"),
    N_("Maximize"), N_("Maximize the focused widget"),
    N_("Screenshot"), N_("Save an SVG 'screenshot' of the current screen"),
    N_("Search for commands…"),
    # keys of Textual's own widgets the footer shows (translated when they get the focus)
    N_("Dismiss menu"), N_("Exit the command palette"),
)


class FertibenchApp(Operations, App[None]):
    """The HMI. ``link``: the engine link (see :class:`app.tui.link.Link`)."""

    CSS_PATH = Path(__file__).with_name("fertibench.tcss")  # absolute: subclasses elsewhere
    TITLE = "fertibench"
    MODES: ClassVar[dict[str, Any]] = {
        "auto": AutoScreen,
        "manual": ManualScreen,
        "parameters": ParametersScreen,
        "monitoring": MonitoringScreen,
        "procedures": ProceduresScreen,
    }
    DEFAULT_MODE = "auto"
    COMMANDS = App.COMMANDS | {BenchCommands}
    BINDINGS = [
        Binding("f10", "stop_bench", N_("STOP"), priority=True, show=False),
        Binding("f5", "show_procedures", N_("Proc"), key_display="F5", priority=True),
        # the palette key, described shortly so the footer fits F1-F5 in 80 columns
        Binding("ctrl+p", "command_palette", N_("cmds"), show=False, priority=True,
                tooltip=N_("Open the command palette")),
        Binding("ctrl+q", "quit", N_("Quit"), priority=True),
        Binding("ctrl+t", "take_control", N_("Take control"), show=False),
    ]

    def __init__(self, link: Link, lang: str | None = None) -> None:
        """``lang``: the client's language (``None``: the process's, see
        :mod:`app.i18n`); switchable later with :meth:`switch_language`."""
        if lang is not None:
            set_language(lang)
        super().__init__()
        translate_bindings(self)
        self.link = link
        self.state = BenchState()
        self.procedures = ProcedureTracker()
        self._ever_connected = False
        self._last_draw_error: str | None = None

    # -- the palette's own entries, in the client's language -----------------------------

    def get_system_commands(self, screen: Screen[Any]) -> Iterable[SystemCommand]:
        """Textual's palette entries, translated; without its theme picker (theme names
        are not words a technician reads, and the bench's colours are fixed) and its
        "Quit as soon as possible" (our Quit asks about an active run first)."""
        for command in super().get_system_commands(screen):
            if command.callback in (self.action_change_theme, self.action_quit):
                continue
            yield command._replace(title=_(command.title), help=_(command.help))

    def on_descendant_focus(self, event: events.DescendantFocus) -> None:
        """Keys of Textual's own widgets (a Select's open menu: "esc Dismiss menu") in the
        client's language, like ours: the footer shows the focused widget's keys."""
        for node in event.widget.ancestors_with_self:
            if not isinstance(node, TranslatedBindings | App):
                translate_bindings(node)
        try:
            self.refresh_bindings()
        except ScreenStackError:  # a focus event arriving while the app closes
            pass

    def action_command_palette(self) -> None:
        """The palette with its prompt in the client's language."""
        if self.use_command_palette and not CommandPalette.is_open(self):  # type: ignore[arg-type]
            self.push_screen(CommandPalette(placeholder=_("Search for commands…"),
                                            id="--command-palette"))

    # -- lifecycle -----------------------------------------------------------------------

    def notify(self, message: str, *, title: str = "", severity: Any = "information",
               timeout: float | None = None, markup: bool = True) -> None:
        """Toasts that do not pile over the readouts or a dialog: over a dialog (the
        weigh form, a confirmation) only errors (a stop-class alarm, a failed command):
        information and warnings are on the page's message line and in the alarm list
        already, and a toast covered the form's expected mass; information for 3 s."""
        try:
            over_dialog = isinstance(self.screen, ModalScreen)
        except ScreenStackError:  # an engine event arriving while the app closes
            return
        if severity != "error" and over_dialog:
            return
        if severity == "information":
            timeout = 3.0 if timeout is None else timeout
        super().notify(message, title=title, severity=severity, timeout=timeout,
                       markup=markup)

    def on_mount(self) -> None:
        self.link.start(self)

    def on_unmount(self) -> None:
        self.link.stop()

    def refresh_screen(self) -> None:
        """Redraw the visible page from the state (no-op under a dialog)."""
        try:
            screen = self.screen
        except ScreenStackError:  # closing: the pages are already gone
            return
        if isinstance(screen, BenchScreen) and screen.ready:
            try:
                screen.show_state(self.state)
            except Exception as exc:  # a drawing bug must not take the HMI (and STOP) down
                log.exception("redrawing %s failed", type(screen).__name__)
                message = f"{type(exc).__name__}: {exc}"
                if message != self._last_draw_error:
                    self._last_draw_error = message
                    page = PAGES.get(screen.PAGE, screen.PAGE)
                    self.report_error(_("drawing the {page} page").format(page=_(page)),
                                      message, code="UI")

    def _params_changed(self) -> None:
        for mode in PAGES:
            for screen in self._screen_stacks.get(mode, []):
                if isinstance(screen, BenchScreen) and screen.ready:
                    screen.params_changed(self.state)

    async def refresh_engine_info(self) -> None:
        """Re-read status, parameters and the session (after (re)connecting)."""
        try:
            status = await self.link.call("status")
            params = await self.link.call("get_params")
            session = await self.link.call("session")
        except (EngineError, EngineUnavailable, EngineTimeout) as exc:
            log.warning("reading the engine's state failed: %s", exc)
            return
        self.state.apply_status(status)
        self.state.params = params
        self.state.apply_session(session)
        self.procedures.apply_status(status.get("procedure"), status.get("last_procedure"))
        self._params_changed()
        if self.procedures.active:
            self._show_running_procedure()
        self.refresh_screen()

    def _show_running_procedure(self) -> None:
        """Attached while a procedure runs (after an SSH drop): open F5 on it, where its
        input dialog (a weigh form waiting) opens by itself, instead of F1."""
        if self.current_mode == "procedures" or isinstance(self.screen, ModalScreen):
            return
        # No notification: the page says it, and a toast would cover its readouts.
        self.switch_mode("procedures")

    async def refresh_params(self) -> None:
        """Re-read the parameters (after ``params_changed``)."""
        params = await self.command("get_params")
        if params is not None:
            self.state.params = params
            self._params_changed()

    # -- link messages -------------------------------------------------------------------

    def on_telemetry_updated(self, message: TelemetryUpdated) -> None:
        self.state.update_telemetry(message.data)  # every snapshot feeds the trends
        self.procedures.update_telemetry(message.data.get("procedure"))
        if message.seq >= self.link.latest_seq:  # a newer one queued: latest wins, skip
            self.refresh_screen()

    def on_engine_event(self, message: EngineEvent) -> None:
        name, data = message.name, message.data
        self.state.apply_event(name, data)
        notice = self.procedures.apply_event(name, data)
        if notice is not None:
            self.notify(notice[0], title=_("Procedure"), severity=notice[1], markup=False)
        if name == "alarm":
            self.notify(f"{data.get('code', '?')}: {field(data, 'message')}",
                        title=_("ALARM"),
                        severity="error" if data.get("severity") == "stop" else "warning",
                        markup=False, timeout=8)
        elif name == "params_changed":
            self.run_flow(self.refresh_params(), "get_params")
        elif name == "control_changed":
            me = self.state.client_id
            if me is not None and data.get("previous") == me and data.get("controller") != me:
                self.notify(_("control taken over by {holder}").format(
                    holder=self.state.control_text), severity="warning")
        elif name == "comms_restored":
            self.notify(_("device communication restored"), title=_("ENGINE"))
        elif name == "run_ended":
            self.notify(_("run {run_id} ended: {status}").format(
                run_id=data.get("run_id"), status=word(field(data, "status"))), title=_("Run"))
        elif name == "events_dropped":
            self.notify(_("{count} engine events were dropped (slow UI)").format(
                count=data.get("count")), severity="warning")
        self.refresh_screen()

    def on_engine_connection_lost(self, message: EngineConnectionLost) -> None:
        was_connected = self.state.connected
        self.state.connected = False
        self.state.client_id = None
        self.state.controller = None
        # Msg: rendered where drawn, in the language the HMI has then
        self.state.connection_note = (
            Msg("LOST") if message.attempt == 0 else
            Msg("LOST, retry {attempt} in {retry_in_s:g} s", attempt=message.attempt,
                retry_in_s=message.retry_in_s))
        if was_connected or (message.attempt == 1 and not self._ever_connected):
            text = Msg("connection to the engine lost: {reason}; retrying",
                       reason=message.reason)
            self.state.add_ui_alarm("ENGINE_LINK", text, severity="stop")
            self.notify(render(text), title=_("ENGINE"), severity="error", markup=False,
                        timeout=8)
        self.refresh_screen()

    def on_engine_connection_restored(self, message: EngineConnectionRestored) -> None:
        self.state.connected = True
        self.state.connection_note = Msg("ok")
        if self._ever_connected:
            self.notify(_("connection to the engine restored"), title=_("ENGINE"))
        self._ever_connected = True
        self.run_flow(self.refresh_engine_info(), "status")
        self.refresh_screen()

    # -- actions (keys and palette) ------------------------------------------------------

    def action_stop_bench(self) -> None:
        self.run_flow(self.stop_bench(), "STOP")

    async def action_quit(self) -> None:
        self.run_flow(self.quit_flow(), "quit")

    def action_show_procedures(self) -> None:
        """F5 (on the app, so every page has it; not under a dialog)."""
        if not isinstance(self.screen, ModalScreen):
            self.switch_mode("procedures")

    async def switch_language(self, lang: str) -> None:
        """Show the HMI in ``lang`` from now on: every page recomposed and redrawn from
        the mirrored state; the engine and the run are not touched."""
        set_language(lang)
        await recompose_all(self)
        for mode in PAGES:
            for screen in self._screen_stacks.get(mode, []):
                if isinstance(screen, BenchScreen) and screen.ready:
                    screen.params_changed(self.state)
        self.refresh_screen()
        self.notify(_("Language: {name}").format(name=language_name()), timeout=3)

    def action_take_control(self) -> None:
        self.run_flow(self.take_control(), "take_control")

    def run_flow(self, coro: Coroutine[Any, Any, Any], what: str) -> None:
        """Run an operation coroutine in a worker (the UI never waits on the engine); an
        unexpected exception is logged and reported as a ``UI`` alarm, not a traceback."""

        async def guarded() -> None:
            try:
                await coro
            except Exception as exc:
                log.exception("%s failed", what)
                self.report_error(what, f"{type(exc).__name__}: {exc}", code="UI")

        self.run_worker(guarded(), group="commands")
