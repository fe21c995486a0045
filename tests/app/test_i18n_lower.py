"""The lower layers' messages (control, devices, app.bounds, app.config) carry their
code and render in Chinese (issue 16), and their Chinese part catalog keeps what the
renderers rely on: the msgid's placeholders, and a field's name first (the config and
the command line leave it empty and put the dotted key or the option in front)."""

from __future__ import annotations

import re

import pytest
from babel.messages.pofile import read_po

from app.bounds import Bound
from app.i18n import language, render
from app.i18n.catalog import extract, placeholders, po_path
from control import _validate as v
from control.accuracy import evaluate
from control.sanity import RawRead, ReadingSanity
from devices.errors import DeviceProtocolError, ScaleOverload
from devices.scale import parse_mtsics_line, parse_ohaus_line

#: Where the config's and the CLI's messages come from: their translations must keep
#: the field's name first (the "--x must be ..." wrappers leave it empty).
LOWER = ("control/", "devices/", "app/config.py", "app/bounds.py", "app/commands/",
         "app/cli.py")


def _zh(call) -> tuple[str, str]:
    """(English, Chinese) of the exception ``call()`` raises."""
    with pytest.raises(Exception) as caught:
        call()
    with language("zh"):
        return str(caught.value), render(caught.value)


def test_range_checks_in_both_languages():
    assert _zh(lambda: Bound(1, 100, "mm").check("gate_mm", 200)) == (
        "gate_mm must be within [1, 100] mm, got 200", "gate_mm 必须在 [1, 100] mm 范围内，实际为 200")
    assert _zh(lambda: Bound(1, 10, integer=True).check("motors", 2.5)) == (
        "motors must be a whole number within [1, 10], got 2.5",
        "motors 必须是 [1, 10] 范围内的整数，实际为 2.5")
    assert _zh(lambda: v.in_range("x_v", 5, 0, 1, "V")) == (
        "x_v must be within [0, 1] V, got 5 V", "x_v 必须在 [0, 1] V 范围内，实际为 5 V")
    assert _zh(lambda: v.in_range("ratio", 5, 0, 1)) == (
        "ratio must be within [0, 1], got 5", "ratio 必须在 [0, 1] 范围内，实际为 5")


def test_device_errors_keep_their_code():
    english, chinese = _zh(lambda: parse_mtsics_line(b"S +\r\n"))
    assert (english, chinese) == ("scale: SI: overload (S +)", "scale：SI：超载（S +）")
    with pytest.raises(ScaleOverload):
        parse_mtsics_line(b"S +\r\n")
    with pytest.raises(DeviceProtocolError) as caught:
        parse_ohaus_line(b"ES\r\n")
    with language("zh"):
        assert render(caught.value) == "scale：IP：电子秤应答 ES（命令被拒绝）"
        assert render(caught.value.detail) == "IP：电子秤应答 ES（命令被拒绝）"


def test_sanity_reason_and_accuracy_verdict_render_in_chinese():
    check = ReadingSanity()
    check.check(RawRead(0, 0, 0, 0, 0, 0, 1.0), 0.0)
    verdict = check.check(RawRead(100, 0, 0, 0, 0, 0, 99.0), 0.1)
    assert not verdict.ok and verdict.reason == "DA applied 99.0 V outside [0, 10.5] V"
    with language("zh"):
        assert render(verdict.reason) == "DA 输出 99.0 V 超出 [0, 10.5] V"
    passed, reasons = evaluate([99.0, 80.0, 99.5])
    assert not passed
    assert reasons[0] == "theta below 95 % in 1 of 3 run(s) (worst 80.00 % at run 1)"
    with language("zh"):
        assert render(reasons[0]) == "3 次试验中有 1 次排肥精度 θ 低于 95 %（最差为第 1 次，80.00 %）"


def test_lower_layers_translations_keep_the_field_name_first():
    with po_path("zh").open("rb") as f:
        translated = {m.id: m.string for m in read_po(f) if m.id}
    texts = [(m.id, translated.get(m.id, "")) for m in extract()
             if isinstance(m.id, str) and any(loc.startswith(LOWER) for loc, _n in m.locations)]
    assert len(texts) > 300
    for msgid, msgstr in texts:
        assert msgstr, msgid
        assert placeholders(msgid) == placeholders(msgstr), (msgid, msgstr)
        first = re.match(r"\{(\w+)\} ", msgid)
        if first:  # the config's and the CLI's "--x must be ..." leave this name empty
            assert msgstr.startswith("{" + first.group(1) + "}"), (msgid, msgstr)
