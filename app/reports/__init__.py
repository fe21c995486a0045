"""Reports of procedure runs: HTML (self-contained, printable, inline SVG), Markdown,
CSV and JSON, from the store or from a run's cycle log alone.

``render(run, points, result, cycle_log, format)`` takes the store's records
(``Store.run``, ``Store.points``, ``Store.result``) and the ``read_cycle_log`` tuple (or
``None``: no flow-vs-time plots). Output is deterministic: the same input gives the same
bytes (no clock, no random ids), so committed sample reports can be checked against the
code. HTML and Markdown are rendered in the current language (or ``lang``) and say
which; CSV and JSON keep English machine headers. ``render_from_log(path, format)`` rebuilds the same report from a cycle log whose
header and ``procedure_record`` column follow :mod:`app.reports.fromlog`.

Run meta the header reads (``Store.create_run(meta=...)``): ``procedure_options``
(:func:`app.engine.procedures.run_meta`), ``gate_mm`` (the machine's gate [mm]) and
``software_version``; a missing entry shows as "not recorded". Operator, material,
rig, config hash, calibration version and seed come from the run's own columns.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from app.engine.paths import data_dir
from app.i18n import DEFAULT, current_language, language
from app.reports.fromlog import report_inputs_from_log
from app.reports.html import render_html
from app.reports.model import build
from app.reports.text import render_csv, render_json, render_md
from control.text import Msg

__all__ = ["FORMATS", "default_store_path", "render", "render_from_log"]

FORMATS = ("html", "md", "csv", "json")
#: Formats for programs: English labels, whatever the language of the process.
_MACHINE_FORMATS = ("csv", "json")
_RENDERERS = {"html": render_html, "md": render_md, "csv": render_csv, "json": render_json}


def default_store_path() -> Path:
    """The bench database the engine writes: ``data_dir() / "fertibench.sqlite"``."""
    return data_dir() / "fertibench.sqlite"


def render(run: Any, points: list[Any], result: Any, cycle_log: Any = None,
           format: str = "html", lang: str | None = None) -> str:
    """The report of ``run`` as text in ``format`` (html | md | csv | json), HTML and
    Markdown in ``lang`` (a language code; ``None``: the current language, see
    :mod:`app.i18n`), which the report names; CSV and JSON are machine formats with
    stable English headers and values, whatever the language."""
    renderer = _RENDERERS.get(format)
    if renderer is None:
        raise ValueError(Msg("format must be one of {formats}, got {format!r}",
                             formats=', '.join(FORMATS), format=format))
    if format in _MACHINE_FORMATS:
        lang = DEFAULT
    with language(lang or current_language()):
        return renderer(build(run, points, result, cycle_log))


def render_from_log(path: str | os.PathLike[str], format: str = "html",
                    lang: str | None = None) -> str:
    """The report rebuilt from a cycle log alone (see :mod:`app.reports.fromlog`)."""
    run, points, result, log = report_inputs_from_log(path)
    return render(run, points, result, log, format, lang)
