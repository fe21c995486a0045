"""The ``activate`` dialog of a calibration procedure: :class:`ActivateScreen` shows the
calibration diff (``proposed`` = ``calibration_diff``): old and new coefficients side by
side and what they mean at the current target -- flow, shaft speed, voltage -- then
Activate or Keep current. When the diff has the fit (``fit``,
``calibration_save.fit_plot``) the dialog opens on its picture instead: the measured
points with the fitted line(s) and the residuals (:mod:`app.tui.procedures.scatter`);
``v`` switches between the picture and the numbers. Dismisses with ``{"kind": "activate",
"data": {"activate": bool}}`` or ``None``.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import partial
from typing import Any

from rich.console import JustifyMethod
from rich.table import Table
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.content import Content
from textual.screen import ModalScreen
from textual.widgets import Button, ContentSwitcher, Static

from app.tui.plot import PlotView
from app.tui.procedures.scatter import FitData, render_fit, render_residuals
from app.tui.state import fmt, subtable
from app.tui.widgets import PlainLabel


def _num(value: Any, spec: str = ".4g") -> str:
    return fmt(value, spec) if isinstance(value, int | float) else "—"


def diff_table(diff: Mapping[str, Any]) -> Table:
    """The coefficients that change, old vs new, with the change (the unchanged ones are
    named in one last row)."""
    table = Table(box=None, pad_edge=False, show_edge=False, expand=False)
    columns: tuple[tuple[str, JustifyMethod], ...] = (
        ("coefficient", "left"), ("old", "right"), ("new", "right"), ("change", "right"),
        ("unit", "left"))
    for name, justify in columns:
        table.add_column(name, justify=justify)
    same = []
    for row in diff.get("coefficients") or ():
        if not isinstance(row, dict):
            continue
        if row.get("old") == row.get("new"):
            same.append(str(row.get("name")))
            continue
        pct = row.get("change_pct")
        change = _num(row.get("change"), "+.4g")
        if isinstance(pct, int | float):
            change += f" ({pct:+.1f} %)"
        table.add_row(Text(str(row.get("name")), style="bold"), _num(row.get("old")),
                      _num(row.get("new")), change, str(row.get("unit")))
    if same:
        table.caption = f"unchanged: {', '.join(same)}"
        table.caption_justify = "left"
    return table


def plant_lines(diff: Mapping[str, Any]) -> list[str]:
    """An identified plant model's diff: its fit and 95 % intervals, and what "live"
    changes (app.engine.plant_models)."""
    ci = [f"{row.get('name')} ±{_num(row.get('ci'), '.2g')} {row.get('unit')}"
          for row in diff.get("coefficients") or () if isinstance(row, dict)
          and isinstance(row.get("ci"), int | float)]
    return [f"Fit R² {fmt(diff.get('r2'), '.5f')}; 95 % intervals: {', '.join(ci) or '—'}",
            "Live: the controller's model takes this plant (old: what it assumes now)."]


def meaning_lines(diff: Mapping[str, Any]) -> list[str]:
    """What the change means at the current target: speed and voltage each calibration
    commands for it, and what the old settings actually deliver if the new one is right.
    A plant model's diff (``kind`` plant) gives :func:`plant_lines` instead."""
    if diff.get("kind") == "plant":
        return plant_lines(diff)
    at = subtable(diff, "at")
    lines = [f"At the target {fmt(at.get('flow_g_min'), '.1f', 'g/min')} per motor, gate "
             f"{fmt(at.get('gate_mm'), 'g', 'mm')}:"]
    for label in ("old", "new"):
        point = subtable(diff, label)
        text = (f"  {label}: shaft {fmt(point.get('speed_rpm'), '.2f', 'r/min')}, "
                f"voltage {fmt(point.get('voltage_v'), '.3f', 'V')}")
        if point.get("reachable") is False:
            text += f" — NOT reachable: {point.get('reason')}"
        lines.append(text)
    delivered = diff.get("delivered_with_old_g_min")
    if isinstance(delivered, int | float):
        lines.append(f"  with the old calibration the rig delivers "
                     f"{delivered:.1f} g/min ({fmt(diff.get('delivered_error_pct'), '+.1f', '%')}"
                     " off the target), if the new one is right")
    return lines


def fit_summary(diff: Mapping[str, Any], fit: FitData) -> list[str]:
    """Two lines over the fit's picture: points, R², outliers (at which x); and the
    change at the target (voltage and shaft speed, old -> new)."""
    outliers = [f"{p.x:.4g} {fit.x.unit}".strip()
                + (f" ({p.group:g} {fit.group.unit})" if fit.group and p.group is not None
                   else "") for p in fit.points if p.outlier]
    first = (f"{len(fit.points)} points, R² {fmt(fit.r2, '.5f')}, "
             + (f"outlier(s) at {', '.join(outliers[:3])}" if outliers else "no outliers")
             + (f" and {len(outliers) - 3} more" if len(outliers) > 3 else ""))
    old, new = subtable(diff, "old"), subtable(diff, "new")
    second = (f"At the target: voltage {_num(old.get('voltage_v'), '.3f')} → "
              f"{_num(new.get('voltage_v'), '.3f')} V, shaft {_num(old.get('speed_rpm'), '.2f')}"
              f" → {_num(new.get('speed_rpm'), '.2f')} r/min")
    if new.get("reachable") is False:
        second += " (NOT reachable)"
    return [first, second]


class ActivateScreen(ModalScreen[dict[str, Any] | None]):
    """Activate a saved calibration or keep the current one (see module doc)."""

    BINDINGS = [
        Binding("a", "answer(True)", "Activate", show=False),
        Binding("k", "answer(False)", "Keep current", show=False),
        Binding("v", "switch_view", "Picture/numbers", show=False),
        Binding("escape", "cancel", "Later", show=False),
    ]

    def __init__(self, awaiting: Mapping[str, Any]) -> None:
        super().__init__(classes="dialog")
        self.awaiting = dict(awaiting)
        proposed = awaiting.get("proposed")
        self.diff: dict[str, Any] = proposed if isinstance(proposed, dict) else {}
        self.fit = FitData.from_payload(self.diff.get("fit"))

    def compose(self) -> ComposeResult:
        version = self.diff.get("version")
        fit = self.fit
        with Vertical(classes="dialog-box fit-box" if fit else "dialog-box"):
            what = "plant model" if self.diff.get("kind") == "plant" else "calibration"
            yield PlainLabel(f"Activate {what} version {version}?", classes="dialog-title")
            with ContentSwitcher(initial="activate-fit" if fit else "activate-numbers",
                                 id="activate-views"):
                if fit is not None:
                    with Vertical(id="activate-fit"):
                        yield PlainLabel("\n".join(fit_summary(self.diff, fit)),
                                         id="activate-fit-summary")
                        yield PlotView(partial(render_fit, fit.points, x=fit.x, y=fit.y,
                                               group=fit.group), id="activate-fit-plot")
                        yield PlotView(partial(render_residuals, fit.points, x=fit.x, y=fit.y),
                                       id="activate-residual-plot")
                with VerticalScroll(id="activate-numbers", classes="dialog-lines"):
                    yield Static(Text(str(self.awaiting.get("prompt") or ""), style="dim"))
                    yield Static("\n".join(meaning_lines(self.diff)), id="activate-meaning")
                    yield Static(diff_table(self.diff), id="activate-diff")
            with Horizontal(classes="dialog-buttons"):
                if fit is not None:
                    yield Button(Content("Numbers [v]"), id="activate-view", compact=True)
                yield Button(Content("Activate [a]"), id="activate", variant="warning", compact=True)
                yield Button(Content("Keep current [k]"), id="keep", compact=True)

    def on_mount(self) -> None:
        self.query_one("#keep", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "activate-view":
            self.action_switch_view()
            return
        self.action_answer(event.button.id == "activate")

    def action_switch_view(self) -> None:
        """The fit's picture <-> the numbers (only when the diff has the fit)."""
        if self.fit is None:
            return
        views = self.query_one("#activate-views", ContentSwitcher)
        picture = views.current != "activate-fit"
        views.current = "activate-fit" if picture else "activate-numbers"
        self.query_one("#activate-view", Button).label = Content(
            "Numbers [v]" if picture else "Picture [v]")

    def action_answer(self, activate: bool) -> None:
        self.dismiss({"kind": "activate", "data": {"activate": activate}})

    def action_cancel(self) -> None:
        self.dismiss(None)
