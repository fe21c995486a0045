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

from app.i18n import N_, _, field
from app.tui.i18n import TranslatedBindings
from app.tui.plot import PlotView
from app.tui.procedures.scatter import FitData, render_fit, render_residuals
from app.tui.state import fmt, subtable
from app.tui.widgets import PlainLabel

#: The coefficients a calibration or plant-model diff names (the engine's keys; the
#: page shows them in the current language, English: the key itself).
COEFFICIENT_NAMES = {
    "slope_rpm_per_v": N_("slope_rpm_per_v"), "intercept_rpm": N_("intercept_rpm"),
    "speed_r2": N_("speed_r2"), "stop_voltage_v": N_("stop_voltage_v"),
    "max_voltage_v": N_("max_voltage_v"), "c0_g_min": N_("c0_g_min"),
    "cn_g_min_per_rpm": N_("cn_g_min_per_rpm"), "cl_g_min_per_mm": N_("cl_g_min_per_mm"),
    "discharge_r2": N_("discharge_r2"), "gain_rpm_per_v": N_("gain_rpm_per_v"),
    "offset_rpm": N_("offset_rpm"), "lag_s": N_("lag_s"), "dead_zone_v": N_("dead_zone_v"),
    "start_voltage_v": N_("start_voltage_v"), "delay_s": N_("delay_s"), "gain": N_("gain"),
}


def coefficient_name(name: Any) -> str:
    """A coefficient's name in the current language (an unknown one as it is)."""
    text = str(name)
    return _(COEFFICIENT_NAMES[text]) if text in COEFFICIENT_NAMES else text


def _num(value: Any, spec: str = ".4g") -> str:
    return fmt(value, spec) if isinstance(value, int | float) else "—"


def diff_table(diff: Mapping[str, Any]) -> Table:
    """The coefficients that change, old vs new, with the change (the unchanged ones are
    named in one last row)."""
    table = Table(box=None, pad_edge=False, show_edge=False, expand=False)
    columns: tuple[tuple[str, JustifyMethod], ...] = (
        (N_("coefficient"), "left"), (N_("old"), "right"), (N_("new"), "right"),
        (N_("change"), "right"), (N_("unit"), "left"))
    for name, justify in columns:
        table.add_column(_(name), justify=justify)
    same = []
    for row in diff.get("coefficients") or ():
        if not isinstance(row, dict):
            continue
        if row.get("old") == row.get("new"):
            same.append(coefficient_name(row.get("name")))
            continue
        pct = row.get("change_pct")
        change = _num(row.get("change"), "+.4g")
        if isinstance(pct, int | float):
            change += f" ({pct:+.1f} %)"
        table.add_row(Text(coefficient_name(row.get("name")), style="bold"), _num(row.get("old")),
                      _num(row.get("new")), change, str(row.get("unit")))
    if same:
        table.caption = _("unchanged: {names}").format(names=", ".join(same))
        table.caption_justify = "left"
    return table


def plant_lines(diff: Mapping[str, Any]) -> list[str]:
    """An identified plant model's diff: its fit and 95 % intervals, and what "live"
    changes (app.engine.plant_models)."""
    ci = [f"{coefficient_name(row.get('name'))} ±{_num(row.get('ci'), '.2g')} {row.get('unit')}"
          for row in diff.get("coefficients") or () if isinstance(row, dict)
          and isinstance(row.get("ci"), int | float)]
    return [_("Fit R² {r2}; 95 % intervals: {intervals}").format(
                r2=fmt(diff.get("r2"), ".5f"), intervals=", ".join(ci) or "—"),
            _("Live: the controller's model takes this plant (old: what it assumes now).")]


def meaning_lines(diff: Mapping[str, Any]) -> list[str]:
    """What the change means at the current target: speed and voltage each calibration
    commands for it, and what the old settings actually deliver if the new one is right.
    A plant model's diff (``kind`` plant) gives :func:`plant_lines` instead."""
    if diff.get("kind") == "plant":
        return plant_lines(diff)
    at = subtable(diff, "at")
    lines = [_("At the target {flow} per motor, gate {gate}:").format(
        flow=fmt(at.get("flow_g_min"), ".1f", "g/min"), gate=fmt(at.get("gate_mm"), "g", "mm"))]
    for label, which in (("old", N_("old")), ("new", N_("new"))):
        point = subtable(diff, label)
        text = _("  {which}: shaft {speed}, voltage {voltage}").format(
            which=_(which), speed=fmt(point.get("speed_rpm"), ".2f", "r/min"),
            voltage=fmt(point.get("voltage_v"), ".3f", "V"))
        if point.get("reachable") is False:
            text += _(" — NOT reachable: {reason}").format(reason=field(point, "reason"))
        lines.append(text)
    delivered = diff.get("delivered_with_old_g_min")
    if isinstance(delivered, int | float):
        lines.append(_("  with the old calibration the rig delivers {delivered:.1f} g/min "
                       "({error} off the target), if the new one is right").format(
                           delivered=delivered,
                           error=fmt(diff.get("delivered_error_pct"), "+.1f", "%")))
    return lines


def fit_summary(diff: Mapping[str, Any], fit: FitData) -> list[str]:
    """Two lines over the fit's picture: points, R², outliers (at which x); and the
    change at the target (voltage and shaft speed, old -> new)."""
    outliers = [f"{p.x:.4g} {fit.x.unit}".strip()
                + (f" ({p.group:g} {fit.group.unit})" if fit.group and p.group is not None
                   else "") for p in fit.points if p.outlier]
    r2 = fmt(fit.r2, ".5f")
    if not outliers:
        first = _("{count} points, R² {r2}, no outliers").format(count=len(fit.points), r2=r2)
    elif len(outliers) > 3:
        first = _("{count} points, R² {r2}, outlier(s) at {where} and {more} more").format(
            count=len(fit.points), r2=r2, where=", ".join(outliers[:3]),
            more=len(outliers) - 3)
    else:
        first = _("{count} points, R² {r2}, outlier(s) at {where}").format(
            count=len(fit.points), r2=r2, where=", ".join(outliers))
    old, new = subtable(diff, "old"), subtable(diff, "new")
    second = _("At the target: voltage {old_v} → {new_v} V, shaft {old_n} → {new_n} r/min"
               ).format(old_v=_num(old.get("voltage_v"), ".3f"),
                        new_v=_num(new.get("voltage_v"), ".3f"),
                        old_n=_num(old.get("speed_rpm"), ".2f"),
                        new_n=_num(new.get("speed_rpm"), ".2f"))
    if new.get("reachable") is False:
        second += _(" (NOT reachable)")
    return [first, second]


class ActivateScreen(TranslatedBindings, ModalScreen[dict[str, Any] | None]):
    """Activate a saved calibration or keep the current one (see module doc)."""

    BINDINGS = [
        Binding("a", "answer(True)", N_("Activate"), show=False),
        Binding("k", "answer(False)", N_("Keep current"), show=False),
        Binding("v", "switch_view", N_("Picture/numbers"), show=False),
        Binding("escape", "cancel", N_("Later"), show=False),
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
            title = (_("Activate plant model version {version}?")
                     if self.diff.get("kind") == "plant" else
                     _("Activate calibration version {version}?"))
            yield PlainLabel(title.format(version=version), classes="dialog-title")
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
                    yield Static(Text(field(self.awaiting, "prompt"), style="dim"))
                    yield Static("\n".join(meaning_lines(self.diff)), id="activate-meaning")
                    yield Static(diff_table(self.diff), id="activate-diff")
            with Horizontal(classes="dialog-buttons"):
                if fit is not None:
                    yield Button(Content(_("Numbers [v]")), id="activate-view", compact=True)
                yield Button(Content(_("Activate [a]")), id="activate", variant="warning",
                             compact=True)
                yield Button(Content(_("Keep current [k]")), id="keep", compact=True)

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
            _("Numbers [v]") if picture else _("Picture [v]"))

    def action_answer(self, activate: bool) -> None:
        self.dismiss({"kind": "activate", "data": {"activate": activate}})

    def action_cancel(self) -> None:
        self.dismiss(None)
