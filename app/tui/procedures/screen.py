"""F5 Procedures page: the bench procedures the engine runs (calibrations, accuracy tests).

Choose calibrate-speed, calibrate-discharge, flowmeter-accuracy or constant-speed and edit
its main options (lists as ``1, 2, 3``; each field checked as typed with the engine's own
option rules, the others keep their defaults); Start (^s, asks: the bench leaves STOP),
Abort (^b: the motor stops, completed points stay stored), Resume (^r: an aborted run
continues at its first missing point), Report (^o: HTML into the data directory),
Identify→tune→verify (^g: the guided flow, :mod:`app.tui.procedures.guided`).

While a procedure runs: its state, step, countdown of the timed catch [s], points done of
planned, a progress bar, and the completed points (weighed and expected mass [g], θ and
error [%]); a constant-speed run also draws θ of every catch against the pass line as the
points arrive (:func:`app.tui.procedures.scatter.render_theta`); a compare-bench run
overlays the controllers' responses to its latest case (:mod:`app.tui.procedures.overlay`).
When it awaits an input the dialog
for it opens on this page (the weigh form for a catch mass; ^n reopens it). A procedure already running when the TUI attaches is
shown from the telemetry, its earlier points read from the bench database.
"""

from __future__ import annotations

from functools import partial
from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.content import Content
from textual.validation import ValidationResult, Validator
from textual.widgets import Button, Checkbox, DataTable, Input, ProgressBar, Select

from app.i18n import N_, _, field, pgettext, render
from app.tui.plot import PlotView
from app.tui.procedures import flows
from app.tui.procedures.guided import GuidedState, guided_flow
from app.tui.procedures.model import (
    OPTION_FIELDS,
    PROCEDURE_NAMES,
    OptionSpec,
    ProcedureTracker,
    awaiting_signature,
    build_options,
    check_option,
    default_options,
    format_option,
    table_columns,
    table_row,
)
from app.tui.procedures.options import INPUT_WORDS, procedure_title, word
from app.tui.procedures.overlay import overlay_rows, render_overlay
from app.tui.procedures.scatter import render_theta
from app.tui.screens.base import BenchScreen
from app.tui.state import BenchState, fmt
from app.tui.widgets import PlainLabel, Readings, short_run_id

DEFAULT_PROCEDURE = "constant-speed"
THETA_PROCEDURE = "constant-speed"
"""The procedure whose catches' θ the page draws."""


class OptionValidator(Validator):
    """One option field, checked with the engine's options class."""

    def __init__(self, name: str, spec: OptionSpec) -> None:
        super().__init__()
        self.procedure = name
        self.spec = spec

    def validate(self, value: str) -> ValidationResult:
        message = check_option(self.procedure, self.spec, value)
        return self.failure(message, value) if message else self.success()


def on_off(value: bool) -> str:
    """A check box's label: its state in words (the box alone reads the same either way
    on some terminals)."""
    return _("on") if value else _("off")


def field_id(name: str, spec: OptionSpec) -> str:
    return f"opt-{name}-{spec.key}"


def run_rows(tracker: ProcedureTracker) -> list[tuple[str, str]]:
    """The run panel: state, run, points, countdown, result (the procedure's name is
    the panel's title)."""
    info = tracker.info or {}
    # how it ended in one word ("completed", "aborted"): the panel is 26 columns wide
    state = word(info.get("state") or (tracker.ended if tracker.ended else
                                       "idle" if tracker.run_id is None else "ended"))
    done, total = info.get("points_done"), info.get("points_total")
    if done is None:
        done = sum(1 for p in tracker.points.values() if p.get("type") != "catch")
    points = f"{done}/{total}" if total is not None else f"{done}"
    result = tracker.result
    verdict = "—" if result is None else (_("PASSED") if result.get("passed")
                                          else _("not passed"))
    return [(_("State"), state.upper() if tracker.active else state),
            (_("Run"), short_run_id(tracker.run_id)),
            (pgettext("count", "Steps") if tracker.name == "commission" else _("Points"), points),
            (_("Countdown"), fmt(info.get("countdown_s"), ".1f", "s")),
            (_("Result"), verdict)]


def _theta_limit(tracker: ProcedureTracker) -> float:
    """The θ pass line [%]: the result's limit, else the run's option, else the default."""
    result = tracker.result or {}
    summary_value = result.get("summary")
    summary = summary_value if isinstance(summary_value, dict) else result
    options = (tracker.info or {}).get("options")
    for holder in (summary.get("limits"), options):
        value = holder.get("theta_min_pct") if isinstance(holder, dict) else None
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
    return float(default_options(THETA_PROCEDURE)["theta_min_pct"])


def theta_series(tracker: ProcedureTracker) -> tuple[list[float], float, int | None]:
    """θ [%] of the weighed catches in run order, the pass line [%] and the catches
    planned (``None``: unknown)."""
    thetas = [float(t) for t in (p.get("theta_pct") for p in tracker.points.values())
              if isinstance(t, int | float) and not isinstance(t, bool)]
    total = (tracker.info or {}).get("points_total")
    return thetas, _theta_limit(tracker), total if isinstance(total, int) else None


class ProceduresScreen(BenchScreen):
    """F5: bench procedures (see module doc)."""

    PAGE = "procedures"
    HOME_FOCUS = "#proc-name"  # the procedure selector first, not ten Tabs away
    BINDINGS = [
        Binding("ctrl+s", "start", N_("Start"), key_display="^s", show=False),
        Binding("ctrl+b", "abort", N_("Abort"), key_display="^b", show=False),
        Binding("ctrl+n", "answer", N_("Input"), key_display="^n"),
        Binding("ctrl+r", "resume", N_("Resume"), key_display="^r", show=False),
        Binding("ctrl+o", "report", N_("Report"), key_display="^o", show=False),
        Binding("ctrl+g", "guided", N_("Guided"), key_display="^g", show=False),
    ]

    def __init__(self) -> None:
        super().__init__()
        self.procedure = DEFAULT_PROCEDURE
        self._answering = False
        self._handled: tuple | None = None
        self._points_signature: tuple = ()
        self._theta_signature: tuple | None = None
        self._options_run: str | None = None  # the run whose options the fields show
        self._columns: tuple = ()  # the points table's current columns
        self.guided = GuidedState()  # identify -> tune -> verify (app.tui.procedures.guided)

    def compose_body(self) -> ComposeResult:
        # composed again on a language switch: what was drawn from the last state is gone
        self._columns, self._points_signature, self._theta_signature = (), (), None
        self._options_run = None
        with Vertical(classes="page"):
            yield PlainLabel(_("F5 PROCEDURES · run by the engine (F10 stops) · ^g identify→"
                               "tune→verify"), classes="page-title")
            with Horizontal(classes="form-row", id="proc-buttons"):
                yield Select([(procedure_title(n), n) for n in PROCEDURE_NAMES],
                             value=self.procedure, allow_blank=False, id="proc-name",
                             compact=True)
                yield Button(Content(_("Start ^s")), id="proc-start", variant="success",
                             compact=True)
                yield Button(Content(_("Abort ^b")), id="proc-abort", variant="error",
                             compact=True)
                yield Button(Content(_("Resume ^r")), id="proc-resume", compact=True)
                yield Button(Content(_("Report ^o")), id="proc-report", compact=True)
            with Horizontal(id="proc-top"):
                with Vertical(id="proc-options", classes="panel"):
                    for name in PROCEDURE_NAMES:
                        with Vertical(id=f"opts-{name}", classes="proc-opts") as box:
                            box.display = name == self.procedure
                            yield from self._option_rows(name)
                with Vertical(id="proc-run", classes="panel"):
                    yield Readings(10, id="proc-readings")
                    yield ProgressBar(total=100.0, show_eta=False, id="proc-progress")
            yield PlainLabel("", id="proc-step", classes="hint")
            yield PlainLabel("", id="proc-awaiting")
            yield DataTable(id="proc-points", cursor_type="row", zebra_stripes=False)
            yield PlotView(id="proc-theta")
            yield PlainLabel("", id="proc-message", classes="proc-message")

    def _option_rows(self, name: str) -> ComposeResult:
        defaults = default_options(name)
        for spec in OPTION_FIELDS[name]:
            with Horizontal(classes="form-row"):
                yield PlainLabel(spec.title, classes="opt-label")
                value = defaults.get(spec.key)
                if spec.kind == "bool":
                    yield Checkbox(on_off(bool(value)), bool(value), id=field_id(name, spec),
                                   compact=True)
                elif spec.kind == "choice":
                    yield Select([(word(c), c) for c in spec.choices], value=str(value),
                                 allow_blank=False, id=field_id(name, spec), compact=True)
                else:
                    yield Input(format_option(value), id=field_id(name, spec), compact=True,
                                classes="opt-input", validators=[OptionValidator(name, spec)])

    def on_mount(self) -> None:
        self._set_columns(None)
        self._show_options()

    def _set_columns(self, name: str | None) -> bool:
        """The points table's columns for procedure ``name`` (a speed calibration has
        voltages and speeds, not masses); True when they changed (the rows are gone)."""
        columns = table_columns(name)
        if columns == self._columns:
            return False
        self._columns = columns
        table = self.query_one("#proc-points", DataTable)
        table.clear(columns=True)
        for label, key, width in columns:  # Text: "[g]" is a unit, not markup
            table.add_column(Text(_(label)), key=key, width=width)
        return True

    def _show_options(self) -> None:
        for name in PROCEDURE_NAMES:
            self.query_one(f"#opts-{name}").display = name == self.procedure

    # -- rendering -------------------------------------------------------------------------

    def show_body(self, state: BenchState) -> None:
        tracker = self.bench.procedures
        info = tracker.info or {}
        self.query_one("#proc-readings", Readings).show(run_rows(tracker))
        self.query_one("#proc-run").border_title = (
            procedure_title(info.get("name") or tracker.name) or _("no procedure"))
        fraction = info.get("fraction")
        if not isinstance(fraction, int | float):
            fraction = 1.0 if tracker.result is not None else 0.0
        self.query_one("#proc-progress", ProgressBar).update(progress=100.0 * fraction)
        step = field(info, "step") if tracker.active else None
        self.query_one("#proc-step", PlainLabel).update(
            _("Step: {step}").format(step=step) if step else tracker.away_note or
            (_("Last: {message}").format(message=tracker.last_message)
             if tracker.last_message else _("Step: — (no procedure running)")))
        awaiting = tracker.awaiting
        self.query_one("#proc-awaiting", PlainLabel).update(self._awaiting_text(awaiting))
        self._show_points(tracker)
        self._show_theta(tracker)
        self._show_run_options(tracker)
        self.query_one("#proc-message", PlainLabel).update(tracker.last_message)
        if tracker.needs_points and tracker.run_id is not None:
            self.bench.run_flow(flows.load_points(self.bench, tracker.run_id), "load points")
        self._maybe_answer(awaiting)

    def _show_run_options(self, tracker: ProcedureTracker) -> None:
        """A running procedure's fields show *its* options (once per run), also when
        this screen attached mid-run, not the defaults."""
        info = tracker.info or {}
        options, name, run_id = info.get("options"), info.get("name"), info.get("run_id")
        if not tracker.active and tracker.ended_options is not None:  # ended while away
            options, name, run_id = tracker.ended_options, tracker.name, tracker.run_id
        elif not tracker.active:
            return
        if (not isinstance(options, dict) or name not in PROCEDURE_NAMES
                or run_id == self._options_run):
            return
        self._options_run = run_id
        self.procedure = str(name)
        self.query_one("#proc-name", Select).value = self.procedure
        self._show_options()
        for spec in OPTION_FIELDS[self.procedure]:
            if spec.key not in options:
                continue
            widget = self.query_one(f"#{field_id(self.procedure, spec)}")
            value = options[spec.key]
            if isinstance(widget, Checkbox):
                widget.value = bool(value)
            elif isinstance(widget, Select):
                widget.value = str(value)
            elif isinstance(widget, Input):
                widget.value = format_option(value)

    @staticmethod
    def _awaiting_text(awaiting: dict[str, Any] | None) -> Text:
        if awaiting is None:
            return Text("")
        accepts = tuple(awaiting.get("accepts") or ())
        kinds = (_(INPUT_WORDS["repeat"]) if "repeat" in accepts and "confirm" in accepts
                 else _(" or ").join(_(INPUT_WORDS[k]) if k in INPUT_WORDS else k
                                     for k in accepts))
        if not awaiting.get("required", True):
            return Text.assemble((_("INPUT "), "bold"), _(
                "{kinds} (optional, reading the scale…): ^n types it").format(kinds=kinds))
        return Text.assemble((_("INPUT NEEDED "), "bold reverse yellow"),
                             _("{kinds}: ^n answers · {prompt}").format(
                                 kinds=kinds, prompt=field(awaiting, "prompt")))

    def _show_points(self, tracker: ProcedureTracker) -> None:
        if self._set_columns(tracker.name):
            self._points_signature = ()  # new columns: every row again (they were cleared)
        signature = tuple((k, tuple(sorted(map(str, d.items())))) for k, d in
                          tracker.points.items())
        if signature == self._points_signature:
            return
        self._points_signature = signature
        table = self.query_one("#proc-points", DataTable)
        table.clear()
        for (key, rep), data in tracker.points.items():
            table.add_row(key, str(rep), *table_row(tracker.name, data), key=f"{key}#{rep}")
        if table.row_count:
            table.move_cursor(row=table.row_count - 1)

    def _show_theta(self, tracker: ProcedureTracker) -> None:
        """θ of every catch of a constant-speed run, from its first weighed catch on
        (hidden before and for the other procedures: the table keeps the rows)."""
        plot = self.query_one("#proc-theta", PlotView)
        if tracker.name == "compare-bench":  # the controllers' responses overlaid
            rows = overlay_rows(tracker.points.values())
            plot.display = bool(rows)
            key = (tracker.run_id, "overlay", len(rows), rows[-1]["target"] if rows else None)
            if key != self._theta_signature:
                self._theta_signature = key
                plot.set_draw(partial(render_overlay, rows))
            return
        series = theta_series(tracker) if tracker.name == THETA_PROCEDURE else None
        plot.display = bool(series and series[0])
        signature = (tracker.run_id, *series) if series and plot.display else None
        if signature != self._theta_signature:
            self._theta_signature = signature
            if signature is not None:
                __, thetas, limit, total = signature
                plot.set_draw(partial(render_theta, thetas, limit, slots=total))

    def _maybe_answer(self, awaiting: dict[str, Any] | None) -> None:
        """Open the dialog of a new required input once (^n reopens it)."""
        signature = awaiting_signature(awaiting)
        if signature is None:
            self._handled = None
            return
        if (awaiting is None or not awaiting.get("required", True) or self._answering
                or signature == self._handled or self.app.screen is not self):
            return
        self._handled = signature
        self.action_answer()

    # -- actions ---------------------------------------------------------------------------

    def on_select_changed(self, event: Select.Changed) -> None:
        if event.select.id == "proc-name" and event.value in PROCEDURE_NAMES:
            event.stop()
            self.procedure = str(event.value)
            self._show_options()
            self._say("")

    def on_checkbox_changed(self, event: Checkbox.Changed) -> None:
        event.stop()
        event.checkbox.label = on_off(event.value)  # the word says the state, not "on"

    def on_input_changed(self, event: Input.Changed) -> None:
        event.stop()
        result = event.validation_result
        self._say("" if result is None or result.is_valid else result.failure_descriptions[0])

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()

    def _say(self, text: str) -> None:
        self.bench.procedures.last_message = text
        self.query_one("#proc-message", PlainLabel).update(text)

    def _values(self) -> dict[str, Any]:
        values: dict[str, Any] = {}
        for spec in OPTION_FIELDS[self.procedure]:
            widget = self.query_one(f"#{field_id(self.procedure, spec)}")
            if isinstance(widget, Checkbox):
                values[spec.key] = widget.value
            elif isinstance(widget, Select):
                values[spec.key] = str(widget.value)
            elif isinstance(widget, Input):
                values[spec.key] = widget.value
        return values

    def action_start(self) -> None:
        try:
            options = build_options(self.procedure, self._values())
        except ValueError as exc:
            self._say(render(exc))
            self.bench.refuse(procedure_title(self.procedure), render(exc))
            return
        self.bench.run_flow(flows.start_procedure(self.bench, self.procedure, options),
                            "procedure_start")

    def action_guided(self) -> None:
        """The identify -> tune -> verify flow: its steps, then the next one."""
        self.bench.run_flow(guided_flow(self.bench, self.guided, start=self._start_named),
                            "guided")

    async def _start_named(self, name: str, options: dict[str, Any]) -> str | None:
        """Start ``name`` as Start does, with the page showing it."""
        self.procedure = name
        self.query_one("#proc-name", Select).value = name
        self._show_options()
        return await flows.start_procedure(self.bench, name, options)

    def action_abort(self) -> None:
        self.bench.run_flow(flows.abort_procedure(self.bench), "procedure_abort")

    def action_resume(self) -> None:
        self.bench.run_flow(flows.resume_procedure(self.bench), "procedure_start")

    def action_report(self) -> None:
        self.bench.run_flow(flows.make_report(self.bench), "report")

    def action_answer(self) -> None:
        awaiting = self.bench.procedures.awaiting
        if awaiting is None:
            self._say(_("the procedure awaits no input now"))
            return
        if self._answering:
            return
        self._answering = True
        self._handled = awaiting_signature(awaiting)

        async def answer() -> None:
            try:
                await flows.answer_input(self.bench, awaiting)
            finally:
                self._answering = False

        self.bench.run_flow(answer(), "procedure_input")

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        actions = {"proc-start": self.action_start, "proc-abort": self.action_abort,
                   "proc-resume": self.action_resume, "proc-report": self.action_report}
        action = actions.get(event.button.id or "")
        if action is not None:
            action()
