"""The language layer: codes and arguments, rendering, the catalogs, the glossary.

The catalog tests are the "untranslated strings fail a test" rule: every text marked in
the sources (``_``, ``N_``, ``ngettext``, ``Msg``) must be in the zh_CN catalog, translated,
not fuzzy, with the same ``str.format`` fields as its English msgid; the catalogs must be
up to date with the sources (``python -m app.i18n.catalog update``).
"""

from __future__ import annotations

import pickle
import re
import tomllib

import pytest

from app.engine import _json
from app.engine.ipc_protocol import error_reply
from app.i18n import (
    LanguageError,
    _,
    catalog,
    field,
    language,
    normalize,
    render,
    resolve_language,
    set_language,
    tag,
)
from control.text import Msg, message_of, text_of

GLOSSARY = catalog.ROOT / "app" / "i18n" / "glossary.toml"


# --- codes and arguments -----------------------------------------------------------------

def test_a_message_is_its_english_text_and_keeps_its_code():
    m = Msg("{field} must be within {range}, got {value!r}", field="gate_mm",
            range="[1, 100] mm", value=200)
    assert m == "gate_mm must be within [1, 100] mm, got 200"
    assert m.template == "{field} must be within {range}, got {value!r}"
    assert m.args == {"field": "gate_mm", "range": "[1, 100] mm", "value": 200}
    assert Msg.from_payload(m.payload()).template == m.template
    assert pickle.loads(pickle.dumps(m)).args == m.args  # process pools keep the code
    assert Msg("a {{literal}} brace") == "a {literal} brace"


def test_an_exception_argument_is_its_message_with_its_code():
    inner = ValueError(Msg("gate_mm must be within {range}", range="[1, 100] mm"))
    outer = Msg("machine.{key}: {exc}", key="gate_mm", exc=inner)
    assert outer == "machine.gate_mm: gate_mm must be within [1, 100] mm"
    assert isinstance(outer.args["exc"], Msg)
    assert message_of(inner) is inner.args[0]
    assert isinstance(text_of(inner), Msg) and text_of(KeyError("x")) == "'x'"
    payload = outer.payload()
    assert payload["a"]["exc"] == {"msg": {"t": "gate_mm must be within {range}",
                                           "a": {"range": "[1, 100] mm"}}}


def test_the_engine_json_sends_text_and_code_side_by_side():
    m = Msg("run {run_id} ended: {status}", run_id="r1", status="completed")
    data = {"message": m, "plain": "x", "notes": [m, "y"], "nested": {"step": m}}
    out = _json.loads(_json.dumps(data))
    assert out["message"] == "run r1 ended: completed"
    assert out["message_msg"] == {"t": "run {run_id} ended: {status}",
                                  "a": {"run_id": "r1", "status": "completed"}}
    assert "plain_msg" not in out
    assert out["notes_msg"] == [m.payload(), None]
    assert out["nested"]["step_msg"] == m.payload()
    assert field(out, "message") == "run r1 ended: completed"
    assert field(out, "plain") == "x" and field(out, "missing", "-") == "-"


def test_an_error_reply_carries_the_refusals_code():
    reply = _json.loads(error_reply(3, ValueError(Msg("bad {what}", what="gate"))).decode())
    assert reply["error"] == "bad gate" and reply["error_msg"] == {"t": "bad {what}",
                                                                   "a": {"what": "gate"}}
    assert "error_msg" not in _json.loads(error_reply(3, "plain").decode())


# --- rendering ---------------------------------------------------------------------------

def test_render_uses_the_current_language_and_falls_back_to_english():
    m = Msg("{field} must be one of {choices}, got {value!r}", field="--lang",
            choices="en, zh", value="fr")
    assert render(m) == "--lang must be one of en, zh, got 'fr'"
    with language("zh") as lang:
        assert lang == "zh"
        zh = render(m)
        assert zh != str(m) and "--lang" in zh and "'fr'" in zh
        assert render(m.payload()) == zh  # as a client receives it
        assert render(ValueError(m)) == zh
        assert render("a device's own text") == "a device's own text"
        assert _("no such text in any catalog") == "no such text in any catalog"
    assert render(m) == str(m)


def test_a_broken_translation_renders_english_not_a_traceback(monkeypatch):
    class Broken:
        def gettext(self, text: str) -> str:
            return "{nope}"

    monkeypatch.setattr("app.i18n.translations", lambda lang: Broken())
    with language("zh"):
        assert render(Msg("gate {mm} mm", mm=10)) == "gate 10 mm"


def test_language_comes_from_the_option_then_the_config_then_the_environment():
    env = {"LANG": "zh_CN.UTF-8"}
    assert resolve_language(None, None, env) == "zh"
    assert resolve_language("en", None, env) == "en"
    assert resolve_language(None, "en", env) == "en"
    assert resolve_language(None, None, {"LC_ALL": "en_US.UTF-8", "LANG": "zh_CN.UTF-8"}) \
        == "en"
    assert resolve_language(None, None, {"LC_MESSAGES": "zh_CN", "LANG": "en_GB"}) == "zh"
    assert resolve_language(None, None, {"LANG": "fr_FR.UTF-8"}) == "en"  # not ours
    assert resolve_language(None, None, {}) == "en"
    with pytest.raises(LanguageError, match=r"--lang must be one of en, zh, got 'fr'"):
        resolve_language("fr")
    with pytest.raises(LanguageError, match=r"ui.language must be one of en, zh"):
        resolve_language(None, "klingon", env)
    assert [normalize(c) for c in ("zh-CN", "zh_CN.UTF-8", "C", "POSIX", "de")] == \
        ["zh", "zh", "en", "en", None]


def test_the_process_language_and_a_block_of_another():
    set_language("zh")
    assert tag() == "zh-CN"
    with language("en"):
        assert tag() == "en"
    assert tag() == "zh-CN"
    set_language("en")


# --- the catalogs ------------------------------------------------------------------------

def test_every_marked_text_has_a_chinese_translation_with_the_same_fields():
    problems = catalog.problems("zh")
    assert not problems, f"{len(problems)} problems (first 30):\n" + "\n".join(problems[:30])


def test_the_catalogs_are_up_to_date_with_the_sources():
    """``update`` on the repository's catalogs would change nothing: no text marked in
    the sources is missing, none removed from the sources is kept."""
    extracted = {m.id if isinstance(m.id, str) else m.id[0] for m in catalog.extract()
                 if m.id}
    for lang in ("zh", "en"):
        with catalog.po_path(lang).open("rb") as f:
            ids = {m.id if isinstance(m.id, str) else m.id[0]
                   for m in catalog.read_po(f) if m.id}
        assert ids == extracted, (lang, sorted(extracted - ids)[:10], sorted(ids - extracted)[:10])


def test_the_chinese_catalog_compiles_and_loads():
    translations = catalog.translations_from_po(catalog.po_path("zh"))
    with catalog.po_path("zh").open("rb") as f:
        first = next(m for m in catalog.read_po(f) if m.id and m.string)
    msgid = first.id if isinstance(first.id, str) else first.id[0]
    expected = first.string if isinstance(first.string, str) else first.string[0]
    assert translations.gettext(msgid) == expected


def _glossary() -> list[dict[str, object]]:
    return tomllib.loads(GLOSSARY.read_text())["term"]


def test_the_glossary_has_the_papers_terms():
    terms = {t["en"]: t["zh"] for t in _glossary()}
    assert {"discharge": "排肥量", "precision": "排肥精度", "gate opening": "开度",
            "shaft speed": "转速", "working width": "作业幅宽", "CV": "变异系数"}.items() \
        <= terms.items()
    assert all(t["zh"] and t["en"] for t in _glossary())


def test_translations_use_the_glossarys_strict_terms():
    strict = [(t["en"], t["zh"]) for t in _glossary() if t.get("strict")]
    with catalog.po_path("zh").open("rb") as f:
        messages = [m for m in catalog.read_po(f) if m.id and m.string]
    wrong = []
    for m in messages:
        msgid = m.id if isinstance(m.id, str) else m.id[0]
        msgstr = m.string if isinstance(m.string, str) else m.string[0]
        for en, zh in strict:
            if re.search(rf"\b{re.escape(str(en))}s?\b", msgid, re.IGNORECASE) \
                    and str(zh) not in msgstr:
                wrong.append(f"{msgid!r} -> {msgstr!r}: {en!r} is {zh!r}")
    assert not wrong, "\n".join(wrong[:30])
