"""Every ``--help`` reads as plain text (issue 12, item 5): the docstrings' API markup
(``:class:`...```, double backquotes) is not shown to a technician."""

from __future__ import annotations

import pytest

from app.cli import _parser as build_parser
from app.commands._args import plain_help


def test_plain_help_drops_roles_and_literals():
    doc = ("Runs :class:`control.granular.GranularController` (``kp`` in V per r/min), see "
           ":func:`~app.engine.clock.parse_time_scale` and ``--time-scale max``.")
    assert plain_help(doc) == ("Runs GranularController (kp in V per r/min), see "
                               "parse_time_scale and --time-scale max.")


def subcommands():
    parser = build_parser()
    action = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sorted(action.choices.items())


@pytest.mark.parametrize(("name", "sub"), subcommands())
def test_no_docstring_markup_in_help(name, sub):
    text = sub.format_help()
    assert "``" not in text and ":class:" not in text and ":func:" not in text, name
