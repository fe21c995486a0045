"""The HMI's language: key descriptions in the client's language, and the switch.

Texts on the pages are translated where they are composed or drawn (``_()`` at compose
time, :func:`app.i18n.field` for what the engine sends with a code). Key bindings are
class attributes written in English (marked with ``N_``): :func:`translate_bindings`
gives an instance its keys in the current language (every class with ``BINDINGS``
derives from :class:`TranslatedBindings`).

Switching (palette: "Language: 中文 / English") sets the process's language and
recomposes every page that exists, then redraws it from the state the app mirrors. The
engine is not involved: it sends codes and arguments, the client renders them, so two
technicians attached in two languages both read theirs. A value typed into a field and
not yet sent is redrawn empty (the pages hold nothing else: the state is the engine's).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from textual.binding import BindingsMap
from textual.dom import DOMNode

from app.i18n import _

if TYPE_CHECKING:
    from textual.app import App


def translate_bindings(node: DOMNode) -> None:
    """``node``'s key bindings with their descriptions and tooltips in the current
    language (from its class's English ones, so it can be done again after a switch)."""
    source = type(node)._merged_bindings
    if source is None:
        return
    translated = BindingsMap()
    for bindings in source.key_to_bindings.values():
        for binding in bindings:
            translated._add_binding(dataclasses.replace(
                binding, description=_(binding.description) if binding.description else "",
                tooltip=_(binding.tooltip) if binding.tooltip else ""))
    node._bindings = translated


class TranslatedBindings:
    """Mixin (first in the bases): the instance's keys in the current language."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        assert isinstance(self, DOMNode)
        translate_bindings(self)


async def recompose_all(app: App[Any]) -> int:
    """Recompose every screen the app holds (the mode stacks and the current stack) and
    re-translate every node's keys; returns how many screens were recomposed."""
    screens: list[Any] = []
    for stack in [*app._screen_stacks.values(), app.screen_stack]:
        for screen in stack:
            if screen not in screens:
                screens.append(screen)
    for screen in screens:
        if screen.is_attached:
            await screen.recompose()
        for node in screen.walk_children(with_self=True):
            translate_bindings(node)
    translate_bindings(app)
    app.refresh_bindings()
    return len(screens)
