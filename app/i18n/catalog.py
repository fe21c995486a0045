"""The catalogs: extract the texts from the sources, update and check the ``.po``
files, compile them to ``.mo``.

``python -m app.i18n.catalog update``  extract (``_``, ``N_``, ``ngettext``, ``pgettext``, ``Msg``)
                                       from app/, devices/, control/ into
                                       ``fertibench.pot``, then bring every language's
                                       ``.po`` to it (new texts untranslated, gone ones
                                       dropped, translations kept);
``python -m app.i18n.catalog compile`` ``.po`` -> ``.mo`` (``make`` runs it at install);
``python -m app.i18n.catalog check``   what :func:`problems` finds; exit 1 if anything.
"""

from __future__ import annotations

import argparse
import datetime
import gettext
import io
import re
import string
import sys
from pathlib import Path
from typing import Any

from babel.messages.catalog import Catalog
from babel.messages.extract import extract_from_dir
from babel.messages.mofile import write_mo
from babel.messages.pofile import read_po, write_po

from app.i18n import DOMAIN, LANGUAGES, LOCALE_DIR

ROOT = Path(__file__).resolve().parents[2]
SOURCES = ("app", "devices", "control")
KEYWORDS = {"_": None, "N_": None, "ngettext": (1, 2), "pgettext": ((1, "c"), 2),
            "Msg": None}
POT = LOCALE_DIR / f"{DOMAIN}.pot"
HEADER = "fertibench: the HMI, the messages and the reports"
#: Fixed header dates: an update that changes no text changes no byte of the files.
_DATE = datetime.datetime(2026, 12, 18, tzinfo=datetime.UTC)


def po_path(lang: str) -> Path:
    return LOCALE_DIR / LANGUAGES[lang][0] / "LC_MESSAGES" / f"{DOMAIN}.po"


def extract() -> Catalog:
    """Every marked text of the sources, with where it is used."""
    pot = Catalog(project="fertibench", domain=DOMAIN, header_comment=f"# {HEADER}",
                  creation_date=_DATE, revision_date=_DATE)
    for package in SOURCES:
        for filename, lineno, message, comments, context in extract_from_dir(
                ROOT / package, keywords=KEYWORDS, comment_tags=("Translators:",),
                strip_comment_tags=True):
            if not message or (isinstance(message, tuple) and not message[0]):
                continue
            pot.add(message, locations=[(f"{package}/{filename}", lineno)],
                    auto_comments=comments, context=context)
    return pot


def _read(path: Path, locale: str | None = None) -> Catalog:
    with path.open("rb") as f:
        return read_po(f, locale=locale, domain=DOMAIN)


def update() -> list[str]:
    """Write the .pot and bring each language's .po to it; returns what changed."""
    pot = extract()
    POT.parent.mkdir(parents=True, exist_ok=True)
    with POT.open("wb") as f:
        write_po(f, pot, width=100, omit_header=False, sort_output=True,
                 include_lineno=False)
    notes = [f"{POT.relative_to(ROOT)}: {len(pot)} texts"]
    for lang, (locale, _name, _tag) in LANGUAGES.items():
        path = po_path(lang)
        old = _read(path, locale) if path.exists() else Catalog(locale=locale, domain=DOMAIN)
        new = Catalog(locale=locale, domain=DOMAIN, project="fertibench",
                      header_comment=f"# {HEADER}: {LANGUAGES[lang][1]}",
                      creation_date=_DATE, revision_date=_DATE, fuzzy=False)
        missing = 0
        for message in pot:
            if not message.id:
                continue
            translated: Any = _translation(message.id, message.context, old)
            if lang == "en":  # the msgids are English: the catalog says so
                translated = message.id
            new.add(message.id, translated or ("", "") if message.pluralizable
                    else translated or "", locations=message.locations,
                    auto_comments=message.auto_comments, context=message.context)
            missing += not translated
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("wb") as f:
            write_po(f, new, width=100, sort_output=True, ignore_obsolete=True,
                     include_lineno=False)
        notes.append(f"{path.relative_to(ROOT)}: {len(new)} texts, {missing} untranslated")
    return notes


def _translation(msgid: Any, context: str | None, catalog: Catalog) -> Any:
    """The translation ``catalog`` keeps for the text, if it has a usable one."""
    found = catalog.get(msgid, context)
    if found is not None and not found.fuzzy and _filled(found.string):
        return found.string
    return None


def _filled(value: object) -> bool:
    if isinstance(value, tuple | list):
        return all(value)
    return bool(value)


def compile_all() -> list[str]:
    """``.po`` -> ``.mo`` for every language."""
    notes = []
    for lang in LANGUAGES:
        po = po_path(lang)
        if not po.exists():
            continue
        mo = po.with_suffix(".mo")
        with mo.open("wb") as f:
            write_mo(f, _read(po, LANGUAGES[lang][0]))
        notes.append(f"{mo.relative_to(ROOT)}")
    return notes


def translations_from_po(po: Path) -> gettext.GNUTranslations:
    """A catalog straight from a ``.po`` (compiled in memory)."""
    buffer = io.BytesIO()
    write_mo(buffer, _read(po))
    buffer.seek(0)
    return gettext.GNUTranslations(buffer)


_FIELDS = string.Formatter()


def placeholders(text: str) -> list[str] | None:
    """The ``str.format`` fields of ``text`` (sorted; ``None``: not a valid template)."""
    try:
        return sorted(f"{name}!{conv}:{spec}" for _lit, name, spec, conv
                      in _FIELDS.parse(text) if name is not None)
    except ValueError:
        return None


_LATIN_WORD = re.compile(r"[A-Za-z]{4,}")


def problems(lang: str = "zh") -> list[str]:
    """What is wrong with ``lang``'s catalog against the sources: a marked text not in
    it (run ``update``), one without a translation, a fuzzy one, a translation whose
    ``str.format`` fields differ from its msgid's (it would not render)."""
    path = po_path(lang)
    if not path.exists():
        return [f"{path}: missing (python -m app.i18n.catalog update)"]
    catalog = _read(path, LANGUAGES[lang][0])
    out = []
    for message in extract():
        if not message.id:
            continue
        found = catalog.get(message.id, message.context)
        where = ", ".join(f"{f}:{n}" for f, n in message.locations[:2])
        ids: tuple[Any, ...] = message.id if isinstance(message.id, tuple) else (message.id,)
        if found is None:
            out.append(f"not in the catalog (run update): {ids[0]!r} ({where})")
        elif found.fuzzy or not _filled(found.string):
            out.append(f"untranslated: {ids[0]!r} ({where})")
        else:
            strings: tuple[Any, ...] = (tuple(found.string) if isinstance(found.string, tuple | list)
                                        else (found.string,))
            for msgid, msgstr in zip(ids * len(strings), strings, strict=False):
                if placeholders(msgid) != placeholders(msgstr):
                    out.append(f"placeholders differ: {msgid!r} -> {msgstr!r} ({where})")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.i18n.catalog",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("action", choices=("update", "compile", "check"))
    args = parser.parse_args(argv)
    if args.action == "update":
        print("\n".join(update()))
    elif args.action == "compile":
        print("\n".join(compile_all()))
    else:
        found = problems()
        print("\n".join(found) or "zh: every text translated")
        return 1 if found else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
