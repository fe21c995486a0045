"""Braille scatter plots (no plotting package): a calibration fit with its residuals, and
the precision θ of every catch of a constant-speed test.

Pure rendering, no Textual: each ``render_*`` returns Rich text of ``width`` x ``height``
cells (:class:`app.tui.plot.PlotView` draws one at its size). As in :mod:`app.tui.plot` a
cell holds 2 x 4 braille dots; the y axis (6 characters and ``│``) is on the left.

* :func:`render_fit`: first row the y axis title with its unit and the legend; then the
  measured points (a 3 x 3 square of dots centred on the point, an outlier a ``×``), the
  fitted line of each group dotted through its fitted values at the group's smallest and
  largest x, the group's name beside the line's right end (stacked in the order of the
  lines when they share a row); last row the x axis: the data's smallest and largest x at
  their columns and the title with its unit.
* :func:`render_residuals`: residual = measured - fit against the same x columns as
  :func:`render_fit` for the same points and width: a stem from the dashed zero line to
  each residual; the y range is symmetric about zero.
* :func:`render_theta`: θ [%] per catch as a bar from the bottom, one slot per planned
  catch (the chart fills as points arrive; with more catches than dot columns, as many
  as there are columns up to the latest), the pass line dotted; the legend in the x
  axis row.

Colour only repeats what the shapes say (outlier ``×``, group name at the line's end, a
failing bar ends under the pass line), so the plots read the same without colour.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from rich.cells import cell_len, set_cell_size
from rich.text import Text

from app.i18n import N_, _, field
from app.tui.plot import DOTS, nice_range

PALETTE = ("cyan", "magenta", "yellow", "green", "blue")
"""Styles of the groups (gates), in order of their values."""

_AXIS_W = 7  # y tick (6) + axis line (1)
_GUIDE, _LINE, _POINT, _OUTLIER = 1, 2, 3, 4  # who colours a shared cell (highest wins)
_PASS_STYLE, _OK_STYLE, _FAIL_STYLE = "yellow", "green", "bold red"


#: The axes the calibrations send (``calibration_save.fit_plot``; English, shown
#: translated), and the defaults of an axis without a label.
AXIS_LABELS = (N_("control voltage Vc"), N_("shaft speed n"), N_("discharge q"),
               N_("gate L"), N_("group"))


@dataclass(frozen=True)
class Axis:
    """An axis' ``label`` and ``unit``; ``title`` is ``label [unit]`` (the label in the
    current language)."""

    label: str
    unit: str = ""

    @property
    def title(self) -> str:
        label = _(self.label) if self.label else ""  # _(""): the catalog's header
        return f"{label} [{self.unit}]" if self.unit else label


@dataclass(frozen=True)
class FitPoint:
    """A measured point (``x``, ``y``), its ``fitted`` value and ``residual`` (``None``:
    left out of the fit), the ``outlier`` flag and the ``group`` (gate) it belongs to."""

    x: float
    y: float
    fitted: float | None = None
    residual: float | None = None
    outlier: bool = False
    group: float | None = None


def _finite(value: Any) -> bool:
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))


def _maybe(value: Any) -> float | None:
    return float(value) if _finite(value) else None


@dataclass(frozen=True)
class FitData:
    """A fit to draw: the points and the axes (the activate request's ``fit``)."""

    points: tuple[FitPoint, ...]
    x: Axis
    y: Axis
    group: Axis | None = None
    r2: float | None = None

    @classmethod
    def from_payload(cls, payload: Any) -> FitData | None:
        """From the engine's ``fit`` dict (``calibration_save.fit_plot``); ``None`` if it
        is not one. Points without a finite x and y are left out."""
        if not isinstance(payload, Mapping) or not isinstance(payload.get("points"), list):
            return None

        def axis(value: Any, default: str) -> Axis:
            if not isinstance(value, Mapping):
                return Axis(default)
            return Axis(field(value, "label") or default, str(value.get("unit") or ""))

        points = tuple(
            FitPoint(float(p["x"]), float(p["y"]), _maybe(p.get("fitted")),
                     _maybe(p.get("residual")), bool(p.get("outlier")), _maybe(p.get("group")))
            for p in payload["points"]
            if isinstance(p, Mapping) and _finite(p.get("x")) and _finite(p.get("y")))
        group = payload.get("group")
        return cls(points, axis(payload.get("x"), "x"), axis(payload.get("y"), "y"),
                   axis(group, "group") if isinstance(group, Mapping) else None,
                   _maybe(payload.get("r2")))


def clean_points(points: Iterable[FitPoint]) -> list[FitPoint]:
    """The points with a finite x and y; a non-finite fitted value or residual -> None."""
    return [FitPoint(p.x, p.y, _maybe(p.fitted), _maybe(p.residual), p.outlier, p.group)
            for p in points if _finite(p.x) and _finite(p.y)]


def _tick(value: float, signed: bool = False) -> str:
    value = 0.0 if value == 0 else value
    text = f"{value:.0f}" if abs(value) >= 100 else f"{value:.3g}"
    return f"+{text}" if signed and value > 0 else text


@dataclass(frozen=True)
class _Scale:
    """Value -> dot index in ``[0, n)`` (``flip``: 0 is the top)."""

    lo: float
    hi: float
    n: int
    flip: bool = False

    def __call__(self, value: float) -> int:
        index = round((value - self.lo) / ((self.hi - self.lo) or 1.0) * (self.n - 1))
        index = min(self.n - 1, max(0, index))
        return self.n - 1 - index if self.flip else index


class _Canvas:
    """``cols`` x ``rows`` braille cells; each cell keeps the style of its highest rank."""

    def __init__(self, cols: int, rows: int) -> None:
        self.cols, self.rows = max(1, cols), max(1, rows)
        self.w, self.h = self.cols * 2, self.rows * 4
        self._bits = [[0] * self.cols for _ in range(self.rows)]
        self._style = [[(0, "")] * self.cols for _ in range(self.rows)]

    def dot(self, x: int, y: int, style: str, rank: int) -> None:
        if 0 <= x < self.w and 0 <= y < self.h:
            row, col = y // 4, x // 2
            self._bits[row][col] |= DOTS[y % 4][x % 2]
            if rank >= self._style[row][col][0]:
                self._style[row][col] = (rank, style)

    def line(self, x0: int, y0: int, x1: int, y1: int, style: str, rank: int,
             dash: int = 0) -> None:
        """Dots from (x0, y0) to (x1, y1); ``dash``: runs of that many dots, gaps alike."""
        steps = max(abs(x1 - x0), abs(y1 - y0), 1)
        for i in range(steps + 1):
            if dash and (i // dash) % 2:
                continue
            self.dot(round(x0 + (x1 - x0) * i / steps), round(y0 + (y1 - y0) * i / steps),
                     style, rank)

    def mark(self, x: int, y: int, style: str, rank: int, cross: bool = False) -> None:
        """A 3 x 3 square of dots centred on (x, y), or a ``×`` of 5 dots."""
        offsets = (((0, 0), (-1, -1), (1, 1), (-1, 1), (1, -1)) if cross else
                   [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)])
        for dx, dy in offsets:
            self.dot(x + dx, y + dy, style, rank)

    def row(self, r: int) -> Text:
        out = Text()
        for bits, (__, style) in zip(self._bits[r], self._style[r], strict=True):
            out.append(chr(0x2800 + bits) if bits else " ", style=style if bits else "")
        return out


Legend = list[tuple[str, str]]


def _header(title: str, legends: Sequence[Legend], width: int) -> Text:
    """The title left, the first legend that fits right-aligned beside it."""
    out = Text(_crop(title, width), style="bold")
    for legend in legends:
        length = sum(cell_len(t) for t, __ in legend)
        if cell_len(title) + 2 + length <= width:
            out.append(" " * (width - cell_len(title) - length))
            for text, style in legend:
                out.append(text, style=style)
            break
    return out


def _body(canvas: _Canvas, ticks: Mapping[int, str], margin: int = 0,
          labels: Mapping[int, tuple[str, str]] | None = None) -> Text:
    out = Text(no_wrap=True, overflow="crop")
    for r in range(canvas.rows):
        out.append(ticks.get(r, "").rjust(_AXIS_W - 1)[-(_AXIS_W - 1):] + "│", style="dim")
        out.append_text(canvas.row(r))
        if margin:
            text, style = (labels or {}).get(r, ("", ""))
            out.append((" " + text).ljust(margin)[:margin], style=style)
        out.append("\n")
    return out


def _x_axis(cols: int, ticks: Sequence[tuple[int, str]], titles: Sequence[str]) -> Text:
    """Tick texts centred on their columns (while they do not overlap) and the first of
    ``titles`` that fits in the widest gap left; the last one alone if none fits."""
    chars = [" "] * cols  # one entry per cell ("" after a wide character)
    spans: list[tuple[int, int]] = []
    for col, text in ticks:
        start = min(max(0, col - len(text) // 2), max(0, cols - len(text)))
        if all(start > b or start + len(text) < a for a, b in spans) and len(text) <= cols:
            spans.append((start, start + len(text)))
            chars[start:start + len(text)] = text
    edges = [0, *sorted(x for s in spans for x in s), cols]
    gaps = [(edges[i], edges[i + 1]) for i in range(0, len(edges) - 1, 2)]
    a, b = max(gaps, key=lambda g: g[1] - g[0])
    title = next((t for t in titles if cell_len(t) + 2 <= b - a), None)
    if title is not None:
        start = a + (b - a - cell_len(title)) // 2
        chars[start:start + cell_len(title)] = _cells(title)
    else:
        last = _crop(titles[-1], cols)
        chars = _cells(last.center(cols - cell_len(last) + len(last)))
    return Text(" " * _AXIS_W + "".join(chars), style="dim")


def _cells(text: str) -> list[str]:
    """``text`` as one entry per terminal cell: a wide (CJK) character then ``""``."""
    out: list[str] = []
    for ch in text:
        out.append(ch)
        if cell_len(ch) == 2:
            out.append("")
    return out


def _crop(text: str, width: int) -> str:
    """``text`` cut to ``width`` cells (a wide character that does not fit is left out)."""
    if cell_len(text) <= width:
        return text
    return set_cell_size(text, max(0, width)).rstrip()


@dataclass(frozen=True)
class _Frame:
    """What the fit and the residual plots share: size, x scale, groups, right margin."""

    cols: int
    rows: int
    x: _Scale
    groups: tuple[float | None, ...]
    margin: int

    @classmethod
    def of(cls, points: Sequence[FitPoint], width: int, height: int) -> _Frame:
        groups = tuple(sorted({p.group for p in points if p.group is not None}))
        margin = max((len(f"{g:g}") for g in groups), default=-1) + 1
        cols = max(1, width - _AXIS_W - margin)
        xs = [p.x for p in points]
        lo, hi = nice_range(min(xs), max(xs))
        return cls(cols, max(1, height - 2), _Scale(lo, hi, cols * 2), groups or (None,),
                   margin)

    def style(self, group: float | None, palette: Sequence[str]) -> str:
        index = self.groups.index(group) if group in self.groups else 0
        return palette[index % len(palette)]

    def x_axis(self, points: Sequence[FitPoint], axis: Axis) -> Text:
        lo = min(p.x for p in points)
        hi = max(p.x for p in points)
        ticks = [(self.x(lo) // 2, _tick(lo))] + ([(self.x(hi) // 2, _tick(hi))] if hi > lo
                                                   else [])
        return _x_axis(self.cols, ticks, [axis.title])


def _stack_labels(ends: Sequence[tuple[int, float, float]], rows: int, frame: _Frame,
                  palette: Sequence[str]) -> dict[int, tuple[str, str]]:
    """Group names by row: at their line's end row (ends: dot row, fitted value, group),
    highest line first, pushed down (then back up) to one name a row."""
    order = sorted(ends, key=lambda e: (e[0], -e[1]))[:rows]
    placed: list[int] = []
    for dot, __, ___ in order:
        placed.append(max(dot // 4, placed[-1] + 1 if placed else 0))
    for i in range(len(placed) - 1, -1, -1):  # the bottom ones back inside, upwards
        placed[i] = min(placed[i], rows - len(placed) + i)
    return {row: (f"{g:g}", "bold " + frame.style(g, palette))
            for row, (__, ___, g) in zip(placed, order, strict=True)}


def render_fit(points: Iterable[FitPoint], width: int, height: int, *, x: Axis, y: Axis,
               group: Axis | None = None, palette: Sequence[str] = PALETTE) -> Text:
    """The measured points and fitted line(s) (see module doc)."""
    pts = clean_points(points)
    if not pts:
        return Text(_("no points to plot"), style="dim")
    frame = _Frame.of(pts, width, height)
    canvas = _Canvas(frame.cols, frame.rows)
    values = [p.y for p in pts] + [p.fitted for p in pts if p.fitted is not None]
    y_lo, y_hi = nice_range(min(values), max(values))
    ys = _Scale(y_lo, y_hi, canvas.h, flip=True)
    ends: list[tuple[int, float, float]] = []  # the lines' right ends
    for g in frame.groups:
        fitted = [p for p in pts if p.group == g and p.fitted is not None]
        if not fitted:
            continue
        a, b = min(fitted, key=lambda p: p.x), max(fitted, key=lambda p: p.x)
        canvas.line(frame.x(a.x), ys(a.fitted or 0.0), frame.x(b.x), ys(b.fitted or 0.0),
                    frame.style(g, palette), _LINE, dash=1)
        if g is not None:
            ends.append((ys(b.fitted or 0.0), b.fitted or 0.0, g))
    labels = _stack_labels(ends, canvas.rows, frame, palette)
    for p in pts:
        style = _FAIL_STYLE if p.outlier else "bold " + frame.style(p.group, palette)
        canvas.mark(frame.x(p.x), ys(p.y), style, _OUTLIER if p.outlier else _POINT,
                    cross=p.outlier)
    first = "bold " + palette[0]
    marks: Legend = [("■ " + _("measured"), first)]
    if any(p.outlier for p in pts):
        marks += [("  × " + _("outlier"), _FAIL_STYLE)]
    if group is None or frame.groups == (None,):
        legends = [marks + [("  ┄ " + _("fit"), palette[0])],
                   [(_("■ data ┄ fit"), first)]]
    else:
        names = [(f" ■{g:g}", frame.style(g, palette)) for g in frame.groups]
        legends = [marks + [(f"  ┄ {_('fit')} · {group.title}:", "")] + names,
                   marks + [(f"  {group.title}:", "")] + names,
                   [(f"{group.title}:", "")] + names]
    out = _header(y.title, legends, width)
    out.append("\n")
    out.append_text(_body(canvas, {0: _tick(y_hi), canvas.rows - 1: _tick(y_lo)},
                          frame.margin, labels))
    out.append_text(frame.x_axis(pts, x))
    return out


def render_residuals(points: Iterable[FitPoint], width: int, height: int, *, x: Axis,
                     y: Axis, palette: Sequence[str] = PALETTE) -> Text:
    """Residual = measured - fit against x (see module doc); ``y`` is the measured axis."""
    pts = clean_points(points)
    res = [p for p in pts if p.residual is not None]
    if not res:
        return Text(_("no residuals to plot (no fit)"), style="dim")
    frame = _Frame.of(pts, width, height)
    canvas = _Canvas(frame.cols, frame.rows)
    largest = max(abs(p.residual or 0.0) for p in res)
    limit = largest * 1.1 if largest > 0 else 1.0
    ys = _Scale(-limit, limit, canvas.h, flip=True)
    zero = ys(0.0)
    canvas.line(0, zero, canvas.w - 1, zero, "dim", _GUIDE, dash=2)
    for p in res:
        r = p.residual or 0.0
        style = _FAIL_STYLE if p.outlier else "bold " + frame.style(p.group, palette)
        rank = _OUTLIER if p.outlier else _POINT
        canvas.line(frame.x(p.x), zero, frame.x(p.x), ys(r), style, rank)
        canvas.mark(frame.x(p.x), ys(r), style, rank, cross=p.outlier)
    unit = f" {y.unit}" if y.unit else ""
    title = _("residual = measured − fit")
    title = f"{title} [{y.unit}]" if y.unit else title
    legends = [[(_("largest |residual| {value}").format(value=_tick(largest)) + unit, "")],
               [(_("max {value}").format(value=_tick(largest)) + unit, "")]]
    ticks = {0: _tick(limit, signed=True), canvas.rows - 1: _tick(-limit)}
    ticks[zero // 4] = "0"
    out = _header(title, legends, width)
    out.append("\n")
    out.append_text(_body(canvas, ticks, frame.margin))
    out.append_text(frame.x_axis(pts, x))
    return out


def theta_range(thetas: Sequence[float], pass_pct: float) -> tuple[float, float]:
    """The θ axis [%]: up to max(100, θ), down to a multiple of 5 at least 2.5 under the
    lowest θ and the pass line."""
    low = min(min(thetas), pass_pct) - 2.5
    return 5.0 * math.floor(low / 5.0), max(100.0, max(thetas))


def render_theta(thetas: Iterable[float], pass_pct: float, width: int, height: int, *,
                 slots: int | None = None) -> Text:
    """θ [%] per catch with the pass line (see module doc); ``slots``: the catches
    planned (the x axis), at least the number of ``thetas``."""
    values = [float(t) for t in thetas if _finite(t)]
    if not values:
        return Text(_("θ per catch: no catch weighed yet"), style="dim")
    canvas = _Canvas(width - _AXIS_W, max(1, height - 1))
    total = max(len(values), slots or 0)
    first = max(0, len(values) - canvas.w)  # index of the first slot shown
    shown = values[first:]
    n = min(canvas.w, total - first)  # slots shown
    lo, hi = theta_range(values, pass_pct)
    ys = _Scale(lo, hi, canvas.h, flip=True)
    slot = canvas.w / n
    bar = max(1, min(3, math.floor(slot) - 1))  # dots wide, a gap of one at least

    def left(i: int) -> int:
        return math.floor(i * slot + (slot - bar) / 2)

    for i, theta in enumerate(shown):
        style = _OK_STYLE if theta >= pass_pct else _FAIL_STYLE
        for xx in range(left(i), left(i) + bar):
            canvas.line(xx, canvas.h - 1, xx, ys(theta), style, _POINT)
    line = ys(pass_pct)
    canvas.line(0, line, canvas.w - 1, line, _PASS_STYLE, _GUIDE, dash=1)
    ticks = {line // 4: f"{_tick(pass_pct)} %", 0: f"{_tick(hi)} %",
             canvas.rows - 1: f"{_tick(lo)} %"}
    out = _body(canvas, ticks)
    titles = [_("catch · ┄ pass θ ≥ {pass_pct:g} % · {weighed} of {total} weighed").format(
                  pass_pct=pass_pct, weighed=len(values), total=total),
              _("catch · ┄ pass ≥ {pass_pct:g} %").format(pass_pct=pass_pct), _("catch")]
    ends = [(left(0) // 2, str(first + 1))] + ([(left(n - 1) // 2, str(first + n))]
                                               if n > 1 else [])
    out.append_text(_x_axis(canvas.cols, ends, titles))
    return out

