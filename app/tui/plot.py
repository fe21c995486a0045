"""A small braille trend plot (no plotting package): one or two series over a time window.

Each terminal cell holds 2 x 4 braille dots, so a 40 x 6 cell area is an 80 x 24 dot
canvas. The y axis is labelled at the top and bottom rows in the series' unit, the last
row says the window (``-60 s ... now``). A series can be drawn dashed (every other
2-dot column left out) so two series stay apart without colour; the legend names them.

:class:`PlotView` draws any ``(width, height) -> Text`` renderer at its size (the
scatter plots of :mod:`app.tui.procedures.scatter`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from rich.cells import cell_len
from rich.text import Text
from textual.widget import Widget

from app.i18n import N_, _

#: Bit of each dot in a braille cell, indexed [row][column] (U+2800 + bits).
DOTS = ((0x01, 0x08), (0x02, 0x10), (0x04, 0x20), (0x40, 0x80))
_AXIS_W = 7  # y label (6) + axis line (1)


@dataclass(frozen=True)
class Series:
    """One line: ``values`` (same length as the times), legend ``label``, Rich ``style``,
    ``dashed`` to draw it dotted."""

    values: Sequence[float]
    label: str
    style: str
    dashed: bool = False


def nice_range(lo: float, hi: float) -> tuple[float, float]:
    """A y range around [lo, hi] with a little head-room; never empty."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return 0.0, 1.0
    if hi - lo < 1e-9:
        pad = max(abs(hi) * 0.1, 1.0)
        return lo - pad, hi + pad
    pad = (hi - lo) * 0.08
    low = lo - pad
    if lo >= 0.0 and low < 0.0:
        low = 0.0
    return low, hi + pad


def _label(value: float) -> str:
    text = f"{value:.0f}" if abs(value) >= 100 else f"{value:.3g}"
    return text.rjust(_AXIS_W - 1)[: _AXIS_W - 1]


def render_plot(times: Sequence[float], series: Sequence[Series], width: int, height: int,
                window_s: float, y_range: tuple[float, float] | None = None,
                unit: str = "") -> Text:
    """The plot as Rich text of ``width`` x ``height`` cells (see module doc)."""
    rows = max(1, height - 1)
    cols = max(1, width - _AXIS_W)
    px_w, px_h = cols * 2, rows * 4
    if y_range is None:
        finite = [v for s in series for v in s.values if math.isfinite(v)]
        y_range = nice_range(min(finite), max(finite)) if finite else (0.0, 1.0)
    y_lo, y_hi = y_range
    span = (y_hi - y_lo) or 1.0
    t_end = times[-1] if times else 0.0
    t_start = t_end - window_s
    cells: list[list[tuple[int, int]]] = [[(0, -1)] * cols for _ in range(rows)]
    for index, s in enumerate(series):
        last_y: int | None = None
        last_x: int | None = None
        for t, v in zip(times, s.values, strict=False):
            if not math.isfinite(v) or t < t_start:
                last_y = None
                continue
            x = min(px_w - 1, max(0, round((t - t_start) / window_s * (px_w - 1))))
            y = min(px_h - 1, max(0, round((y_hi - v) / span * (px_h - 1))))
            ys = [y] if last_y is None or last_x is None or x - last_x > 2 else range(
                min(y, last_y), max(y, last_y) + 1)
            last_x, last_y = x, y
            if s.dashed and (x // 2) % 2:
                continue
            for yy in ys:
                row, col = yy // 4, x // 2
                bits, owner = cells[row][col]
                bits |= DOTS[yy % 4][x % 2]
                owner = index if owner in (-1, index) else len(series)  # shared cell
                cells[row][col] = (bits, owner)
    out = Text(no_wrap=True, overflow="crop")
    for r in range(rows):
        label = _label(y_hi) if r == 0 else _label(y_lo) if r == rows - 1 else ""
        out.append(label.rjust(_AXIS_W - 1) + "│", style="dim")
        for bits, owner in cells[r]:
            if bits == 0:
                out.append(" ")
            else:
                style = series[owner].style if owner < len(series) else "bold"
                out.append(chr(0x2800 + bits), style=style)
        out.append("\n")
    left = f"-{window_s:.0f} s"
    right = _("now")
    middle = max(1, cols - len(left) - cell_len(right))
    u = f" [{unit}]" if unit else ""
    candidates = ("  ".join(f"{'┄' if s.dashed else '━'} {s.label}" for s in series) + u,
                  " ".join(f"{'┄' if s.dashed else '━'}{s.label}" for s in series) + u,
                  " ".join(f"{'┄' if s.dashed else '━'}{s.label}" for s in series), "")
    legend = next(c for c in candidates if cell_len(c) + 2 <= middle)
    bottom = left + _center(legend, middle) + right
    out.append(" " * _AXIS_W + bottom[:cols], style="dim")
    return out


def _center(text: str, width: int) -> str:
    """``text`` centred in ``width`` terminal cells (``str.center`` for one-cell text)."""
    cells = cell_len(text)
    if cells == len(text):
        return text.center(width)
    room = max(0, width - cells)
    return " " * (room // 2) + text + " " * (room - room // 2)


class TrendPlot(Widget):
    """Widget around :func:`render_plot`; feed it with :meth:`set_data`."""

    DEFAULT_CSS = """
    TrendPlot { height: 8; }
    """

    def __init__(self, *, window_s: float = 60.0, unit: str = "",
                 y_range: tuple[float, float] | None = None, id: str | None = None,
                 classes: str | None = None) -> None:
        super().__init__(id=id, classes=classes)
        self.window_s = window_s
        self.unit = unit
        self.y_range = y_range
        self._times: Sequence[float] = ()
        self._series: Sequence[Series] = ()

    def set_data(self, times: Sequence[float], series: Sequence[Series]) -> None:
        """Replace the plotted data and redraw."""
        self._times = times
        self._series = series
        self.refresh()

    def render(self) -> Text:
        if not self._series:
            return Text(_("no data yet"), style="dim")
        return render_plot(self._times, self._series, self.size.width, self.size.height,
                           self.window_s, self.y_range, self.unit)


class PlotView(Widget):
    """Draws ``draw(width, height) -> Text`` at the widget's size (:meth:`set_draw`)."""

    DEFAULT_CSS = """
    PlotView { height: 8; }
    """

    def __init__(self, draw: Callable[[int, int], Text] | None = None, *,
                 empty: str = N_("no data yet"), id: str | None = None,
                 classes: str | None = None) -> None:
        super().__init__(id=id, classes=classes)
        self._draw = draw
        self.empty = empty

    def set_draw(self, draw: Callable[[int, int], Text] | None) -> None:
        """Replace what is drawn and redraw."""
        self._draw = draw
        self.refresh()

    def render(self) -> Text:
        if self._draw is None:  # ``empty``: English (marked) or already translated
            return Text(_(self.empty), style="dim")
        return self._draw(self.size.width, self.size.height)
