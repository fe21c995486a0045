"""What the Procedures page knows: option fields, the running procedure, past runs.

No Textual here. ``OPTION_FIELDS`` are the options the page shows per procedure (the
rest keep the procedure's defaults); a typed value is parsed (:func:`parse_option`) and
checked with the engine's own options class (``app.engine.procedures.options_for``), so
the page gives the messages the engine gives, e.g. ``options.catch_s must be within [1,
3600] s, got 0.5``; the engine checks again on ``procedure_start``.

:class:`ProcedureTracker` mirrors the engine's procedure: the telemetry's
``procedure`` dict (state, step, fraction, countdown, points, the input it awaits) and
the ``procedure`` events (completed points, result, warnings). After a TUI restart the
points of a run already in progress are asked of the engine (``run_points``): the TUI
never opens the engine's store (app.engine.history).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.bounds import bound_of
from app.engine.procedures import PROCEDURES, options_for
from app.engine.procedures.catch import CATCH_SUFFIX
from app.i18n import N_, _, render
from app.i18n import field as text_field
from app.tui.procedures import sequence_fields as seq
from app.tui.procedures.options import OPTION_FIELDS, OptionSpec, procedure_title, word
from app.tui.state import fmt, subtable
from control.text import Msg, text_of

PROCEDURE_NAMES = tuple(PROCEDURES)
"""calibrate-speed, calibrate-discharge, flowmeter-accuracy, constant-speed, commission,
identify, sequence (app.engine.procedures.PROCEDURES)."""

def default_options(name: str) -> dict[str, Any]:
    """The procedure's default options (as the engine would use them)."""
    return options_for(name).to_dict()


def format_option(value: Any) -> str:
    """An option value as its field shows it (lists as ``1, 2, 3``)."""
    if value is None:
        return ""
    if isinstance(value, list | tuple):
        return ", ".join(format_option(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _number(spec: OptionSpec, text: str, in_list: bool = False) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(
            Msg("options.{key} must be a comma list of numbers{unit}, got {text!r}",
                key=spec.key, unit=_unit(spec), text=text) if in_list else
            Msg("options.{key} must be a number{unit}, got {text!r}",
                key=spec.key, unit=_unit(spec), text=text)) from None
    if not math.isfinite(value):
        raise ValueError(Msg("options.{key} must be a finite number{unit}, got {text!r}",
                             key=spec.key, unit=_unit(spec), text=text))
    return value


def _unit(spec: OptionSpec) -> str:
    return f" [{spec.unit}]" if spec.unit else ""


def parse_option(spec: OptionSpec, value: Any) -> Any:
    """A field's text (or a checkbox's bool) as the option's value; ``ValueError``
    naming ``options.<key>`` when it is not of the right form (ranges: :func:`check_option`)."""
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise ValueError(Msg("options.{key} must be on or off, got {value!r}",
                                 key=spec.key, value=value))
        return value
    text = str(value).strip()
    if spec.kind == "file":
        return text
    if spec.kind == "names":
        return [p.strip() for p in text.split(",") if p.strip()]
    if spec.kind == "choice":
        if text not in spec.choices:
            raise ValueError(Msg("options.{key} must be one of {choices}, got {text!r}",
                                 key=spec.key, choices=', '.join(spec.choices), text=text))
        return text
    if spec.kind == "int":
        try:
            return int(text)
        except ValueError:
            raise ValueError(Msg("options.{key} must be a whole number, got {text!r}",
                                 key=spec.key, text=text)) \
                from None
    if spec.kind == "list":
        parts = [p.strip() for p in text.split(",")]
        if not text or any(not p for p in parts):
            raise ValueError(Msg("options.{key} must be a comma list of numbers{unit} such as "
                                 "3, 5, got {text!r}",
                                 key=spec.key, unit=_unit(spec), text=text))
        values = []
        for i, part in enumerate(parts):
            try:
                values.append(_number(spec, part, in_list=True))
            except ValueError:
                raise ValueError(Msg("options.{key} must be a comma list of numbers{unit}, got "
                                     "{part!r} at position {position}",
                                     key=spec.key, unit=_unit(spec), part=part,
                                     position=i + 1)) from None
        return values
    return _number(spec, text)


def allowed_range(name: str, spec: OptionSpec) -> str | None:
    """The range the engine allows for a numeric option, e.g. ``[1, 3600] s``: its
    options field's bound (app.bounds), None for a choice or a flag."""
    if spec.kind not in ("number", "int", "list"):
        return None
    b = bound_of(options_for(name, {}), spec.key)
    return b.text if b is not None else None


def _parse(name: str, spec: OptionSpec, value: Any) -> Any:
    try:
        return parse_option(spec, value)
    except ValueError as exc:
        allowed = allowed_range(name, spec)
        raise ValueError(Msg("{message} (allowed: {allowed})", message=text_of(exc),
                             allowed=allowed) if allowed else text_of(exc)) from None


def check_option(name: str, spec: OptionSpec, value: Any) -> str | None:
    """``None`` if the typed ``value`` is a valid ``spec`` option of procedure ``name``
    (the other options at their defaults), else the message naming the field and range."""
    if spec.kind == "file":
        return seq.check_sequence_file(value)
    try:
        options_for(name, {spec.key: _parse(name, spec, value)})
    except ValueError as exc:
        return render(exc)
    return None


def build_options(name: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """The ``procedure_start`` options from the fields' raw ``values`` (key -> text or
    bool), checked together; ``ValueError`` with the first problem."""
    if name == "sequence":
        return seq.sequence_options(values.get("file", ""))
    options = {spec.key: _parse(name, spec, values[spec.key])
               for spec in OPTION_FIELDS[name] if spec.key in values}
    options_for(name, options)
    return options


# -- the running procedure ----------------------------------------------------------------

def point_row_key(point_key: str, repetition: int) -> tuple[str, int]:
    """Table key of a point: a catch record and its weighed point share one row."""
    base = point_key[:-len(CATCH_SUFFIX)] if point_key.endswith(CATCH_SUFFIX) else point_key
    return base, int(repetition)


def awaiting_signature(awaiting: Mapping[str, Any] | None) -> tuple | None:
    """What identifies one input request (a new one opens its dialog once)."""
    if not awaiting:
        return None
    return (tuple(awaiting.get("accepts") or ()), awaiting.get("point_key"),
            awaiting.get("repetition"), awaiting.get("prompt"), awaiting.get("required"))


@dataclass
class ProcedureTracker:
    """Mirror of the engine's procedure (see module doc)."""

    info: dict[str, Any] | None = None
    run_id: str | None = None
    name: str | None = None
    points: dict[tuple[str, int], dict[str, Any]] = field(default_factory=dict)
    result: dict[str, Any] | None = None
    ended: str | None = None
    last_message: str = ""
    loaded: set[str] = field(default_factory=set)
    seen_start: set[str] = field(default_factory=set)
    report_path: Path | None = None
    #: How the shown run ended while no TUI was attached (``apply_status``).
    away_note: str = ""
    #: That run's options (the fields show them, not the defaults).
    ended_options: dict[str, Any] | None = None

    @property
    def active(self) -> bool:
        return self.info is not None and self.info.get("state") in ("running", "waiting_input")

    @property
    def awaiting(self) -> dict[str, Any] | None:
        awaiting = self.info.get("awaiting") if self.info else None
        return awaiting if isinstance(awaiting, dict) else None

    def _switch_run(self, run_id: str | None, name: str | None) -> None:
        if run_id is not None and run_id != self.run_id:
            self.run_id, self.name = run_id, name
            self.points.clear()
            self.result, self.ended, self.report_path = None, None, None
            self.away_note, self.ended_options = "", None

    def update_telemetry(self, info: Any) -> None:
        """The telemetry's ``procedure`` entry (``None``: no procedure)."""
        if not isinstance(info, dict):
            self.info = None
            return
        self._switch_run(info.get("run_id"), info.get("name"))
        self.info = info

    def apply_status(self, procedure: Any, last: Any) -> None:
        """A ``status`` reply on (re)attaching: the running procedure (``procedure``, as
        in telemetry) or, when none runs, how the last one ended (``last_procedure``),
        so a test that finished while this TUI was away shows its result."""
        if isinstance(procedure, dict):
            self.update_telemetry(procedure)
            return
        if not isinstance(last, dict) or not last.get("run_id"):
            return
        if last["run_id"] == self.run_id and self.ended is not None:
            return  # seen ending here
        self._switch_run(str(last["run_id"]), str(last.get("name") or "procedure"))
        self.info = None
        self.ended = str(last.get("status") or "ended")
        if last.get("passed") is not None:
            self.result = {"passed": bool(last["passed"]), **(last.get("summary") or {})}
        done, total = last.get("points_done"), last.get("points_total")
        name, ended = procedure_title(self.name), word(self.ended)
        if self.result is None:
            note = _("Last procedure: {name} {ended} ({done}/{total} points); ^o writes its "
                     "report")
        elif self.result["passed"]:
            note = _("Last procedure: {name} {ended}, passed ({done}/{total} points); ^o "
                     "writes its report")
        else:
            note = _("Last procedure: {name} {ended}, not passed ({done}/{total} points); "
                     "^o writes its report")
        self.away_note = note.format(name=name, ended=ended, done=done, total=total)
        self.ended_options = last.get("options") if isinstance(last.get("options"), dict) \
            else None

    @property
    def needs_points(self) -> bool:
        """A run shown whose earlier points this TUI never saw (attached mid-run)."""
        return (self.run_id is not None and self.run_id not in self.loaded
                and self.run_id not in self.seen_start)

    def started(self, run_id: str, name: str) -> None:
        """This TUI started (or resumed) ``run_id``."""
        self._switch_run(run_id, name)
        self.seen_start.add(run_id)

    def add_point(self, point_key: str, repetition: int, data: Mapping[str, Any]) -> None:
        key = point_row_key(point_key, repetition)
        if point_key.endswith(CATCH_SUFFIX) and key in self.points:
            return  # the weighed point supersedes its catch record
        self.points[key] = dict(data)

    def apply_event(self, name: str, data: Mapping[str, Any]) -> tuple[str, str] | None:
        """Update from an engine event; returns ``(text, severity)`` to notify, if any."""
        if name == "run_ended" and data.get("run_id") == self.run_id:
            self.ended = str(data.get("status"))
            return None
        if name != "procedure":
            return None
        run_id = data.get("run_id")
        self._switch_run(run_id, data.get("procedure") or self.name)
        kind, message = data.get("kind"), text_field(data, "message")
        body = subtable(data, "data")
        if self.info is not None and run_id == self.info.get("run_id"):
            for key in ("state", "step"):
                if data.get(key) is not None:
                    self.info[key] = data[key]
        if message:
            self.last_message = message
        if kind == "point" and isinstance(body.get("data"), dict):
            self.add_point(str(body.get("point_key")), int(body.get("repetition") or 1),
                           body["data"])
        elif kind == "result":
            # The same shape as a result read from the engine's status (apply_status):
            # the verdict beside the summary's keys.
            summary = body.get("summary")
            self.result = {"passed": bool(body.get("passed")),
                           **(summary if isinstance(summary, dict) else {})}
            return (f"{procedure_title(self.name)}: {message}",
                    "information" if body.get("passed") else "warning")
        elif kind == "warning":
            return message, "warning"
        elif data.get("state") in ("aborted", "failed") and kind in ("state", None):
            return (_("{name} {state}: {message}").format(
                        name=procedure_title(self.name) or _("procedure"),
                        state=word(data.get("state")), message=message),
                    "warning" if data.get("state") == "aborted" else "error")
        return None


#: The points table's columns ``(label, key, width)`` of the catch procedures (weighed
#: mass G1 against the expected G2) and of the speed calibration (voltage and speed);
#: the notes column is as wide as its text (the table scrolls sideways, nothing cut).
#: The labels are English (marked): the page translates them (``_``) where it draws them.
CATCH_COLUMNS = ((N_("point"), "point", 12), (N_("rep"), "rep", 3), ("G1 [g]", "weighed", 6),
                 ("G2 [g]", "expected", 6), ("θ %", "theta", 7), (N_("err %"), "error", 5),
                 (N_("notes"), "notes", None))
SPEED_COLUMNS = ((N_("point"), "point", 12), (N_("rep"), "rep", 3), ("Vc [V]", "voltage", 7),
                 ("n [r/min]", "speed", 9), (N_("from"), "source", 10),
                 (N_("notes"), "notes", None))


#: compare-bench: one row per controller and case (the truth's metrics on the simulator).
COMPARE_COLUMNS = ((N_("row"), "point", 20), (N_("rep"), "rep", 3), (N_("case"), "case", 10),
                   (N_("rise s"), "rise", 6), (N_("settle s"), "settle", 8),
                   (N_("OS %"), "overshoot", 6), ("ITAE", "itae", 6), (N_("notes"), "notes", None))
COMMISSION_COLUMNS = ((N_("step"), "point", 12), (N_("rep"), "rep", 3),
                      (N_("passed"), "passed", 6), (N_("result"), "notes", None))
#: identify: one row per record (the fit comes with the result and its dialog).
IDENTIFY_COLUMNS = ((N_("record"), "point", 10), (N_("rep"), "rep", 3),
                    (N_("edges"), "edges", 6), (N_("span s"), "span", 7),
                    (N_("command"), "command", 16), (N_("notes"), "notes", None))


def identify_row(data: Mapping[str, Any]) -> list[str]:
    """An identify record's cells: edges (or flow samples), its length [s] and the range
    of what it commanded (V, or m³/h on the liquid rig)."""
    if data.get("type") == "flow-steps":
        t, u = data.get("t_s") or [0.0], data.get("command_m3_h") or [0.0]
        return [str(len(t)), fmt(t[-1], ".1f"), f"{min(u):.2f}-{max(u):.2f} m³/h",
                _("flow samples")]
    edges, volts = data.get("edge_t_s") or [], data.get("command_v") or [0.0]
    times = (data.get("command_t_s") or [0.0]) + edges
    return [str(len(edges)), fmt(max(times), ".1f"), f"{min(volts):.2f}-{max(volts):.2f} V",
            _("shaft edges")]


def table_columns(name: str | None) -> tuple[tuple[str, str, int | None], ...]:
    """The points table's columns for procedure ``name``."""
    if name == "commission":
        return COMMISSION_COLUMNS
    if name == "identify":
        return IDENTIFY_COLUMNS
    if name == "sequence":
        return seq.SEQUENCE_COLUMNS
    if name == "compare-bench":
        return COMPARE_COLUMNS
    return SPEED_COLUMNS if name == "calibrate-speed" else CATCH_COLUMNS


def table_row(name: str | None, data: Mapping[str, Any]) -> list[str]:
    """One point's cells (after the point key and repetition) for ``table_columns``."""
    if name == "sequence":
        return seq.sequence_row(data)
    if name == "identify":
        return identify_row(data)
    if name == "commission":
        message = str(data.get("message") or "")
        shown = text_field(data, "summary") if message == "ok" else text_field(data, "message")
        return [_("yes") if data.get("passed") else _("NO"), shown]
    if name == "compare-bench":
        m = data.get("truth_metrics") or data.get("metrics") or {}
        note = (_("unreachable: {reason}").format(reason=text_field(data, "unreachable"))
                if data.get("unreachable") else
                _("on the truth") if data.get("truth_metrics") else _("measured"))
        return [str(data.get("case") or ""), fmt(m.get("rise_time_s"), ".2f"),
                fmt(m.get("settling_time_s"), ".1f"), fmt(m.get("overshoot_pct"), ".1f"),
                fmt(m.get("itae"), ".0f"), note]
    if name == "calibrate-speed":
        notes = []
        if data.get("type") == "stop":
            notes.append(_("turned") if data.get("turned") else _("stood still"))
        if isinstance(data.get("pulses"), int):
            notes.append(_("{pulses} pulses").format(pulses=data["pulses"]))
        return [fmt(data.get("voltage_v"), ".2f"), fmt(data.get("speed_rpm"), ".2f"),
                word(data.get("source") or data.get("type") or ""), ", ".join(notes)]
    cells = point_cells(data)
    return [fmt(cells["weighed_g"], ".1f"), fmt(cells["expected_g"], ".1f"),
            fmt(cells["theta_pct"], ".2f"), fmt(cells["error_pct"], ".2f"), cells["notes"]]


def point_cells(data: Mapping[str, Any]) -> dict[str, Any]:
    """The table's values of one point: weighed and expected mass [g], θ and error [%],
    and what else identifies it (speed, voltage, gate, source)."""
    notes = []
    for key, unit in (("speed_kmh", "km/h"), ("target_g_min", "g/min"), ("voltage_v", "V"),
                      ("speed_rpm", "r/min"), ("gate_mm", "mm")):
        value = data.get(key)
        if isinstance(value, int | float) and not isinstance(value, bool):
            notes.append(f"{value:g} {unit}")
    source = data.get("weight_source") or data.get("source")
    source = word(source) if source else source
    if data.get("type") == "catch":
        source = _("caught, weighing…")
    if source:
        notes.append(str(source))
    expected, weighed = data.get("expected_g"), data.get("weighed_g")
    error = data.get("error_pct")
    if error is None and isinstance(expected, int | float) and isinstance(weighed, int | float) \
            and expected > 0:
        # relative to G2, as θ (G17): θ + err = 100 % (the weigh form's "off G2")
        error = abs(expected - weighed) / expected * 100.0
    return {"weighed_g": weighed, "expected_g": expected, "theta_pct": data.get("theta_pct"),
            "error_pct": error, "notes": ", ".join(notes)}


# -- runs the engine lists (procedure_runs) ------------------------------------------------

@dataclass(frozen=True)
class RunRow:
    """A procedure run for the resume list."""

    id: str
    kind: str
    status: str
    started_at: str
    points: int
