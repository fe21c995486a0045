"""Languages of the HMI, the messages and the reports: zh-CN and English, per user.

One gettext domain, ``fertibench``; the catalogs are ``locale/<lang>/LC_MESSAGES/
fertibench.po`` in the repository, compiled to ``.mo`` at install (the Makefile runs
``python -m app.i18n.catalog compile``). The msgids are the English texts, so English
needs no lookup and a missing translation shows English, never a code.

- :func:`_` translates now (in the current language); :func:`N_` only marks a text for
  the extractor (module-level constants, translated where they are shown).
- :func:`render` renders a :class:`control.text.Msg` (or its JSON payload, as the engine
  sends it) in the current language: the engine sends codes and arguments, each client
  renders them in its own.
- The current language is a context variable: a client sets it once
  (:func:`set_language`); a report rendered in the other language uses
  ``with language("zh"):`` without touching anyone else's.
- :func:`resolve_language`: ``--lang``, then the configuration, then ``LC_ALL`` /
  ``LC_MESSAGES`` / ``LANG`` (the first that is set), else English.
"""

from __future__ import annotations

import contextlib
import contextvars
import gettext
import logging
import os
from collections.abc import Iterator, Mapping
from functools import cache
from pathlib import Path
from typing import Any

from control.text import Msg

log = logging.getLogger(__name__)

DOMAIN = "fertibench"
LOCALE_DIR = Path(__file__).with_name("locale")
#: The languages, by their short code: (gettext locale, its own name, BCP 47 tag).
LANGUAGES: dict[str, tuple[str, str, str]] = {
    "en": ("en", "English", "en"),
    "zh": ("zh_CN", "中文", "zh-CN"),
}
DEFAULT = "en"

_current: contextvars.ContextVar[str] = contextvars.ContextVar("fertibench_language",
                                                               default=DEFAULT)


class LanguageError(ValueError):
    """An unknown language asked for explicitly (``--lang``, the config, the palette)."""


def normalize(code: str) -> str | None:
    """The short code (``"en"``/``"zh"``) for a language or locale name (``zh``,
    ``zh_CN``, ``zh-CN``, ``zh_CN.UTF-8``, ``en_US.UTF-8``, ``C``, ``POSIX``), or
    ``None`` when it is none of ours."""
    base = code.strip().split(".")[0].split("@")[0].replace("-", "_").lower()
    if base in ("c", "posix"):
        return "en"
    lang = base.split("_")[0]
    return lang if lang in LANGUAGES else None


def check_language(code: str, field: str = "language") -> str:
    """:func:`normalize` or :class:`LanguageError` naming ``field`` and the choices."""
    lang = normalize(code)
    if lang is None:
        raise LanguageError(Msg("{field} must be one of {choices}, got {value!r}",
                                field=field, choices=", ".join(LANGUAGES), value=code))
    return lang


def resolve_language(cli: str | None = None, config: str | None = None,
                     environ: Mapping[str, str] | None = None) -> str:
    """``--lang`` (checked), then the configuration's ``[ui] language`` (checked), then
    the first of ``LC_ALL``, ``LC_MESSAGES``, ``LANG`` that is set (a language we do not
    have there means English: the environment is not the user asking), else English."""
    if cli:
        return check_language(cli, "--lang")
    if config:
        return check_language(config, "ui.language")
    env = os.environ if environ is None else environ
    for name in ("LC_ALL", "LC_MESSAGES", "LANG"):
        value = env.get(name, "")
        if value:
            return normalize(value) or DEFAULT
    return DEFAULT


def set_language(lang: str) -> None:
    """Make ``lang`` (a short code) the current language of this context and of the
    threads and tasks started from it afterwards."""
    _current.set(check_language(lang))


def current_language() -> str:
    return _current.get()


@contextlib.contextmanager
def language(lang: str) -> Iterator[str]:
    """``with language("zh"):`` -- render in ``lang`` inside the block only."""
    token = _current.set(check_language(lang))
    try:
        yield lang
    finally:
        _current.reset(token)


def tag(lang: str | None = None) -> str:
    """BCP 47 tag (``zh-CN``) for HTML's ``lang`` attribute."""
    return LANGUAGES[lang or current_language()][2]


def language_name(lang: str | None = None) -> str:
    """The language's own name (中文, English)."""
    return LANGUAGES[lang or current_language()][1]


@cache
def translations(lang: str) -> gettext.NullTranslations:
    """The catalog of ``lang``: the compiled ``.mo``, or the ``.po`` itself when the
    ``.mo`` is missing or older (a checkout before ``make``; logged), English: none."""
    if lang == DEFAULT:
        return gettext.NullTranslations()
    locale = LANGUAGES[lang][0]
    folder = LOCALE_DIR / locale / "LC_MESSAGES"
    mo, po = folder / f"{DOMAIN}.mo", folder / f"{DOMAIN}.po"
    if mo.exists() and (not po.exists() or mo.stat().st_mtime >= po.stat().st_mtime):
        with mo.open("rb") as f:
            return gettext.GNUTranslations(f)
    if not po.exists():
        log.warning("no catalog for %s at %s: showing English", lang, folder)
        return gettext.NullTranslations()
    from app.i18n.catalog import translations_from_po

    log.info("%s is missing or older than its .po: reading the .po", mo)
    return translations_from_po(po)


def _(text: str) -> str:
    """``text`` (an English msgid) in the current language."""
    lang = _current.get()
    return text if lang == DEFAULT else translations(lang).gettext(text)


def N_(text: str) -> str:
    """Mark ``text`` for translation without translating it (translate where shown)."""
    return text


def ngettext(singular: str, plural: str, n: int) -> str:
    lang = _current.get()
    if lang == DEFAULT:
        return singular if n == 1 else plural
    return translations(lang).ngettext(singular, plural, n)


def render(value: Any) -> str:
    """A message in the current language: a :class:`Msg`, its payload
    (``{"t": ..., "a": ...}``), an exception (its message), or plain text (as it is:
    text that came without a code, e.g. from a device's own error text)."""
    if isinstance(value, Mapping) and "t" in value:
        try:
            value = Msg.from_payload(value)
        except ValueError:
            return str(value)
    if isinstance(value, BaseException):
        from control.text import message_of

        value = message_of(value) or str(value)
    if not isinstance(value, Msg):
        return str(value)
    args = {k: _render_arg(v) for k, v in value.args.items()}
    template = _(value.template)
    try:
        return template.format(**args)
    except (KeyError, IndexError, ValueError) as exc:  # a broken translation: English
        log.error("translation of %r does not format (%s): showing English",
                  value.template, exc)
        return value.template.format(**args)


def _render_arg(value: Any) -> Any:
    if isinstance(value, Msg):
        return render(value)
    if isinstance(value, list):
        return [_render_arg(v) for v in value]
    return value


def render_payload(text: str, payload: Mapping[str, Any] | None) -> str:
    """What a client shows for an engine text field sent with its code: the payload
    rendered in the current language, else the text as sent."""
    return render(payload) if payload else text
