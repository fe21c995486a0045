"""Command palette (Ctrl+P): every page and operation of the HMI, searchable by name."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from functools import partial
from typing import TYPE_CHECKING, cast

from textual.command import DiscoveryHit, Hit, Hits, Provider

from app.i18n import LANGUAGES, current_language
from control.rates import MANUAL_PRESETS_KG_H

if TYPE_CHECKING:
    from app.tui.app import FertibenchApp

PRESETS_KG_H = tuple(int(p) for p in MANUAL_PRESETS_KG_H)  # the engine's, as keys


def entries(app: FertibenchApp) -> Iterator[tuple[str, str, Callable[[], object]]]:
    """``(name, help, callback)`` of every palette entry: words a technician reads, no
    command or configuration key names."""
    for mode, key, label in (("auto", "F1", "Auto"), ("manual", "F2", "Manual"),
                             ("parameters", "F3", "Parameters"),
                             ("monitoring", "F4", "Monitoring"),
                             ("procedures", "F5", "Procedures")):
        yield (f"Page: {label} ({key})", f"show the {label} page",
               partial(app.switch_mode, mode))
    yield ("STOP the bench (F10)", "every output to the safe state: the motors stop",
           app.action_stop_bench)
    for kg_h in PRESETS_KG_H:
        yield (f"Manual preset {kg_h} kg/h", "start manual at a preset rate (checked first)",
               partial(_start_preset, app, kg_h))
    yield ("Start auto (rate follows ground speed)",
           "the rate follows the ground speed of the wheel sensors", lambda: app.run_flow(app.start_auto(), "auto"))
    yield ("Rate bump +", "target rate up one step (the rate step % on F3)",
           lambda: app.run_flow(app.bump_rate(+1), "bump_rate"))
    yield ("Rate bump -", "target rate down one step (the rate step % on F3)",
           lambda: app.run_flow(app.bump_rate(-1), "bump_rate"))
    yield ("Procedure: start the chosen procedure", "Procedures page (F5), then ^s",
           partial(_on_procedures, app, "start"))
    yield ("Procedure: abort", "the motor stops; completed points are kept",
           partial(_on_procedures, app, "abort"))
    yield ("Procedure: resume a run", "continue an aborted run at its first missing point",
           partial(_on_procedures, app, "resume"))
    yield ("Procedure: answer the awaited input", "weigh form / step confirmation",
           partial(_on_procedures, app, "answer"))
    yield ("Procedure: report (HTML)", "report of the current/last procedure run",
           partial(_on_procedures, app, "report"))
    yield ("Acknowledge all alarms", "mark every open alarm as seen",
           lambda: app.run_flow(app.acknowledge_all(), "ack_alarm"))
    yield ("Take control (Ctrl+T)", "control commands need it; offers to take over",
           app.action_take_control)
    yield ("Quit (Ctrl+Q)", "close the TUI; asks about an active run", app.action_quit)
    for code, (_locale, name, _tag) in LANGUAGES.items():
        if code != current_language():
            yield (f"Language: {name}", "the HMI in this language (the engine and the run "
                   "go on)", partial(_switch_language, app, code))


class BenchCommands(Provider):
    """The HMI's actions: pages (F1-F5), STOP (F10), runs, alarms, control."""

    def _commands(self) -> Iterator[tuple[str, str, Callable[[], object]]]:
        return entries(cast("FertibenchApp", self.app))

    async def discover(self) -> Hits:
        for name, help_text, callback in self._commands():
            yield DiscoveryHit(name, callback, help=help_text)

    async def search(self, query: str) -> Hits:
        matcher = self.matcher(query)
        for name, help_text, callback in self._commands():
            score = matcher.match(name)
            if score > 0:
                yield Hit(score, matcher.highlight(name), callback, help=help_text)


def _start_preset(app: FertibenchApp, kg_h: int) -> None:
    app.run_flow(app.start_manual("preset", kg_h, f"preset {kg_h} kg/h"), "set_mode")


def _switch_language(app: FertibenchApp, code: str) -> None:
    app.run_flow(app.switch_language(code), "language")


def _on_procedures(app: FertibenchApp, action: str) -> None:
    """Show the Procedures page and run one of its actions there."""
    from app.tui.procedures.screen import ProceduresScreen

    app.switch_mode("procedures")

    def run() -> None:
        screen = app.screen
        if isinstance(screen, ProceduresScreen):
            getattr(screen, f"action_{action}")()

    app.call_after_refresh(run)
