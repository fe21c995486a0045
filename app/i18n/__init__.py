"""Languages of the HMI, the messages and the reports: zh-CN and English, per user.

One gettext domain, ``fertibench``; the catalogs are ``locale/<lang>/LC_MESSAGES/
fertibench.po`` in the repository, compiled to ``.mo`` at install (the Makefile runs
``python -m app.i18n.catalog compile``). The msgids are the English texts, so English
needs no lookup and a missing translation shows English, never a code.

- :func:`_` translates now (in the current language); :func:`N_` only marks a text for
  the extractor (module-level constants, translated where they are shown);
  :func:`pgettext` for an English word with two meanings (a context tells them apart).
- :func:`render` renders a :class:`control.text.Msg` (or its JSON payload, as the engine
  sends it) in the current language: the engine sends codes and arguments, each client
  renders them in its own.
- The current language is the process's (a client sets it: :func:`set_language`); a
  report rendered in another language uses ``with language("zh"):``, which holds for
  that thread or task only.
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

#: The process's language (a TUI or CLI process serves one user) ...
_process_language = DEFAULT
#: ... and an override for one block of code (a report rendered in the other language in
#: a worker thread must not switch the whole process).
_override: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "fertibench_language", default=None)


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


def set_language(lang: str) -> str:
    """Make ``lang`` the process's language (a short code or locale name; returns the
    short code). Process-wide on purpose: Textual's tasks each copy the context, so a
    context variable set in a palette callback would not reach the pages."""
    global _process_language
    _process_language = check_language(lang)
    return _process_language


def current_language() -> str:
    return _override.get() or _process_language


@contextlib.contextmanager
def language(lang: str) -> Iterator[str]:
    """``with language("zh"):`` -- render in ``lang`` inside the block only (this thread
    or task; the process's language elsewhere)."""
    code = check_language(lang)
    token = _override.set(code)
    try:
        yield code
    finally:
        _override.reset(token)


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
    lang = current_language()
    return text if lang == DEFAULT else translations(lang).gettext(text)


def N_(text: str) -> str:
    """Mark ``text`` for translation without translating it (translate where shown)."""
    return text


def pgettext(context: str, text: str) -> str:
    """``text`` in the current language where the same English word means two things
    (``pgettext("signal basis", "on")`` 依据 beside the switch's "on" 开)."""
    lang = current_language()
    return text if lang == DEFAULT else translations(lang).pgettext(context, text)


def ngettext(singular: str, plural: str, n: int) -> str:
    lang = current_language()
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
    except (KeyError, IndexError, ValueError, TypeError) as exc:  # broken: English
        log.error("translation of %r does not format (%s): showing English",
                  value.template, exc)
    try:
        return value.template.format(**args)
    except (KeyError, IndexError, ValueError, TypeError):  # arguments that do not fit
        return str(value)


def _render_arg(value: Any) -> Any:
    if isinstance(value, Msg):
        return render(value)
    if isinstance(value, list):
        return [_render_arg(v) for v in value]
    return value


def render_payload(text: Any, payload: Mapping[str, Any] | None) -> str:
    """What a client shows for an engine text field sent with its code: the payload
    rendered in the current language, else the text as sent."""
    return render(payload) if payload else ("" if text is None else str(text))


def field(data: Mapping[str, Any], key: str, default: str = "") -> str:
    """The text field ``key`` of an engine message (telemetry, event, record) in the
    current language: ``data[key + "_msg"]`` (its code, see
    :func:`app.engine._json.with_codes`) rendered, else ``data[key]`` as sent."""
    payload = data.get(f"{key}_msg")
    if isinstance(payload, Mapping):
        return render(payload)
    value = data.get(key)
    return default if value is None else render(value)  # a Msg not yet sent: rendered
