"""Small, dependency-free SVG charts for the HTML report (inline, deterministic).

One function, :func:`chart`: line and scatter series on linear axes with "nice" ticks,
optional shaded x-intervals (catch windows) and horizontal reference lines (limits).
Every text is escaped; coordinates are printed with fixed decimals so the same data
always gives the same bytes. Colours are attributes (not CSS) so printing keeps them.
"""

from __future__ import annotations

import math
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass, field
from html import escape
from typing import TypeGuard

__all__ = ["Series", "chart", "PALETTE"]

PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b")
_W, _H = 720, 300
_M_LEFT, _M_RIGHT, _M_TOP, _M_BOTTOM = 64, 200, 30, 44


@dataclass(frozen=True)
class Series:
    """A named series of (x, y) points drawn as ``line`` or ``scatter``; ``dashed`` lines
    are for fits and references. Points with a None/non-finite coordinate are skipped
    (a line is broken there)."""

    name: str
    points: Sequence[tuple[float | None, float | None]]
    kind: str = "line"
    dashed: bool = False
    color: str | None = None


@dataclass(frozen=True)
class _Axis:
    lo: float
    hi: float
    ticks: list[float] = field(default_factory=list)


def _finite(v: float | None) -> TypeGuard[float]:
    """A real, finite number (for mypy, a ``float`` where it holds)."""
    return v is not None and isinstance(v, (int, float)) and math.isfinite(v)


def _nice_step(span: float, count: int) -> float:
    raw = span / max(count, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if raw <= m * mag:
            return m * mag
    return 10.0 * mag


def _axis(values: list[float], *, include_zero: bool = False, count: int = 5) -> _Axis:
    lo, hi = (min(values), max(values)) if values else (0.0, 1.0)
    if include_zero:
        lo, hi = min(lo, 0.0), max(hi, 0.0)
    if hi - lo < 1e-12 * max(1.0, abs(hi)):
        pad = abs(hi) * 0.05 or 1.0
        lo, hi = lo - pad, hi + pad
    pad = (hi - lo) * 0.04  # a little air, without snapping the ends out to a whole step
    lo, hi = (lo if include_zero and lo == 0.0 else lo - pad), hi + pad
    step = _nice_step(hi - lo, count)
    first = math.ceil(lo / step - 1e-9)
    ticks = [k * step for k in range(first, math.floor(hi / step + 1e-9) + 1)]
    return _Axis(lo, hi, ticks)


def _label(v: float) -> str:
    text = f"{v:.6g}"
    return "0" if text in ("-0", "-0.0") else text


def _f(v: float) -> str:
    return f"{v:.1f}"


def chart(title: str, x_label: str, y_label: str, series: Sequence[Series], *,
          shade: Sequence[tuple[float, float]] = (),
          hlines: Sequence[tuple[float, str]] = (), y_zero: bool = False,
          width: int = _W, height: int = _H) -> str:
    """An ``<svg>`` element (text) with the series, axes, legend and title."""
    xs = [x for s in series for x, y in s.points if _finite(x) and _finite(y)]
    ys = [y for s in series for x, y in s.points if _finite(x) and _finite(y)]
    xs += [v for a, b in shade for v in (a, b)]
    ys += [y for y, _ in hlines]
    ax, ay = _axis(xs), _axis(ys, include_zero=y_zero)
    pw, ph = width - _M_LEFT - _M_RIGHT, height - _M_TOP - _M_BOTTOM

    def px(x: float) -> float:
        return _M_LEFT + (x - ax.lo) / (ax.hi - ax.lo) * pw

    def py(y: float) -> float:
        return _M_TOP + ph - (y - ay.lo) / (ay.hi - ay.lo) * ph

    out = [f'<svg xmlns="http://www.w3.org/2000/svg" class="chart" width="{width}" '
           f'height="{height}" viewBox="0 0 {width} {height}" role="img" '
           f'aria-label="{escape(title)}">',
           f'<title>{escape(title)}</title>',
           f'<text x="{_M_LEFT}" y="18" class="chart-title">{escape(title)}</text>',
           f'<rect x="{_M_LEFT}" y="{_M_TOP}" width="{pw}" height="{ph}" fill="#fff" '
           'stroke="#888"/>']
    for a, b in shade:
        x0, x1 = px(max(a, ax.lo)), px(min(b, ax.hi))
        out.append(f'<rect x="{_f(x0)}" y="{_M_TOP}" width="{_f(max(x1 - x0, 0.5))}" '
                   f'height="{ph}" fill="#e8f0fb"/>')
    for t in ax.ticks:
        x = px(t)
        out.append(f'<line x1="{_f(x)}" y1="{_M_TOP + ph}" x2="{_f(x)}" y2="{_M_TOP + ph + 4}" '
                   'stroke="#444"/>')
        out.append(f'<text x="{_f(x)}" y="{_M_TOP + ph + 16}" text-anchor="middle" '
                   f'class="tick">{escape(_label(t))}</text>')
    for t in ay.ticks:
        y = py(t)
        out.append(f'<line x1="{_M_LEFT}" y1="{_f(y)}" x2="{_M_LEFT + pw}" y2="{_f(y)}" '
                   'stroke="#eee"/>')
        out.append(f'<text x="{_M_LEFT - 6}" y="{_f(y + 4)}" text-anchor="end" '
                   f'class="tick">{escape(_label(t))}</text>')
    out.append(f'<text x="{_f(_M_LEFT + pw / 2)}" y="{height - 8}" text-anchor="middle" '
               f'class="axis">{escape(x_label)}</text>')
    out.append(f'<text x="14" y="{_f(_M_TOP + ph / 2)}" text-anchor="middle" class="axis" '
               f'transform="rotate(-90 14 {_f(_M_TOP + ph / 2)})">{escape(y_label)}</text>')
    for y, name in hlines:
        out.append(f'<line x1="{_M_LEFT}" y1="{_f(py(y))}" x2="{_M_LEFT + pw}" '
                   f'y2="{_f(py(y))}" stroke="#d62728" stroke-dasharray="6 3"/>')
        out.append(f'<text x="{_M_LEFT + pw - 4}" y="{_f(py(y) - 4)}" text-anchor="end" '
                   f'class="tick" fill="#d62728">{escape(name)}</text>')
    for i, s in enumerate(series):
        color = s.color or PALETTE[i % len(PALETTE)]
        if s.kind == "scatter":
            for point_x, point_y in s.points:
                if _finite(point_x) and _finite(point_y):
                    out.append(f'<circle cx="{_f(px(point_x))}" cy="{_f(py(point_y))}" r="3.5" '
                               f'fill="{color}"/>')
        else:
            dash = ' stroke-dasharray="5 4"' if s.dashed else ""
            for run in _runs(s.points):
                pts = " ".join(f"{_f(px(x))},{_f(py(y))}" for x, y in run)
                out.append(f'<polyline points="{pts}" fill="none" stroke="{color}" '
                           f'stroke-width="1.6"{dash}/>')
        ly = _M_TOP + 12 + 18 * i
        lx = _M_LEFT + pw + 12
        if s.kind == "scatter":
            out.append(f'<circle cx="{lx + 8}" cy="{ly - 4}" r="3.5" fill="{color}"/>')
        else:
            dash = ' stroke-dasharray="5 3"' if s.dashed else ""
            out.append(f'<line x1="{lx}" y1="{ly - 4}" x2="{lx + 16}" y2="{ly - 4}" '
                       f'stroke="{color}" stroke-width="2"{dash}/>')
        out.append(f'<text x="{lx + 22}" y="{ly}" class="legend">{escape(_short(s.name))}</text>')
    out.append("</svg>")
    return "\n".join(out)


def _short(name: str, limit: int = 30) -> str:
    """Legend text cut to fit the legend column (the full name stays in the table);
    ``limit`` in Latin character widths, a CJK character counting two."""
    if _width(name) <= limit:
        return name
    out, used = [], 0
    for ch in name:
        w = _width(ch)
        if used + w > limit - 1:
            break
        out.append(ch)
        used += w
    return "".join(out) + "…"


def _width(text: str) -> int:
    """Display width in Latin character widths (East Asian wide/full-width: two)."""
    return sum(2 if unicodedata.east_asian_width(c) in ("W", "F") else 1 for c in text)


def _runs(points: Sequence[tuple[float | None, float | None]]) -> list[list[tuple[float, float]]]:
    """Split a line at missing values."""
    runs: list[list[tuple[float, float]]] = [[]]
    for x, y in points:
        if _finite(x) and _finite(y):
            runs[-1].append((float(x), float(y)))
        elif runs[-1]:
            runs.append([])
    return [r for r in runs if r]
