"""The reports' language helpers: machine words shown translated, engine texts with
their codes, dates, and the line that says which language a report was rendered in.

Everything here translates at call time (``_()``), so a report rendered inside
``with language("zh"):`` (or in a process whose language is Chinese) is Chinese
throughout. CSV and JSON never use these: their headers and values stay machine names.
"""

from __future__ import annotations

from collections.abc import Mapping
from datetime import UTC, datetime
from typing import Any

from app.i18n import N_, _, current_language, field, language_name, render

__all__ = ["WORDS", "word", "texts", "date_text", "language_line", "LANGUAGE_META"]

#: Machine values the reports show in a table cell or the header (a run's status, rig,
#: a weight's source, a speed's source, a compare row's signal): shown through ``_()``.
WORDS = frozenset((
    N_("running"), N_("completed"), N_("aborted"), N_("failed"), N_("interrupted"),
    N_("incomplete"), N_("granular"), N_("liquid"), N_("scale"), N_("typed"), N_("hall"),
    N_("tachometer"), N_("measured"), N_("truth"), N_("unreachable"),
    # a sequence step's kind: what it commands
    N_("speed_rpm"), N_("voltage_v"), N_("rate_kg_h"), N_("rate_kg_ha"), N_("flow_m3_h"),
))

#: ``<meta name=...>`` of the HTML report that carries its language's short code.
LANGUAGE_META = "fertibench-language"


def word(value: Any) -> Any:
    """``value`` translated when it is one of :data:`WORDS`, else as it is."""
    return _(value) if isinstance(value, str) and value in WORDS else value


def texts(data: Mapping[str, Any], key: str) -> list[str]:
    """The list of texts ``data[key]`` in the current language: where the engine stored
    the item's code (``data[key + "_msg"]``, see :func:`app.engine._json.with_codes`) it
    is rendered, else the text is shown as stored."""
    values = list(data.get(key) or [])
    codes = data.get(f"{key}_msg")
    if isinstance(codes, list) and len(codes) == len(values):
        return [render(c) if isinstance(c, Mapping) else render(v)
                for v, c in zip(values, codes, strict=True)]
    return [render(v) for v in values]  # a summary computed here: its messages themselves


def text_field(data: Mapping[str, Any], key: str) -> str:
    """:func:`app.i18n.field`: one stored text in the current language."""
    return field(data, key)


def date_text(value: Any) -> str | None:
    """A stored timestamp (ISO 8601 text) for the header: as stored in English (the
    reports' English is unchanged), with Babel's zh_CN date and time format in Chinese
    (UTC); ``None`` for no value, the text itself when it does not parse."""
    if value is None or value == "":
        return None
    text = str(value)
    if current_language() == "en":
        return text
    try:
        dt = datetime.fromisoformat(text)
    except ValueError:
        return text
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=UTC)
    from babel.dates import format_datetime

    return format_datetime(dt, "medium", tzinfo=UTC, locale="zh_CN")


def language_line() -> str:
    """``Language: English`` / ``语言：中文``: the language the report was rendered in."""
    return _("Language: {language}").format(language=language_name())
