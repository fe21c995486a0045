"""Every message a user may read carries its code (``control.text.Msg``), so each client
renders it in its own language: a test, because an f-string slips in easily.

Checked statically over app/, devices/ and control/: an exception raised with a literal
or f-string message (``raise X(f"...")``), and an alarm raised with one
(``raise_alarm(code, f"...")``). Both must pass a ``Msg`` (or a message forwarded from
elsewhere: a variable, ``text_of(exc)``).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("app", "devices", "control")


def _is_text_literal(node: ast.AST) -> bool:
    return isinstance(node, ast.JoinedStr) or (
        isinstance(node, ast.Constant) and isinstance(node.value, str))


def _findings(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        call = None
        if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call) and node.exc.args:
            call, arg = node.exc, node.exc.args[0]
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "raise_alarm" \
                and len(node.args) >= 2:
            call, arg = node, node.args[1]
        if call is not None and _is_text_literal(arg):
            out.append(f"{path.relative_to(ROOT)}:{arg.lineno}: {ast.unparse(arg)[:70]}")
    return out


def test_raised_and_alarm_messages_carry_their_code():
    found = [f for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))
             for f in _findings(path)]
    assert not found, "messages without a Msg (control.text):\n" + "\n".join(found)
