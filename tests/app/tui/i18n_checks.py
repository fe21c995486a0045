"""Checks of a page in a language at 80x24: what the screen shows, what is cut, what is
left untranslated. Used by the language tests of every page (test_i18n_pages.py)."""

from __future__ import annotations

import re
from typing import Any

from rich.cells import cell_len
from textual.content import Content
from textual.widget import Widget
from textual.widgets import Button, Label, Static

#: Latin words allowed on a Chinese page: units, instrument and protocol names, key
#: names, the product's and the papers' symbols (a technician reads these in Latin).
ALLOWED_LATIN = {
    "fertibench", "kg", "ha", "km", "min", "rpm", "mm", "Vc", "PID", "PLC", "FX3U", "VFD",
    "RTU", "TCP", "Modbus", "RS", "CSV", "JSON", "HTML", "SVG", "BP", "BA", "PSO", "GA",
    "CV", "ITAE", "IAE", "ISE", "ITSE", "OK", "ESC", "Esc", "Enter", "Tab", "Ctrl", "ctrl",
    "STOP", "F1", "F2", "F3", "F4", "F5", "F10", "ALM", "DA", "AD", "Hall", "SIM", "sim",
    "TOML", "ID", "id", "USB", "dev", "tty", "ttyUSB", "ohaus", "sics", "mt", "SICS",
    "Ohaus", "max", "std", "Kp", "Ki", "Kd", "kp", "ki", "kd", "lag", "Cohen", "Coon",
    "SQLite", "pts", "UTF", "en", "zh", "English", "BASELINE", "MPE", "FOPDT", "Ts", "ms",
    "Hz", "attach", "cs", "fc", "ab",  # the sample period; a command; point-key prefixes
    "UTC",
}
#: A Latin word; words with a digit or an underscore are identifiers (run ids, point
#: keys, alarm codes such as OFF_RATE, config keys such as machine.gate_mm), shown as
#: they are in every language.
_LATIN = re.compile(r"[A-Za-z0-9_]*[A-Za-z][A-Za-z0-9_]*")


def screen_lines(app: Any) -> list[str]:
    """The text of the whole screen as drawn, one string per row."""
    strips = app.screen._compositor.render_strips()
    return ["".join(seg.text for seg in strip) for strip in strips]


def untranslated(lines: list[str], allowed: set[str] = ALLOWED_LATIN) -> list[str]:
    """Latin words on the screen that are not in ``allowed`` (a Chinese page should show
    none: each is a text without a translation or not marked for one)."""
    words = {w for line in lines for w in _LATIN.findall(line)
             if len(w) > 1 and not any(c.isdigit() or c == "_" for c in w)}
    return sorted(w for w in words if w not in allowed and not _is_unit(w))


def _is_unit(word: str) -> bool:
    return word in {"s", "V", "h", "g", "m", "r", "n", "q", "L", "B", "N", "k", "v", "x"}


def _text(widget: Widget) -> Content | None:
    try:
        visual = widget.render()
    except Exception:
        return None
    if isinstance(visual, Content):
        return visual
    if isinstance(visual, str):
        return Content(visual)
    plain = getattr(visual, "plain", None)
    return Content(plain) if isinstance(plain, str) else None


def cut_texts(screen: Any) -> list[str]:
    """Labels, statics and buttons of ``screen`` whose text does not fit their box: a
    line wider than the box where it does not wrap, or more wrapped lines than the box
    has rows. Widgets not shown (display off, outside the screen) are skipped."""
    out = []
    for widget in screen.query("*"):
        if not isinstance(widget, Label | Static | Button) or not widget.display:
            continue
        if not widget.region or widget.region.width == 0:
            continue
        content = _text(widget)
        if content is None or not content.plain.strip():
            continue
        width, height = widget.content_size.width, widget.content_size.height
        if width <= 0 or height <= 0:
            out.append(f"{_name(widget)}: no room for {content.plain!r}")
            continue
        wraps = widget.styles.text_wrap != "nowrap"
        lines = content.plain.splitlines() or [""]
        if wraps:
            rows = sum(max(1, len(Content(line).wrap(width))) for line in lines)
            if rows > height:
                out.append(f"{_name(widget)}: {rows} rows in {height}: {content.plain!r}")
        else:
            widest = max(cell_len(line) for line in lines)
            if widest > width or len(lines) > height:
                out.append(f"{_name(widget)}: {widest} cells in {width}: {content.plain!r}")
    return out


def _name(widget: Widget) -> str:
    return f"{type(widget).__name__}#{widget.id}" if widget.id else type(widget).__name__
