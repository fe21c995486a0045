"""F3 Parameters page: machine, controller, gain schedule and alarm thresholds.

Every field is validated as it is typed (range and unit in the message, the config's own
rules, see ``app.tui.fields``). Nothing reaches the engine until Apply (Ctrl+S), which
lists the changes in a confirmation and then sends one ``set_params``; the engine's reply
(what it changed, or why it refused) is shown under the form. Ctrl+R reverts the edits.
"""

from __future__ import annotations

from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.content import Content
from textual.widgets import Button, Input, Label, Select

from app.i18n import DEFAULT, N_, _, current_language, render
from app.tui.dialogs import ConfirmScreen
from app.tui.fields import (
    ALARM_FIELDS,
    ALL_FIELDS,
    CONTROLLER_FIELDS,
    CONTROLLER_KINDS,
    GAIN_UNITS,
    MACHINE_FIELDS,
    FieldSpec,
    ParamValidator,
    controller_kind_name,
    describe_schedule_change,
    diff_section,
    format_value,
    gain_unit,
    parse_value,
    unit_text,
)
from app.tui.operations import command_name
from app.tui.screens.base import BenchScreen
from app.tui.screens.schedule_editor import ScheduleEditor
from app.tui.screens.schedule_versions import VersionPickScreen, diff_lines
from app.tui.state import BenchState
from app.tui.widgets import PlainLabel

#: Choice fields: (section, key, label) -> Select; options depend on the rig.
FEEDFORWARD_OPTIONS = [(N_("on"), True), (N_("off"), False)]


def _label(spec: FieldSpec, rig: str) -> str:
    unit = unit_text(gain_unit(spec, rig))
    return f"{spec.text} [{unit}]" if unit else spec.text


def change_name(spec: FieldSpec | None, path: str) -> str:
    """How the Apply confirmation names a changed field: its config name (``machine.
    gate_mm``) in English, as the config file spells it; in another language the page's
    label first (排肥口开度 L (machine.gate_mm)), since the config name stays English."""
    if spec is None or current_language() == DEFAULT:
        return path
    return f"{spec.text} ({path})"


def _kind_options(kinds: tuple[str, ...] | list[str]) -> list[tuple[str, str]]:
    """The controller choices: shown in the current language, sent as the engine's."""
    return [(controller_kind_name(k), k) for k in kinds]


class ParametersScreen(BenchScreen):
    """F3: parameters (see module doc)."""

    PAGE = "parameters"
    BINDINGS = [
        Binding("ctrl+s", "apply", N_("Apply"), priority=True),
        Binding("ctrl+r", "revert", N_("Revert"), priority=True, show=False),
        Binding("ctrl+o", "load_schedule", N_("Load sched"), show=False),
        Binding("ctrl+v", "schedule_versions", N_("Sched versions"), show=False),
    ]

    def __init__(self) -> None:
        super().__init__()
        self._rig = "granular"
        self._loaded = False
        self._shown: dict[str, Any] = {}

    def compose_body(self) -> ComposeResult:
        # (re)composed: new, empty fields (a language switch too), filled again from the
        # engine's values by params_changed
        self._loaded = False
        self._shown = {}
        with Vertical(classes="page"):
            yield PlainLabel(_("F3 PARAMETERS · typed values apply only with Apply (ctrl+s)"),
                             classes="page-title")
            with VerticalScroll(id="param-scroll"):
                yield PlainLabel(_("Machine"), classes="section")
                for spec in MACHINE_FIELDS:
                    yield from self._field(spec)
                yield PlainLabel(_("Controller"), classes="section")
                with Horizontal(classes="form-row"):
                    yield PlainLabel(_("Controller"), classes="form-label-wide")
                    yield Select(_kind_options(CONTROLLER_KINDS[self._rig]),
                                 allow_blank=True, id="f-controller-kind", compact=True)
                with Horizontal(classes="form-row"):
                    yield PlainLabel(_("Feed-forward"), classes="form-label-wide")
                    yield Select([(_(name), value) for name, value in FEEDFORWARD_OPTIONS],
                                 allow_blank=True, id="f-controller-feedforward",
                                 compact=True)
                for spec in CONTROLLER_FIELDS:
                    yield from self._field(spec)
                yield PlainLabel(_("Gain schedule (segmented controller)"),
                                 classes="section")
                yield ScheduleEditor(id="schedule")
                yield PlainLabel(_("Alarm thresholds"), classes="section")
                for spec in ALARM_FIELDS:
                    yield from self._field(spec)
            with Horizontal(id="apply-bar"):
                yield Button(Content(_("Apply [ctrl+s]")), id="apply", variant="warning",
                             compact=True)
                yield Button(Content(_("Revert [ctrl+r]")), id="revert", compact=True)
                yield PlainLabel("", id="pending-summary")
            yield PlainLabel("", id="param-result", classes="message")

    def _field(self, spec: FieldSpec) -> ComposeResult:
        with Horizontal(classes="form-row"):
            yield PlainLabel(_label(spec, self._rig), id=f"{spec.dom_id}-label",
                        classes="form-label-wide")
            yield Input(id=spec.dom_id, validators=[ParamValidator(spec)], compact=True,
                        classes="short")
            yield PlainLabel(spec.allowed_text, classes="hint")
        yield PlainLabel("", id=f"{spec.dom_id}-error", classes="field-error")

    # -- engine values -------------------------------------------------------------------

    def on_mount(self) -> None:
        # Textual then runs BenchScreen.on_mount too (handlers run along the MRO)
        self.params_changed(self.bench.state)

    def params_changed(self, state: BenchState) -> None:
        """New engine values: untouched fields follow them, edited ones are kept."""
        if not state.params:
            return
        self._set_rig(state.rig)
        for spec in ALL_FIELDS:
            value = state.param(spec.section, spec.key)
            if value is None or (self._loaded and self._edited(spec.path)):
                continue
            self.query_one(f"#{spec.dom_id}", Input).value = format_value(value)
            self._shown[spec.path] = value
            self._show_error(spec, None)
        for key in ("kind", "feedforward"):
            path = f"controller.{key}"
            value = state.param("controller", key)
            if value is None or (self._loaded and self._edited(path)):
                continue
            select = self.query_one(f"#f-controller-{key}", Select)
            if key == "kind" and value not in CONTROLLER_KINDS.get(self._rig, ()):
                select.set_options(_kind_options([*CONTROLLER_KINDS[self._rig], value]))
            select.value = value
            self._shown[path] = value
        self.query_one(ScheduleEditor).set_engine(state.params.get("schedule") or {},
                                                  keep_edits=self._loaded)
        self._loaded = True
        self._update_summary()

    def _edited(self, path: str) -> bool:
        """True if the technician changed the field since it was filled from the engine."""
        if path in ("controller.kind", "controller.feedforward"):
            value = self.query_one(f"#f-{path.replace('.', '-')}", Select).value
            return value is not Select.BLANK and value != self._shown.get(path)
        field = self.query_one(f"#f-{path.replace('.', '-')}", Input)
        return field.value != format_value(self._shown.get(path, ""))

    def _set_rig(self, rig: str) -> None:
        rig = rig if rig in CONTROLLER_KINDS else "granular"
        if rig == self._rig and self._loaded:
            return
        self._rig = rig
        for spec in CONTROLLER_FIELDS:
            self.query_one(f"#{spec.dom_id}-label", Label).update(_label(spec, rig))
        self.query_one("#f-controller-kind", Select).set_options(
            _kind_options(CONTROLLER_KINDS[rig]))
        kp, ki, kd = GAIN_UNITS[rig]
        self.query_one(ScheduleEditor).gain_units = {"kp": kp, "ki": ki, "kd": kd}

    # -- pending edits -------------------------------------------------------------------

    def _pending_values(self) -> dict[str, Any]:
        """``{section.key: value}`` of the fields that differ from the engine (``None``
        for an edited field that is not valid)."""
        out: dict[str, Any] = {}
        for spec in ALL_FIELDS:
            if not self._edited(spec.path):
                continue
            value, error = parse_value(spec, self.query_one(f"#{spec.dom_id}", Input).value)
            engine = self.bench.state.param(spec.section, spec.key)
            if error is not None:
                out[spec.path] = None
            elif diff_section(spec.section, {spec.key: engine}, {spec.key: value}):
                out[spec.path] = value
        for key in ("kind", "feedforward"):
            path = f"controller.{key}"
            if self._edited(path):
                choice = self.query_one(f"#f-controller-{key}", Select).value
                if choice != self.bench.state.param("controller", key):
                    out[path] = choice
        return out

    def _errors(self) -> list[str]:
        errors = []
        for spec in ALL_FIELDS:
            if self._edited(spec.path):
                _value, error = parse_value(spec,
                                            self.query_one(f"#{spec.dom_id}", Input).value)
                if error is not None:
                    errors.append(render(error))
        schedule_error = self.query_one(ScheduleEditor).error
        if schedule_error:
            errors.append(render(schedule_error))
        return errors

    def _show_error(self, spec: FieldSpec, message: str | None) -> None:
        label = self.query_one(f"#{spec.dom_id}-error", Label)
        label.update(Text(f"✗ {message}", style="bold") if message else "")
        label.display = bool(message)

    def _update_summary(self) -> None:
        pending = self._pending_values()
        errors = self._errors()
        count = len(pending) + (1 if self.query_one(ScheduleEditor).dirty else 0)
        text = (_("{count} change(s) pending").format(count=count) if count
                else _("no changes"))
        if errors:
            text += _(", {count} invalid").format(count=len(errors))
        self.query_one("#pending-summary", Label).update(text)

    def on_input_changed(self, event: Input.Changed) -> None:
        spec = next((s for s in ALL_FIELDS if s.dom_id == event.input.id), None)
        if spec is None:
            return
        result = event.validation_result
        self._show_error(spec, None if result is None or result.is_valid
                         else result.failure_descriptions[0])
        self._update_summary()

    def on_select_changed(self, event: Select.Changed) -> None:
        self._update_summary()

    def on_schedule_editor_edited(self, event: ScheduleEditor.Edited) -> None:
        self._update_summary()

    # -- apply / revert ------------------------------------------------------------------

    def _result(self, text: str | Text) -> None:
        self.query_one("#param-result", Label).update(text)

    def action_revert(self) -> None:
        self._loaded = False
        self.query_one(ScheduleEditor).revert()
        self.params_changed(self.bench.state)
        self._result(_("edits reverted to the engine's values"))

    def action_load_schedule(self) -> None:
        self.query_one(ScheduleEditor).load_file()

    def action_apply(self) -> None:
        self.bench.run_flow(self._apply(), "set_params")

    def action_schedule_versions(self) -> None:
        self.bench.run_flow(self._versions(), "schedule_activate")

    async def _versions(self) -> None:
        """Pick a stored version, confirm its diff, make it live (module doc)."""
        listing = await self.bench.command("schedule_versions")
        if listing is None:
            self._result(Text(_("no versions: {error}").format(error=self.bench.last_error),
                              style="bold"))
            return
        version = await self.bench.push_screen_wait(VersionPickScreen(listing))
        if version is None:
            return
        row = next(v for v in listing["versions"] if v["version"] == version)
        ok = await self.bench.push_screen_wait(ConfirmScreen(
            _("Make schedule version {version} live?").format(version=version),
            diff_lines(row["diff"]), yes=_("Activate"), no=_("Cancel")))
        if not ok:
            self._result(_("schedule version {version} not activated (cancelled)").format(
                version=version))
            return
        result = await self.bench.command("schedule_activate", control=True,
                                          version=version)
        if result is None:
            self._result(Text(_("engine refused: {error}").format(
                error=self.bench.last_error), style="bold"))
            return
        self._result(_("schedule version {version} is live").format(version=version))
        self._loaded = False
        await self.bench.refresh_params()

    async def _apply(self) -> None:
        errors = self._errors()
        if errors:
            self._result(Text(_("not applied, fix first: {error}").format(error=errors[0]),
                              style="bold"))
            self.bench.refuse("set_params", _("{count} invalid field(s): {error}").format(
                count=len(errors), error=errors[0]))
            return
        pending = self._pending_values()
        editor = self.query_one(ScheduleEditor)
        payload: dict[str, dict[str, Any]] = {}
        lines = []
        for path, value in pending.items():
            section, key = path.split(".", 1)
            payload.setdefault(section, {})[key] = value
            spec = next((s for s in ALL_FIELDS if s.path == path), None)
            unit = gain_unit(spec, self._rig) if spec else ""
            old = self.bench.state.param(section, key)
            lines.append(f"{change_name(spec, path)}: {format_value(old)} → "
                         f"{format_value(value)} {unit_text(unit)}".rstrip())
        if editor.dirty:
            payload["schedule"] = editor.pending
            lines += describe_schedule_change(editor.engine, editor.pending)
        if not payload:
            self._result(_("nothing to apply: every field equals the engine's value"))
            return
        ok = await self.bench.push_screen_wait(ConfirmScreen(
            _("Apply {count} change(s) to the engine?").format(count=len(lines)), lines,
            yes=_("Apply"), no=_("Cancel")))
        if not ok:
            self._result(_("not applied (cancelled)"))
            return
        sections: dict[str, Any] = payload  # config sections: never control/force
        result = await self.bench.command("set_params", control=True, **sections)
        if result is None:
            message = self.bench.last_error or _("engine refused")
            self._result(Text(_("engine refused: {error}").format(error=message),
                              style="bold"))
            return
        changed = result.get("changed") or {}
        if changed:
            parts = [f"{k} {format_value(v[0])} → {format_value(v[1])}"
                     if isinstance(v, list | tuple) and len(v) == 2 else k
                     for k, v in changed.items()]
            self._result(_("engine applied: {changes}").format(changes=", ".join(parts)))
        else:
            self._result(_("engine applied: nothing changed"))
        self.bench.notify(_("{count} parameter(s) changed").format(count=len(changed)),
                          title=command_name("set_params"))
        self._loaded = False
        await self.bench.refresh_params()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "apply":
            event.stop()
            self.action_apply()
        elif event.button.id == "revert":
            event.stop()
            self.action_revert()
