"""The HTML report: one self-contained, printable file (inline CSS and SVG, no scripts).

Every value from the run goes through ``html.escape`` (a material named ``<script>``
renders as text); a Content-Security-Policy forbids scripts and remote loads anyway.
``@media print`` drops the page margins and keeps tables and charts from splitting.
"""

from __future__ import annotations

from html import escape

from app.i18n import _, current_language, tag
from app.reports.model import Report
from app.reports.plots import plots
from app.reports.tables import Table, cell, show, summary_items, tables
from app.reports.words import LANGUAGE_META, language_line

__all__ = ["render_html"]

_CSS = """
body { font: 14px/1.4 system-ui, sans-serif; color: #111; margin: 2em auto; max-width: 1100px;
       padding: 0 1em; }
h1 { font-size: 1.5em; margin-bottom: 0.2em; }
h2 { font-size: 1.15em; border-bottom: 1px solid #bbb; margin-top: 1.6em; }
table { border-collapse: collapse; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 2px 8px; text-align: right; vertical-align: top; }
th { background: #f2f2f2; }
td.text, th.text { text-align: left; }
table.meta th { text-align: left; }
.verdict { font-weight: bold; font-size: 1.2em; padding: 4px 10px; display: inline-block; }
.pass { background: #dff0d8; color: #225522; }
.fail { background: #f8d7da; color: #7a1d25; }
.partial { color: #7a5b00; }
.charts svg { margin: 4px; border: 1px solid #ddd; }
.chart-title { font-weight: bold; font-size: 13px; }
.tick, .legend { font-size: 11px; }
.axis { font-size: 12px; }
footer { margin-top: 2em; color: #666; font-size: 0.85em; }
@media print {
  body { margin: 0; max-width: none; font-size: 11px; }
  h2 { break-after: avoid; }
  table, svg, .verdict { break-inside: avoid; }
  .charts svg { border: none; }
}
"""


def _table(t: Table) -> str:
    head = "".join(f"<th{_cls(c.key, t)}>{escape(c.label)}</th>" for c in t.columns)
    body = []
    for row in t.rows:
        tds = "".join(f"<td{_cls(c.key, t)}>{escape(show(row, c))}</td>"
                      for c in t.columns)
        body.append(f"<tr>{tds}</tr>")
    rows = "\n".join(body) if body else (f'<tr><td colspan="{len(t.columns)}" class="text">'
                                         + escape(_("no points yet")) + "</td></tr>")
    return (f"<h2>{escape(t.title)}</h2>\n<table>\n<thead><tr>{head}</tr></thead>\n"
            f"<tbody>\n{rows}\n</tbody>\n</table>")


def _cls(key: str, t: Table) -> str:
    textual = any(isinstance(r.get(key), str) for r in t.rows)
    return ' class="text"' if textual else ""


def render_html(report: Report) -> str:
    """The report as one HTML document (text)."""
    title = _("fertibench report {run_id}: {title}").format(run_id=report.run.get("id"),
                                                            title=report.title)
    meta = "\n".join(f'<tr><th>{escape(k)}</th><td class="text">{escape(v)}</td></tr>'
                     for k, v in report.header)
    verdict_cls = "pass" if report.passed else "fail"
    verdict = _("PASSED") if report.passed else _("NOT PASSED")
    partial_text = _("No stored result: the run is incomplete or was aborted; the summary "
                     "below is computed from the points stored so far.")
    partial = f'<p class="partial">{escape(partial_text)}</p>' if report.partial else ""
    reasons = "".join(f"<li>{escape(r)}</li>" for r in report.reasons)
    summary = "\n".join(
        f'<tr><th class="text">{escape(label)}</th><td>{escape(cell(value, spec))}</td>'
        f'<td class="text">{escape(unit)}</td></tr>'
        for label, value, unit, spec in summary_items(report))
    charts = "\n".join(plots(report))
    footer = _("fertibench report, run {run_id}; values as stored with the run (masses in g, "
               "speeds in r/min, flows in g/min per motor).").format(
                   run_id=report.run.get("id"))
    parts = [
        "<!DOCTYPE html>",
        f'<html lang="{tag()}">',
        "<head>",
        '<meta charset="utf-8">',
        f'<meta name="{LANGUAGE_META}" content="{current_language()}">',
        '<meta http-equiv="Content-Security-Policy" content="default-src \'none\'; '
        "style-src 'unsafe-inline'; img-src data:\">",
        f"<title>{escape(title)}</title>",
        f"<style>{_CSS}</style>",
        "</head>",
        "<body>",
        f"<h1>{escape(report.title)}</h1>",
        f'<p class="language">{escape(language_line())}</p>',
        f'<table class="meta">\n{meta}\n</table>',
        "<h2>" + escape(_("Verdict")) + "</h2>",
        f'<p><span class="verdict {verdict_cls}">{verdict}</span></p>',
        partial,
        f"<ul>{reasons}</ul>" if reasons else "",
        "<h2>" + escape(_("Summary")) + "</h2>",
        f"<table>\n{summary}\n</table>",
        *(_table(t) for t in tables(report)),
        "<h2>" + escape(_("Plots")) + "</h2>",
        f'<div class="charts">\n{charts}\n</div>' if charts
        else "<p>" + escape(_("No data to plot.")) + "</p>",
        f"<footer>{escape(footer)}</footer>",
        "</body>",
        "</html>",
    ]
    return "\n".join(p for p in parts if p) + "\n"
