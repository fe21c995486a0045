"""Markdown, CSV and JSON forms of a report (same content as the HTML, no plots).

* Markdown: header table, verdict, summary, the procedure's tables. Cell text escapes
  ``|``, ``\\``, ``*``, ``_``, backquotes and ``<``/``>``/``&`` so a value cannot break the table
  or inject HTML into a Markdown viewer.
* CSV: ``# key: value`` comment lines (header, verdict, summary; read with
  ``pandas.read_csv(..., comment="#")``), then one header row and one row per point of
  the procedure's first table, raw values (floats as ``repr``, shortest round trip).
* JSON: ``{"format": "fertibench-report", "version": 1, "header", "verdict", "summary",
  "tables": [{"title", "columns", "rows"}], "points": [raw points]}``; keys sorted,
  NaN/inf as null.
"""

from __future__ import annotations

import csv
import io
import json
from typing import Any

from app.i18n import _, current_language
from app.reports.model import Report, clean
from app.reports.tables import cell, show, summary_items, tables
from app.reports.words import language_line

__all__ = ["render_md", "render_csv", "render_json"]

_MD_ESCAPES = str.maketrans({"|": "\\|", "\\": "\\\\", "*": "\\*", "_": "\\_", "`": "\\`",
                             "<": "&lt;", ">": "&gt;", "&": "&amp;", "\n": " ", "\r": " "})


def _md(text: str) -> str:
    return text.translate(_MD_ESCAPES)


def _md_table(head: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(_md(h) for h in head) + " |",
           "|" + "|".join("---" for _col in head) + "|"]
    out += ["| " + " | ".join(_md(c) for c in r) + " |" for r in rows]
    return out


def render_md(report: Report) -> str:
    """The report as Markdown in the current language; its first line after the title
    says which (``Language: English``), an HTML comment names the code for tools."""
    lines = [f"# {_md(report.title)}", "", _md(language_line()),
             f"<!-- fertibench-language: {current_language()} -->", ""]
    lines += _md_table([_("Field"), _("Value")], [[k, v] for k, v in report.header])
    verdict = _("PASSED") if report.passed else _("NOT PASSED")
    lines += ["", "## " + _md(_("Verdict")), "", f"**{_md(verdict)}**"]
    if report.partial:
        lines += ["", _md(_("No stored result: the summary is computed from the points "
                            "stored so far."))]
    if report.reasons:
        lines += [""] + [f"- {_md(r)}" for r in report.reasons]
    lines += ["", "## " + _md(_("Summary")), ""]
    lines += _md_table([_("Quantity"), _("Value"), _("Unit")],
                       [[label, cell(v, spec), unit] for label, v, unit, spec
                        in summary_items(report)])
    for t in tables(report):
        lines += ["", f"## {_md(t.title)}", ""]
        lines += _md_table([c.label for c in t.columns],
                           [[show(r, c) for c in t.columns] for r in t.rows])
    return "\n".join(lines) + "\n"


def _raw(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _comment(text: str) -> str:
    return text.replace("\r", " ").replace("\n", " ")


def render_csv(report: Report) -> str:
    buf = io.StringIO()
    for k, v in report.header:
        buf.write(f"# {_comment(k)}: {_comment(v)}\n")
    buf.write(f"# Verdict: {'PASSED' if report.passed else 'NOT PASSED'}"
              f"{' (partial: no stored result)' if report.partial else ''}\n")
    for r in report.reasons:
        buf.write(f"# Reason: {_comment(r)}\n")
    for label, v, unit, spec in summary_items(report):
        buf.write(f"# {_comment(label.strip())}: {_comment(cell(v, spec))}"
                  f"{' ' + unit if unit and v is not None else ''}\n")
    table = tables(report)[0]
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([c.key for c in table.columns])
    for row in table.rows:
        writer.writerow([_raw(row.get(c.key)) for c in table.columns])
    return buf.getvalue()


def render_json(report: Report) -> str:
    doc = {
        "format": "fertibench-report", "version": 1,
        "header": {k: v for k, v in report.header},
        "procedure": report.kind,
        "verdict": {"passed": report.passed, "partial": report.partial,
                    "reasons": report.reasons},
        "summary": report.summary,
        "summary_items": [{"label": label, "value": v, "unit": unit}
                          for label, v, unit, _spec in summary_items(report)],
        "tables": [{"title": t.title,
                    "columns": [{"key": c.key, "label": c.label} for c in t.columns],
                    "rows": [{c.key: r.get(c.key) for c in t.columns} for r in t.rows]}
                   for t in tables(report)],
        "points": report.points,
    }
    return json.dumps(clean(doc), sort_keys=True, indent=2, ensure_ascii=False,
                      allow_nan=False) + "\n"
