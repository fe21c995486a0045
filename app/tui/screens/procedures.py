"""F5 Procedures page: the bench procedures the engine runs (calibrations, accuracy tests).

Choose calibrate-speed, calibrate-discharge, flowmeter-accuracy or constant-speed and edit
its main options (lists as ``1, 2, 3``; each field checked as typed with the engine's own
option rules, the others keep their defaults); Start (^s, asks: the bench leaves STOP),
Abort (^b: the motor stops, completed points stay stored), Resume (^r: an aborted run
continues at its first missing point), Report (^o: HTML into the data directory).

While a procedure runs: its state, step, countdown of the timed catch [s], points done of
planned, a progress bar, and the completed points (weighed and expected mass [g], θ and
error [%]). When it awaits an input the dialog for it opens on this page (the weigh form
for a catch mass; ^n reopens it). A procedure already running when the TUI attaches is
shown from the telemetry, its earlier points read from the bench database.
"""

from __future__ import annotations

from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.content import Content
from textual.validation import ValidationResult, Validator
from textual.widgets import Button, Checkbox, DataTable, Input, ProgressBar, Select

from app.tui import procedure_flows as flows
from app.tui.procedures import (
    OPTION_FIELDS,
    PROCEDURE_NAMES,
    OptionSpec,
    ProcedureTracker,
    awaiting_signature,
    build_options,
    check_option,
    default_options,
    format_option,
    point_cells,
)
from app.tui.screens.base import BenchScreen
from app.tui.state import BenchState, fmt
from app.tui.widgets import PlainLabel, Readings, short_run_id

DEFAULT_PROCEDURE = "constant-speed"


class OptionValidator(Validator):
    """One option field, checked with the engine's options class."""

    def __init__(self, name: str, spec: OptionSpec) -> None:
        super().__init__()
        self.procedure = name
        self.spec = spec

    def validate(self, value: str) -> ValidationResult:
        message = check_option(self.procedure, self.spec, value)
        return self.failure(message, value) if message else self.success()


def field_id(name: str, spec: OptionSpec) -> str:
    return f"opt-{name}-{spec.key}"


def run_rows(tracker: ProcedureTracker) -> list[tuple[str, str]]:
    """The run panel: state, run, points, countdown, result (the procedure's name is
    the panel's title)."""
    info = tracker.info or {}
    state = str(info.get("state") or (f"ended ({tracker.ended})" if tracker.ended else
                                      "idle" if tracker.run_id is None else "ended"))
    done, total = info.get("points_done"), info.get("points_total")
    if done is None:
        done = sum(1 for p in tracker.points.values() if p.get("type") != "catch")
    points = f"{done}/{total}" if total is not None else f"{done}"
    result = tracker.result
    verdict = "—" if result is None else ("PASSED" if result.get("passed") else "not passed")
    return [("State", state.upper() if tracker.active else state),
            ("Run", short_run_id(tracker.run_id)),
            ("Points", points),
            ("Countdown", fmt(info.get("countdown_s"), ".1f", "s")),
            ("Result", verdict)]


class ProceduresScreen(BenchScreen):
    """F5: bench procedures (see module doc)."""

    PAGE = "procedures"
    BINDINGS = [
        Binding("ctrl+s", "start", "Start", key_display="^s", show=False),
        Binding("ctrl+b", "abort", "Abort", key_display="^b", show=False),
        Binding("ctrl+n", "answer", "Input", key_display="^n"),
        Binding("ctrl+r", "resume", "Resume", key_display="^r", show=False),
        Binding("ctrl+o", "report", "Report", key_display="^o", show=False),
    ]

    def __init__(self) -> None:
        super().__init__()
        self.procedure = DEFAULT_PROCEDURE
        self._answering = False
        self._handled: tuple | None = None
        self._points_signature: tuple = ()

    def compose_body(self) -> ComposeResult:
        with Vertical(classes="page"):
            yield PlainLabel("F5 PROCEDURES · bench tests run by the engine (F10 stops)",
                             classes="page-title")
            with Horizontal(classes="form-row", id="proc-buttons"):
                yield Select([(n, n) for n in PROCEDURE_NAMES], value=self.procedure,
                             allow_blank=False, id="proc-name", compact=True)
                yield Button(Content("Start ^s"), id="proc-start", variant="success",
                             compact=True)
                yield Button(Content("Abort ^b"), id="proc-abort", variant="error",
                             compact=True)
                yield Button(Content("Resume ^r"), id="proc-resume", compact=True)
                yield Button(Content("Report ^o"), id="proc-report", compact=True)
            with Horizontal(id="proc-top"):
                with Vertical(id="proc-options", classes="panel"):
                    for name in PROCEDURE_NAMES:
                        with Vertical(id=f"opts-{name}", classes="proc-opts"):
                            yield from self._option_rows(name)
                with Vertical(id="proc-run", classes="panel"):
                    yield Readings(10, id="proc-readings")
                    yield ProgressBar(total=100.0, show_eta=False, id="proc-progress")
            yield PlainLabel("", id="proc-step", classes="hint")
            yield PlainLabel("", id="proc-awaiting")
            yield DataTable(id="proc-points", cursor_type="row", zebra_stripes=False)
            yield PlainLabel("", id="proc-message", classes="proc-message")

    def _option_rows(self, name: str) -> ComposeResult:
        defaults = default_options(name)
        for spec in OPTION_FIELDS[name]:
            with Horizontal(classes="form-row"):
                yield PlainLabel(spec.title, classes="opt-label")
                value = defaults.get(spec.key)
                if spec.kind == "bool":
                    yield Checkbox("on", bool(value), id=field_id(name, spec), compact=True)
                elif spec.kind == "choice":
                    yield Select([(c, c) for c in spec.choices], value=str(value),
                                 allow_blank=False, id=field_id(name, spec), compact=True)
                else:
                    yield Input(format_option(value), id=field_id(name, spec), compact=True,
                                classes="opt-input", validators=[OptionValidator(name, spec)])

    def on_mount(self) -> None:
        table = self.query_one("#proc-points", DataTable)
        for label, key, width in (("point", "point", 12), ("rep", "rep", 3),
                                  ("G1 [g]", "weighed", 7), ("G2 [g]", "expected", 7),
                                  ("θ %", "theta", 7), ("err %", "error", 6),
                                  ("notes", "notes", 20)):
            table.add_column(label, key=key, width=width)
        self._show_options()

    def _show_options(self) -> None:
        for name in PROCEDURE_NAMES:
            self.query_one(f"#opts-{name}").display = name == self.procedure

    # -- rendering -------------------------------------------------------------------------

    def show_body(self, state: BenchState) -> None:
        tracker = self.bench.procedures
        info = tracker.info or {}
        self.query_one("#proc-readings", Readings).show(run_rows(tracker))
        self.query_one("#proc-run").border_title = str(info.get("name") or tracker.name
                                                       or "no procedure")
        fraction = info.get("fraction")
        if not isinstance(fraction, int | float):
            fraction = 1.0 if tracker.result is not None else 0.0
        self.query_one("#proc-progress", ProgressBar).update(progress=100.0 * fraction)
        step = info.get("step") if tracker.active else None
        self.query_one("#proc-step", PlainLabel).update(
            f"Step: {step}" if step else f"Last: {tracker.last_message}"
            if tracker.last_message else "Step: — (no procedure running)")
        awaiting = tracker.awaiting
        self.query_one("#proc-awaiting", PlainLabel).update(self._awaiting_text(awaiting))
        self._show_points(tracker)
        self.query_one("#proc-message", PlainLabel).update(tracker.last_message)
        if tracker.needs_points and tracker.run_id is not None:
            self.bench.run_flow(flows.load_points(self.bench, tracker.run_id), "load points")
        self._maybe_answer(awaiting)

    @staticmethod
    def _awaiting_text(awaiting: dict[str, Any] | None) -> Text:
        if awaiting is None:
            return Text("")
        kinds = "/".join(awaiting.get("accepts") or ())
        if not awaiting.get("required", True):
            return Text.assemble(("INPUT ", "bold"), f"{kinds} (optional, reading the "
                                 "scale…): ^n types it")
        return Text.assemble(("INPUT NEEDED ", "bold reverse yellow"),
                             f"{kinds}: ^n answers · {awaiting.get('prompt') or ''}")

    def _show_points(self, tracker: ProcedureTracker) -> None:
        signature = tuple((k, tuple(sorted(map(str, d.items())))) for k, d in
                          tracker.points.items())
        if signature == self._points_signature:
            return
        self._points_signature = signature
        table = self.query_one("#proc-points", DataTable)
        table.clear()
        for (key, rep), data in tracker.points.items():
            cells = point_cells(data)
            table.add_row(key, str(rep), fmt(cells["weighed_g"], ".1f"),
                          fmt(cells["expected_g"], ".1f"), fmt(cells["theta_pct"], ".2f"),
                          fmt(cells["error_pct"], ".2f"), cells["notes"], key=f"{key}#{rep}")
        if table.row_count:
            table.move_cursor(row=table.row_count - 1)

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
            self._say(str(exc))
            self.bench.refuse(self.procedure, str(exc))
            return
        self.bench.run_flow(flows.start_procedure(self.bench, self.procedure, options),
                            "procedure_start")

    def action_abort(self) -> None:
        self.bench.run_flow(flows.abort_procedure(self.bench), "procedure_abort")

    def action_resume(self) -> None:
        self.bench.run_flow(flows.resume_procedure(self.bench), "procedure_start")

    def action_report(self) -> None:
        self.bench.run_flow(flows.make_report(self.bench), "report")

    def action_answer(self) -> None:
        awaiting = self.bench.procedures.awaiting
        if awaiting is None:
            self._say("the procedure awaits no input now")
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
