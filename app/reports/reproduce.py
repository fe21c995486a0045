"""The papers reproduced: tables and figures of both papers beside ours, as HTML or
Markdown (``fertibench reproduce``).

The data come from :mod:`app.reports.paper_granular` and :mod:`app.reports.paper_liquid`
(every number computed by the code that runs, seeded); this module only lays them out.
Same conventions as the run reports (:mod:`app.reports.html`): one self-contained file,
inline CSS and hand-written SVG (:func:`app.reports.svg.chart`), every value escaped, a
Content-Security-Policy that forbids scripts, no clock or random id in the output -- the
same seed gives the same bytes.

A paper table is rendered with the columns of :data:`PAPER_COLUMNS`: the quantity, the
paper's printed value, ours on the paper's model, ours on the simulated bench, and the
explanation of the difference. Extra tables (e.g. the fair-baseline comparison) carry
their own columns.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from html import escape

from app.i18n import N_, _, current_language, render, tag
from app.reports.svg import Series, chart
from app.reports.words import LANGUAGE_META, language_line
from control.text import Msg

__all__ = ["PAPER_COLUMNS", "Figure", "PaperTable", "Reproduction", "render_html",
           "render_md"]

PAPER_COLUMNS = (N_("quantity"), N_("paper"), N_("ours: paper's model"),
                 N_("ours: simulated bench"), N_("explanation"))
#: The budgets table's columns.
BUDGET_COLUMNS = (N_("search"), N_("paper"), N_("ours"))


@dataclass(frozen=True)
class PaperTable:
    """One table: ``id`` (stable anchor, e.g. ``granular-table-2``), its rows of text."""

    id: str
    title: str
    rows: Sequence[Sequence[str]]
    columns: Sequence[str] = PAPER_COLUMNS
    note: str = ""

    def __post_init__(self) -> None:
        for row in self.rows:
            if len(row) != len(self.columns):
                raise ValueError(Msg("table {id}: row {row!r} has {row_len} cells, expected "
                                     "{columns}",
                                     id=self.id, row=row, row_len=len(row),
                                     columns=len(self.columns)))


@dataclass(frozen=True)
class Figure:
    """One chart: ``id`` (stable anchor), axis labels, series, a caption."""

    id: str
    title: str
    x_label: str
    y_label: str
    series: Sequence[Series]
    caption: str = ""
    hlines: Sequence[tuple[float, str]] = ()


@dataclass(frozen=True)
class Section:
    """One paper: its title, what was run (setting), its tables and figures."""

    id: str
    title: str
    setting: Sequence[str]
    tables: Sequence[PaperTable]
    figures: Sequence[Figure]


@dataclass(frozen=True)
class Reproduction:
    """The whole report: sections, the seed, the budgets used, and the run's facts."""

    seed: int
    sections: Sequence[Section]
    budgets: Sequence[tuple[str, str, str]]  # (search, paper's budget, ours)
    facts: dict[str, float] = field(default_factory=dict)


_CSS = """
body { font: 14px/1.4 system-ui, sans-serif; color: #111; margin: 2em auto; max-width: 1200px;
       padding: 0 1em; }
h1 { font-size: 1.5em; }
h2 { font-size: 1.3em; border-bottom: 2px solid #888; margin-top: 2em; }
h3 { font-size: 1.1em; border-bottom: 1px solid #bbb; margin-top: 1.4em; }
table { border-collapse: collapse; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 2px 8px; text-align: left; vertical-align: top; }
th { background: #f2f2f2; }
td.explanation { max-width: 34em; font-size: 0.92em; }
figure { margin: 1em 0; }
figcaption { font-size: 0.9em; color: #333; max-width: 720px; }
.chart-title { font-weight: bold; font-size: 13px; }
.tick, .legend { font-size: 11px; }
.axis { font-size: 12px; }
@media print {
  body { margin: 0; max-width: none; font-size: 11px; }
  table, svg, figure { break-inside: avoid; }
}
"""


def _html_table(t: PaperTable) -> str:
    r = render
    head = "".join(f"<th>{escape(_(c))}</th>" for c in t.columns)
    body = []
    for row in t.rows:
        cells = []
        for c, value in zip(t.columns, row, strict=True):
            cls = ' class="explanation"' if c == "explanation" else ""
            cells.append(f"<td{cls}>{escape(r(value))}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    note = f"<p>{escape(r(t.note))}</p>\n" if t.note else ""
    return (f'<h3 id="{escape(t.id)}">{escape(r(t.title))}</h3>\n{note}'
            f'<table class="paper-table" data-table="{escape(t.id)}">\n'
            f"<thead><tr>{head}</tr></thead>\n<tbody>\n" + "\n".join(body)
            + "\n</tbody>\n</table>")


def _series(f: Figure) -> list[Series]:
    """The figure's series with their names in the current language."""
    return [replace(s, name=render(s.name)) for s in f.series]


def _html_figure(f: Figure) -> str:
    svg = chart(render(f.title), render(f.x_label), render(f.y_label), _series(f),
                hlines=[(y, render(label)) for y, label in f.hlines])
    cap = f"<figcaption>{escape(render(f.caption))}</figcaption>\n" if f.caption else ""
    return f'<figure id="{escape(f.id)}" data-figure="{escape(f.id)}">\n{svg}\n{cap}</figure>'


def _budgets(rep: Reproduction) -> PaperTable:
    return PaperTable("budgets", _("Search budgets: the paper's and ours"),
                      [list(b) for b in rep.budgets], columns=BUDGET_COLUMNS)


def render_html(rep: Reproduction) -> str:
    """The reproduction as one HTML document (text), in the current language (its
    frame: headings, column headers, footer), which it names."""
    intro = _("Seed {seed}. Every value below is computed by this program's code "
              "(control/, the same functions the engine and the tuners run); the paper's "
              "values are as printed.").format(seed=rep.seed)
    parts = [
        "<!DOCTYPE html>", f'<html lang="{tag()}">', "<head>", '<meta charset="utf-8">',
        f'<meta name="{LANGUAGE_META}" content="{current_language()}">',
        '<meta http-equiv="Content-Security-Policy" content="default-src \'none\'; '
        "style-src 'unsafe-inline'; img-src data:\">",
        "<title>" + escape(_("fertibench: the papers reproduced")) + "</title>",
        f"<style>{_CSS}</style>", "</head>", "<body>",
        "<h1>" + escape(_("The papers reproduced")) + "</h1>",
        f'<p class="language">{escape(language_line())}</p>',
        f"<p>{escape(intro)}</p>",
        _html_table(_budgets(rep)),
    ]
    for s in rep.sections:
        parts.append(f'<h2 id="{escape(s.id)}">{escape(render(s.title))}</h2>')
        parts.append("<ul>" + "".join(f"<li>{escape(render(x))}</li>" for x in s.setting)
                     + "</ul>")
        parts += [_html_table(t) for t in s.tables]
        parts += [_html_figure(f) for f in s.figures]
    footer = _("fertibench reproduce; deterministic for a given seed.")
    parts += [f"<footer>{escape(footer)}</footer>", "</body>", "</html>"]
    return "\n".join(parts) + "\n"


def _md_cell(text: str) -> str:
    return render(text).replace("|", "\\|").replace("\n", " ")


def _md_table(t: PaperTable) -> str:
    lines = [f"### {render(t.title)}", ""]
    if t.note:
        lines += [render(t.note), ""]
    lines.append("| " + " | ".join(_md_cell(_(c)) for c in t.columns) + " |")
    lines.append("|" + "---|" * len(t.columns))
    lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in t.rows]
    return "\n".join(lines)


def _md_figure(f: Figure) -> str:
    """A figure in Markdown: its caption and the series' end points (no image)."""
    head = _("**Figure: {title}** ({x_label} vs {y_label}). {caption}").format(
        title=render(f.title), x_label=render(f.x_label), y_label=render(f.y_label),
        caption=render(f.caption))
    lines = [head.rstrip(), ""]
    for s in _series(f):
        pts = [(x, y) for x, y in s.points if x is not None and y is not None]
        if pts:
            lines.append(_("- {name}: {count} points, last ({x:.4g}, {y:.4g})").format(
                name=s.name, count=len(pts), x=pts[-1][0], y=pts[-1][1]))
    return "\n".join(lines)


def render_md(rep: Reproduction) -> str:
    """The reproduction as Markdown (tables; figures as captions with their series)."""
    intro = _("Seed {seed}. The HTML variant draws the figures (`fertibench reproduce "
              "--format html`).").format(seed=rep.seed)
    out = ["# " + _("The papers reproduced"), "", language_line(),
           f"<!-- fertibench-language: {current_language()} -->", "", intro, "",
           _md_table(_budgets(rep))]
    for s in rep.sections:
        out += ["", f"## {render(s.title)}", ""] + [f"- {render(x)}" for x in s.setting]
        for t in s.tables:
            out += ["", _md_table(t)]
        for f in s.figures:
            out += ["", _md_figure(f)]
    return "\n".join(out) + "\n"
