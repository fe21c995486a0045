"""Stored schedule versions on the Parameters page (ctrl+v): pick one, see its diff
against the schedule that runs, make it live after confirmation.

The list and the activation go through the engine (``schedule_versions``,
``schedule_activate``): the TUI never opens the engine's store.
"""

from __future__ import annotations

from typing import Any

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import OptionList
from textual.widgets.option_list import Option

from app.i18n import N_, _
from app.tui.i18n import TranslatedBindings
from app.tui.widgets import PlainLabel


def diff_lines(diff: list[dict[str, Any]]) -> list[str]:
    """One line per changed field: ``4-5 V kp 0.292 -> 0.2115``."""
    if not diff:
        return [_("no change against the schedule that runs")]
    return [f"{row['segment']} {row['field']} {_num(row['old'])} -> {_num(row['new'])}"
            for row in diff]


def _num(x: Any) -> str:
    return "-" if x is None else (f"{x:.4g}" if isinstance(x, float) else str(x))


class VersionPickScreen(TranslatedBindings, ModalScreen[int | None]):
    """Pick a stored schedule version (newest first); returns its number or None."""

    BINDINGS = [Binding("escape", "cancel", N_("Cancel"), show=False)]

    def __init__(self, listing: dict[str, Any]) -> None:
        super().__init__(classes="dialog")
        self.listing = listing

    def compose(self) -> ComposeResult:
        versions = self.listing.get("versions") or []
        live = self.listing.get("live")
        with Vertical(classes="dialog-box"):
            yield PlainLabel(_("Schedule versions (live: {live}) - Enter shows the diff, "
                               "Esc closes").format(live=live or _("built-in")),
                             classes="dialog-title")
            if not versions:
                yield PlainLabel(_("no stored versions: fertibench tune --method robust "
                                   "--save"), classes="hint")
            live_mark = " " + _("(live)")
            yield OptionList(*[Option(f"v{v['version']}{live_mark if v['active'] else ''}"
                                      f"  {v['created_at'][:16]}  {v['note']}",
                                      id=str(v["version"])) for v in versions],
                             id="version-list")

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        event.stop()
        self.dismiss(int(event.option.id or 0) or None)

    def action_cancel(self) -> None:
        self.dismiss(None)
