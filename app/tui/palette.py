"""Command palette (Ctrl+P): every page and operation of the HMI, searchable by name
(names and help in the current language; the language entry names the other language
in its own script, so it can be found whatever the HMI shows)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from functools import partial
from typing import TYPE_CHECKING, cast

from textual.command import DiscoveryHit, Hit, Hits, Provider

from app.i18n import LANGUAGES, N_, _, current_language
from control.rates import MANUAL_PRESETS_KG_H

if TYPE_CHECKING:
    from app.tui.app import FertibenchApp

PRESETS_KG_H = tuple(int(p) for p in MANUAL_PRESETS_KG_H)  # the engine's, as keys

#: The pages: (mode, key, label, palette name, help), texts in English (marked).
PAGE_ENTRIES = (
    ("auto", "F1", N_("Auto"), N_("Page: Auto ({key})"), N_("show the Auto page")),
    ("manual", "F2", N_("Manual"), N_("Page: Manual ({key})"), N_("show the Manual page")),
    ("parameters", "F3", N_("Parameters"), N_("Page: Parameters ({key})"),
     N_("show the Parameters page")),
    ("monitoring", "F4", N_("Monitoring"), N_("Page: Monitoring ({key})"),
     N_("show the Monitoring page")),
    ("procedures", "F5", N_("Procedures"), N_("Page: Procedures ({key})"),
     N_("show the Procedures page")),
)


def entries(app: FertibenchApp) -> Iterator[tuple[str, str, Callable[[], object]]]:
    """``(name, help, callback)`` of every palette entry: words a technician reads, no
    command or configuration key names."""
    for mode, key, _label, name, help_text in PAGE_ENTRIES:
        yield (_(name).format(key=key), _(help_text), partial(app.switch_mode, mode))
    yield (_("STOP the bench (F10)"), _("every output to the safe state: the motors stop"),
           app.action_stop_bench)
    for kg_h in PRESETS_KG_H:
        yield (_("Manual preset {kg_h} kg/h").format(kg_h=kg_h),
               _("start manual at a preset rate (checked first)"),
               partial(_start_preset, app, kg_h))
    yield (_("Start auto (rate follows ground speed)"),
           _("the rate follows the ground speed of the wheel sensors"),
           lambda: app.run_flow(app.start_auto(), "auto"))
    yield (_("Rate bump +"), _("target rate up one step (the rate step % on F3)"),
           lambda: app.run_flow(app.bump_rate(+1), "bump_rate"))
    yield (_("Rate bump -"), _("target rate down one step (the rate step % on F3)"),
           lambda: app.run_flow(app.bump_rate(-1), "bump_rate"))
    yield (_("Procedure: start the chosen procedure"), _("Procedures page (F5), then ^s"),
           partial(_on_procedures, app, "start"))
    yield (_("Procedure: abort"), _("the motor stops; completed points are kept"),
           partial(_on_procedures, app, "abort"))
    yield (_("Procedure: resume a run"),
           _("continue an aborted run at its first missing point"),
           partial(_on_procedures, app, "resume"))
    yield (_("Procedure: answer the awaited input"), _("weigh form / step confirmation"),
           partial(_on_procedures, app, "answer"))
    yield (_("Procedure: report (HTML)"), _("report of the current/last procedure run"),
           partial(_on_procedures, app, "report"))
    yield (_("Acknowledge all alarms"), _("mark every open alarm as seen"),
           lambda: app.run_flow(app.acknowledge_all(), "ack_alarm"))
    yield (_("Take control (Ctrl+T)"), _("control commands need it; offers to take over"),
           app.action_take_control)
    yield (_("Quit (Ctrl+Q)"), _("close the TUI; asks about an active run"),
           app.action_quit)
    for code, (_locale, name, _tag) in LANGUAGES.items():
        if code != current_language():
            # "Language: 中文" in English, "语言：English" in Chinese: the target
            # language's own name, so the entry reads right for who switches to it
            yield (_("Language: {name}").format(name=name),
                   _("the HMI in this language (the engine and the run go on)"),
                   partial(_switch_language, app, code))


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
    app.run_flow(app.start_manual("preset", kg_h, _("preset {kg_h} kg/h").format(kg_h=kg_h)),
                 "set_mode")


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
