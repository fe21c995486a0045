"""What the operator makes a procedure do, as coroutines run in the app's workers.

Like :mod:`app.tui.operations`: every engine refusal becomes a notification and an
alarm-list entry with the engine's one-line message (never a traceback), control is taken
first, and only leaving STOP asks for a confirmation. ``app`` is the ``FertibenchApp``
(``app.procedures`` is its :class:`app.tui.procedures.model.ProcedureTracker`).

Inputs: :func:`answer_input` opens the dialog for what the procedure awaits (the weigh
form for ``weight``, a yes/no for ``confirm``, ...) and sends the answer with
``procedure_input``; a weight the engine wants confirmed (``confirm_required``) reopens
the form at its confirmation step with the engine's message.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from textual.screen import ModalScreen

from app.config import load
from app.engine.ipc import EngineError, EngineTimeout, EngineUnavailable
from app.engine.procedures import options_for
from app.i18n import _, current_language, field, render
from app.tui.dialogs import ConfirmScreen, PeopleScreen
from app.tui.procedures import model
from app.tui.procedures.activate import ActivateScreen
from app.tui.procedures.dialogs import (
    OverrideScreen,
    ReadingScreen,
    RepeatScreen,
    ResumeScreen,
    TachometerScreen,
)
from app.tui.procedures.options import procedure_title, word
from app.tui.procedures.weigh_form import WeighFormScreen
from app.tui.state import fmt

if TYPE_CHECKING:
    from app.tui.app import FertibenchApp

log = logging.getLogger(__name__)

def say(app: FertibenchApp, text: str) -> None:
    """A line for the Procedures page's message line."""
    app.procedures.last_message = text
    app.refresh_screen()


@lru_cache(maxsize=8)
def _config_capacity_g(source: str) -> float | None:
    try:
        return float(load(None if source.startswith("<") else source)
                     .devices.scale.capacity_g)
    except Exception as exc:  # an unreadable config: the engine checks the capacity itself
        log.warning("reading the scale capacity from %s failed: %s", source, exc)
        return None


def scale_capacity_g(app: FertibenchApp, awaiting: Mapping[str, Any]) -> float | None:
    """The scale's capacity [g] for the form: the request's own ``capacity_g`` if the
    engine sends one, else the engine's config (``status.config_source``) when the bench
    has a scale device; ``None`` (no check) otherwise."""
    for holder in (awaiting, awaiting.get("proposed") or {}):
        value = holder.get("capacity_g") if isinstance(holder, Mapping) else None
        if isinstance(value, int | float) and value > 0:
            return float(value)
    if "scale" not in app.state.devices():
        return None
    return _config_capacity_g(str(app.state.status.get("config_source") or "<embedded>"))


def dialog_for(app: FertibenchApp, awaiting: Mapping[str, Any], *, value: str = "",
               unit: str = "g", engine_message: str | None = None) -> ModalScreen | None:
    """The dialog answering ``awaiting`` (``None``: no dialog for what it accepts)."""
    accepts = tuple(awaiting.get("accepts") or ())
    if "weight" in accepts:
        return WeighFormScreen(awaiting, scale_capacity_g(app, awaiting),
                               lambda: app.procedures.awaiting, value=value, unit=unit,
                               engine_message=engine_message)
    if "activate" in accepts:
        return ActivateScreen(awaiting)
    if "override" in accepts:
        return OverrideScreen(awaiting)
    if "tachometer" in accepts:
        return TachometerScreen(awaiting)
    if "reading" in accepts:
        return ReadingScreen(awaiting)
    if "repeat" in accepts and "confirm" in accepts:
        return RepeatScreen(awaiting)
    if "confirm" in accepts:
        return ConfirmScreen(field(awaiting, "prompt") or _("Confirm the step?"),
                             [_("The procedure waits for this step to be done."),
                              _("No: it keeps waiting (Abort stops it).")],
                             yes=_("Done"), no=_("Not yet"))
    return None


async def answer_input(app: FertibenchApp, awaiting: Mapping[str, Any]) -> bool:
    """Ask the operator for the awaited input and send it; True when accepted."""
    run_id = app.procedures.run_id
    value, unit, engine_message = "", "g", None
    while True:
        dialog = dialog_for(app, awaiting, value=value, unit=unit,
                            engine_message=engine_message)
        if dialog is None:
            say(app, _("no dialog for input {kinds}").format(
                kinds=", ".join(awaiting.get("accepts") or ())))
            return False
        answer = await app.push_screen_wait(dialog)
        if answer is None or answer is False:
            say(app, _("input not sent; the procedure is still waiting (^n to answer)"))
            return False
        if answer is True:
            answer = {"kind": "confirm", "data": {}}
        kind, data = answer["kind"], dict(answer["data"])
        if not await app.ensure_control():
            return False
        try:
            reply = await app.link.call("procedure_input", run_id=run_id, kind=kind, data=data)
        except EngineError as exc:
            app.report_error("procedure_input", render(exc))
            return False
        except (EngineUnavailable, EngineTimeout) as exc:
            app.report_error("procedure_input", render(exc), code="LINK")
            return False
        if reply.get("accepted") is False and kind == "weight":
            engine_message = (field(reply, "confirm_required")
                              or _("the engine asks to confirm"))
            value, unit = f"{data.get('value'):g}", str(data.get("unit", "g"))
            continue
        point = reply.get("point")
        if isinstance(point, dict):
            key, rep = str(awaiting.get("point_key")), int(awaiting.get("repetition") or 1)
            app.procedures.add_point(key, rep, point)
            theta = point.get("theta_pct")
            mass = fmt(point.get("weighed_g"), ".6g", "g")
            text = (_("point {key} #{rep} accepted: {mass}, θ {theta:.2f} %").format(
                        key=key, rep=rep, mass=mass, theta=theta)
                    if isinstance(theta, int | float) else
                    _("point {key} #{rep} accepted: {mass}").format(key=key, rep=rep,
                                                                    mass=mass))
            say(app, text)
            app.notify(text, title=_("Procedure"))
        else:
            say(app, _("{kind} sent").format(kind=word(kind)))
        return True


#: A shaft speed this close [fraction] to the calibration's top speed may be out of a
#: slower motor's reach (the simulated bench's gain is 1.5 % below the paper's).
NEAR_TOP = 0.01


def start_warnings(name: str, options: Mapping[str, Any],
                   calibration: Mapping[str, Any] | None = None) -> list[str]:
    """What the technician should know before starting: a constant-speed test with fewer
    repetitions than the CV needs cannot pass (said now, not as "not passed" at the end);
    shaft speeds at the calibration's top (G Table 3's 58 r/min is 58.2 at 5 V) may need
    more than the maximum voltage on this bench, and then run at it (the report says so)."""
    if name in ("flowmeter-accuracy", "calibrate-discharge") and calibration:
        try:
            top = (float(calibration["slope_rpm_per_v"]) * float(calibration["max_voltage_v"])
                   + float(calibration["intercept_rpm"]))
        except (KeyError, TypeError, ValueError):
            return []
        speeds = options.get("speeds_rpm") or options_for(name).to_dict()["speeds_rpm"]
        near = [n for n in speeds if isinstance(n, int | float) and n >= top * (1 - NEAR_TOP)]
        if near:
            return [_("{speeds} r/min: within 1 % of the top speed the calibration gives at "
                      "{max_v:g} V ({top:.1f} r/min); where the motor cannot reach it the "
                      "point runs at {max_v:g} V and says so.").format(
                          speeds=", ".join(f"{n:g}" for n in near),
                          max_v=calibration["max_voltage_v"], top=top)]
        return []
    if name != "constant-speed":
        return []
    reps = options.get("repetitions", 3)
    need = options.get("min_repetitions", 2)
    if isinstance(reps, int) and isinstance(need, int) and reps < need:
        return [_("Only {reps} repetition(s): the CV of the total discharge needs {need} per "
                  "setting, so this test cannot pass (a quick check only).").format(
                      reps=reps, need=need)]
    return []


async def confirm_start(app: FertibenchApp, description: str,
                        warnings: list[str] | None = None, *,
                        motor: str | None = None) -> bool:
    """Ask before a procedure starts. Always: a procedure starts only from STOP (the
    engine refuses otherwise), so the mirror's idea of the mode is not consulted."""
    motor = motor or _("The bench leaves STOP: the metering motors will turn.")
    start = await app.push_screen_wait(ConfirmScreen(
        _("Start {what}?").format(what=description),
        [*(warnings or []), motor,
         _("The engine starts the procedure's run; F10 stops it at any time.")],
        yes=_("Start"), no=_("Cancel")))
    return bool(start)


async def start_procedure(app: FertibenchApp, name: str, options: dict[str, Any]) -> str | None:
    """Start procedure ``name`` with ``options``: asks who runs it and on which material
    (prefilled with the last ones), then confirms (the bench leaves STOP). Refused at
    once on a bench that is not commissioned (but commissioning itself)."""
    title = procedure_title(name)
    refusal = app.commissioning_refusal(name)
    if refusal is not None:
        app.refuse(_("procedure {name}").format(name=title), refusal)
        say(app, _("{name} not started: {reason}").format(name=title, reason=refusal))
        return None
    status = app.state.status
    ask_material = name != "commission"  # a commissioning tests the bench, no fertilizer
    people = await app.push_screen_wait(PeopleScreen(
        _("Procedure {name}: operator and material").format(name=title) if ask_material
        else _("Procedure {name}: operator").format(name=title),
        str(status.get("operator_default") or ""),
        str(status.get("material_default") or ""), ask_material=ask_material))
    if people is None:
        say(app, _("{name} not started").format(name=title))
        return None
    operator, material = people
    unknown = _("not recorded")
    lines = [_("Operator: {operator} · material: {material}").format(
                 operator=operator or unknown, material=material or unknown)
             if name != "commission" else
             _("Operator: {operator}").format(operator=operator or unknown),
             *start_warnings(name, options, app.state.params.get("calibration"))]
    motor = (_("The motor turns in the DA and motor steps (stopped for the hand turns and "
               "the watchdog test).") if name == "commission" else
             _("The bench leaves STOP: the metering motors will turn."))
    if not await confirm_start(app, _("procedure {name}").format(name=title), lines,
                               motor=motor):
        say(app, _("{name} not started").format(name=title))
        return None
    result = await app.command("procedure_start", control=True, procedure=name,
                               options=options, operator=operator, material=material)
    if result is None:
        say(app, _("{name} not started: {reason}").format(name=title, reason=app.last_error))
        return None
    run_id = str(result.get("run_id"))
    status["operator_default"] = operator
    if name != "commission":
        status["material_default"] = material
    app.procedures.started(run_id, name)
    say(app, _("{name} started, run {run_id}").format(name=title, run_id=run_id))
    app.notify(_("{name}, run {run_id}").format(name=title, run_id=run_id),
               title=_("Procedure"))
    return run_id


async def resume_procedure(app: FertibenchApp) -> str | None:
    """Choose an aborted run (or type its id) and resume it at its first missing point."""
    note = ""
    try:  # the engine reads its store (the TUI never opens it)
        reply = await app.link.call("procedure_runs")
        runs = [model.RunRow(r["id"], r["kind"], r["status"], r["started_at"], r["points"])
                for r in reply["runs"]]
    except Exception as exc:  # noqa: BLE001 - the list is optional here: typed id
        runs, note = [], _("the run list is unavailable ({reason}); type the run id").format(
            reason=render(exc))
    run_id = await app.push_screen_wait(ResumeScreen(runs, note))
    if not run_id:
        return None
    if not await confirm_start(app, _("resuming run {run_id}").format(run_id=run_id)):
        return None
    result = await app.command("procedure_start", control=True, resume_run_id=run_id)
    if result is None:
        say(app, _("run {run_id} not resumed: {reason}").format(run_id=run_id,
                                                                  reason=app.last_error))
        return None
    resumed = str(result.get("run_id"))
    kind = next((r.kind for r in runs if r.id == run_id), None)
    app.procedures.started(resumed, kind or app.procedures.name or "procedure")
    await load_points(app, resumed)
    say(app, _("run {run_id} resumed").format(run_id=resumed))
    app.notify(_("run {run_id} resumed").format(run_id=resumed), title=_("Procedure"))
    return resumed


async def abort_procedure(app: FertibenchApp) -> bool:
    """Abort the running procedure: the motor stops, completed points stay stored."""
    tracker = app.procedures
    if not tracker.active or tracker.run_id is None:
        say(app, _("no procedure is running"))
        return False
    info = tracker.info or {}
    done, total = info.get("points_done"), info.get("points_total")
    lines = [_("{name} run {run_id}").format(
        name=procedure_title(tracker.name) or _("procedure"), run_id=tracker.run_id)]
    if done is not None and total:
        lines.append((_("{done} of {total} steps done; they stay stored and Resume continues "
                        "at the first missing one.") if tracker.name == "commission" else
                      _("{done} of {total} points done; they stay stored and Resume continues "
                        "at the first missing one.")).format(done=done, total=total))
    lines.append(_("The motor stops now."))
    if not await app.push_screen_wait(ConfirmScreen(_("Abort the running procedure?"), lines,
                                                    yes=_("Abort"), no=_("Keep running"))):
        say(app, _("not aborted: the procedure goes on"))
        return False
    if tracker.run_id is None or not tracker.active:
        say(app, _("the procedure ended meanwhile"))
        return False
    if await app.command("procedure_abort", control=True, run_id=tracker.run_id) is None:
        return False
    say(app, _("run {run_id} aborted; completed points are kept (Resume continues it)")
        .format(run_id=tracker.run_id))
    return True


async def load_points(app: FertibenchApp, run_id: str) -> None:
    """Read the stored points of ``run_id`` (a run this TUI attached to mid-way)."""
    tracker = app.procedures
    tracker.loaded.add(run_id)
    try:
        rows = (await app.link.call("run_points", run_id=run_id))["points"]
    except Exception as exc:  # noqa: BLE001 - only the table misses the earlier points
        log.warning("reading the points of %s failed: %s", run_id, exc)
        return
    if tracker.run_id == run_id:
        for row in rows:
            tracker.add_point(row["point_key"], row["repetition"], row["data"])
        app.refresh_screen()


async def make_report(app: FertibenchApp) -> Path | None:
    """HTML report of the current/last procedure run into the engine's
    ``<data dir>/reports`` (the engine renders it from its store)."""
    run_id = app.procedures.run_id
    try:
        reply = await app.link.call("write_report", lang=current_language(),
                                    **({} if run_id is None else {"run_id": run_id}))
        run_id, path = str(reply["run_id"]), Path(reply["path"])
    except Exception as exc:  # noqa: BLE001 - never a traceback: the reason is shown
        message = " ".join(render(exc).split()) or type(exc).__name__
        app.report_error(_("report"), message, code="REPORT")
        say(app, _("report failed: {reason}").format(reason=message))
        return None
    if app.procedures.run_id == run_id:
        app.procedures.report_path = path
    say(app, _("report written: {path}").format(path=path))
    app.notify(str(path), title=_("Report of {run_id}").format(run_id=run_id), timeout=10)
    return path
