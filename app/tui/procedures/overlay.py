"""F5's overlay of a ``compare-bench`` run: the responses of every controller to the
latest case, drawn over each other (braille plot of :mod:`app.tui.plot`).

Each stored row carries a decimated trace (time from the step [s], measured signal and,
on the simulator, the truth); the plot shows the truth where there is one, else the
measured signal, one colour per controller, the target dotted. The x axis runs from the
step (0 s) to the hold.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from rich.cells import cell_len, set_cell_size
from rich.text import Text

from app.i18n import _
from app.tui.plot import Series, nice_range, render_plot

__all__ = ["overlay_rows", "render_overlay", "STYLES"]

STYLES = ("cyan", "magenta", "green", "yellow", "red", "blue")


def overlay_rows(points: Iterable[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The rows of the latest case that has a trace, in run order."""
    rows = [p for p in points if p.get("type") == "compare_step" and p.get("trace")]
    if not rows:
        return []
    target = rows[-1].get("target")
    return [p for p in rows if p.get("target") == target]


def crop_cells(text: str, width: int) -> str:
    """``text`` cut to ``width`` terminal cells (a CJK character takes two)."""
    return set_cell_size(text, max(0, width)) if cell_len(text) > width else text


def _values(row: Mapping[str, Any]) -> tuple[list[float], list[float], bool]:
    trace = row["trace"]
    truth = trace.get("truth") or []
    use_truth = bool(truth) and all(x is not None for x in truth)
    values = truth if use_truth else trace.get("measured") or []
    return ([float(t) for t in trace.get("t_s") or []],
            [math.nan if v is None else float(v) for v in values], use_truth)


def render_overlay(rows: list[Mapping[str, Any]], width: int, height: int) -> Text:
    """The overlay as Rich text of ``width`` x ``height`` cells."""
    if not rows:
        return Text(_("responses: no step done yet"), style="dim")
    times, __, ___ = _values(rows[0])
    target = float(rows[0].get("target") or 0.0)
    series, on_truth = [], True
    for i, row in enumerate(rows):
        __, values, truth = _values(row)
        on_truth = on_truth and truth
        series.append(Series(values[:len(times)], str(row.get("controller")),
                             STYLES[i % len(STYLES)]))
    series.append(Series([target] * len(times), _("target"), "dim", dashed=True))
    hold = times[-1] if times else 1.0
    finite = [v for s in series for v in s.values if math.isfinite(v)]
    y_range = nice_range(min([0.0, *finite]), max(finite)) if finite else (0.0, 1.0)
    text = render_plot(times, series, width, max(2, height - 1), hold or 1.0, y_range,
                       str(rows[0].get("unit") or ""))
    lines = text.split("\n")
    body = Text("\n").join(lines[:-1])  # the trend plot's "-N s ... now" line replaced
    what = _("truth") if on_truth else _("measured")
    step = _("step to {case} ({what})").format(case=rows[0].get("case"), what=what)
    axis = crop_cells(f"0 s{'':^3}{step}{'':^3}{hold:g} s", width)
    body.append("\n" + axis, style="dim")
    legend = Text("\n", no_wrap=True, overflow="crop")
    for s in series[:-1]:
        legend.append(f"━ {s.label}  ", style=s.style)
    legend.append("┄ " + _("target"), style="dim")
    body.append_text(legend)
    return body
