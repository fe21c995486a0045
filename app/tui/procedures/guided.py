"""F5's guided flow: identify -> tune -> verify on the bench (issue 15), ``^g`` on F5.

:class:`GuidedScreen` shows where the flow is and offers the next step:

1. **Identify** -- starts the ``identify`` procedure on F5 (its result dialog makes the
   model live); done when the last procedure run was an identify with a saved model.
2. **Make the model live** -- when it was saved but kept: the engine's
   ``plant_model_activate`` (in stop only): what is tuned next must be what runs.
3. **Tune on it** -- ``fertibench tune --method robust --seed 8 --plant VERSION --save
   --json`` in a subprocess (the tuner uses both CPUs for seconds: never in the engine's
   loop process, and the TUI never opens the store itself); the new schedule version is
   saved, not live.
4. **Make the schedule live** -- the engine's ``schedule_activate``.
5. **Verify on the bench** -- starts ``compare-bench`` (steps from rest to the four
   segment speeds with pid, paper-table2 and the predictive controller running the new
   schedule), whose rows and overlays F5 then shows.

The flow's state (:class:`GuidedState`) is the screen's: the identify and compare-bench
results come from the procedure tracker, the tuning's from the subprocess's JSON. The
screen dismisses with the action to run (``identify``, ``model``, ``tune``,
``schedule``, ``verify``) or ``None``; after a step that needs no procedure run the page
opens it again on the next step.
"""

from __future__ import annotations

import asyncio
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.content import Content
from textual.screen import ModalScreen
from textual.widgets import Button, Static

from app.i18n import N_, _
from app.tui.i18n import TranslatedBindings
from app.tui.state import fmt
from app.tui.widgets import PlainLabel

if TYPE_CHECKING:
    from app.tui.app import FertibenchApp

#: The seed of the guided tuning: the built-in schedule's (control.hall_control).
TUNE_SEED = 8
#: Longest tuning the flow waits for [s] (the robust tuner takes 6-20 s on 2 CPUs).
TUNE_TIMEOUT_S = 600.0
#: What the flow records when the verification's result has no verdict (shown translated).
NO_VERDICT = N_("no verdict")


@dataclass
class GuidedState:
    """Where the flow is: the identified model (version, live), the tuned schedule
    (version, live), the verification run, and a running tune."""

    model_version: int | None = None
    model_live: bool = False
    model: dict[str, Any] | None = None
    schedule_version: int | None = None
    schedule_live: bool = False
    tuning: bool = False
    tune_error: str = ""
    verify_run: str | None = None
    #: The verification's overall best controller once its run has a result.
    verified: str | None = None

    def take_identify(self, name: str | None, result: dict[str, Any] | None) -> None:
        """Follow the tracker's last result when it is an identify run's."""
        if name != "identify" or not result or result.get("plant_model_version") is None:
            return
        version = int(result["plant_model_version"])
        if version != self.model_version:
            self.schedule_version, self.schedule_live = None, False
            self.verify_run = self.verified = None
        self.model_version, self.model = version, result
        self.model_live = self.model_live or bool(result.get("activated"))

    def take_verify(self, run_id: str | None, result: dict[str, Any] | None) -> None:
        """Follow the verification run's result (its verdict's overall best)."""
        if run_id is None or run_id != self.verify_run or not result:
            return
        verdict = result.get("verdict")
        overall = verdict.get("overall") if isinstance(verdict, dict) else None
        self.verified = str(overall or NO_VERDICT)

    def next_action(self) -> str:
        """The step the flow offers now (``done`` once verified)."""
        if self.model_version is None:
            return "identify"
        if not self.model_live:
            return "model"
        if self.schedule_version is None:
            return "tune"
        if not self.schedule_live:
            return "schedule"
        return "done" if self.verified is not None else "verify"

    def lines(self) -> list[str]:
        """One line per step: done (✓), next (→) or later."""
        nxt = self.next_action()
        order = ("identify", "model", "tune", "schedule", "verify")
        m = self.model or {}
        identify = _("Identify the rig (procedure identify)")
        if self.model_version is not None:
            identify += _(": model v{version}, gain {gain}{unit}, lag {lag}").format(
                version=self.model_version, gain=fmt(m.get("gain"), ".4g"),
                unit=" r/min/V" if m.get("rig") == "granular" else "",
                lag=fmt(m.get("lag_s"), ".3f", "s"))
            if m.get("dead_zone_v") is not None:
                identify += _(", dead zone {dead_zone}").format(
                    dead_zone=fmt(m.get("dead_zone_v"), ".3f", "V"))
        tune = _("Tune the schedule on it (robust PSO-GA, seed {seed})").format(seed=TUNE_SEED)
        if self.schedule_version is not None:
            tune += _(": schedule v{version} saved").format(version=self.schedule_version)
        elif self.tuning:
            tune += _(" -- tuning…")
        verify = _("Verify on the bench (compare-bench: pid, paper-table2, predictive)")
        if self.verify_run:
            verify += _(": run {run_id}").format(run_id=self.verify_run)
        if self.verified:
            verify += _(", best overall {controller}").format(
                controller=_(NO_VERDICT) if self.verified == NO_VERDICT else self.verified)
        texts = {
            "identify": identify,
            "model": _("Make the model live (the controller's model)"),
            "tune": tune,
            "schedule": _("Make the schedule live"),
            "verify": verify,
        }
        out = []
        at = len(order) if nxt == "done" else order.index(nxt)
        for key in order:
            mark = "→" if key == nxt else ("✓" if order.index(key) < at else " ")
            out.append(f"{mark} {texts[key]}")
        if self.tune_error:
            out.append(_("tuning failed: {reason}").format(reason=self.tune_error))
        return out


_LABELS = {"identify": N_("Identify"), "model": N_("Make model live"), "tune": N_("Tune"),
           "schedule": N_("Make schedule live"), "verify": N_("Verify"), "done": N_("Done")}


class GuidedScreen(TranslatedBindings, ModalScreen[str | None]):
    """The flow's steps and the next one (see the module doc)."""

    BINDINGS = [Binding("enter", "next", N_("Next step"), show=False),
                Binding("escape", "cancel", N_("Close"), show=False)]

    def __init__(self, state: GuidedState) -> None:
        super().__init__(classes="dialog")
        self.state = state

    def compose(self) -> ComposeResult:
        nxt = self.state.next_action()
        with Vertical(classes="dialog-box"):
            yield PlainLabel(_("Identify → tune → verify"), classes="dialog-title")
            yield Static("\n".join(self.state.lines()), id="guided-lines")
            with Horizontal(classes="dialog-buttons"):
                yield Button(Content(_("{action} [Enter]").format(action=_(_LABELS[nxt]))),
                             id="guided-next", variant="warning", disabled=self.state.tuning,
                             compact=True)
                yield Button(Content(_("Close [Esc]")), id="guided-close", compact=True)

    def on_mount(self) -> None:
        self.query_one("#guided-next", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "guided-next":
            self.action_next()
        else:
            self.dismiss(None)

    def action_next(self) -> None:
        if not self.state.tuning:
            nxt = self.state.next_action()
            self.dismiss(None if nxt == "done" else nxt)

    def action_cancel(self) -> None:
        self.dismiss(None)


async def run_tune(argv: Sequence[str]) -> tuple[int, str, str]:
    """Run the tuner's command line; (exit code, stdout, stderr)."""
    proc = await asyncio.create_subprocess_exec(
        *argv, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    try:
        out, err = await asyncio.wait_for(proc.communicate(), TUNE_TIMEOUT_S)
    except TimeoutError:
        proc.kill()
        await proc.wait()
        return 1, "", _("no result within {timeout_s:g} s").format(timeout_s=TUNE_TIMEOUT_S)
    return proc.returncode or 0, out.decode(), err.decode()


def tune_argv(model_version: int) -> list[str]:
    return [sys.executable, "-m", "app.cli", "tune", "--method", "robust", "--seed",
            str(TUNE_SEED), "--plant", str(model_version), "--save", "--json"]


async def guided_step(app: FertibenchApp, state: GuidedState, action: str, *,
                      start: Callable[[str, dict[str, Any]], Any],
                      runner: Callable[[Sequence[str]], Any] | None = None) -> None:
    """Carry out ``action`` (GuidedScreen's result). ``start(name, options)`` starts a
    procedure the way F5's Start does (who, material, confirmation)."""
    if action == "identify":
        await start("identify", {})
    elif action == "model" and state.model_version is not None:
        reply = await app.command("plant_model_activate", control=True,
                                  version=state.model_version)
        if reply is not None:
            state.model_live = True
            app.notify(_("plant model v{version} is live").format(version=state.model_version),
                       title=_("Guided"))
    elif action == "tune" and state.model_version is not None:
        state.tuning, state.tune_error = True, ""
        app.notify(_("tuning on the identified model (seconds)…"), title=_("Guided"))
        try:
            code, out, err = await (runner or run_tune)(tune_argv(state.model_version))
        finally:
            state.tuning = False
        if code != 0:
            state.tune_error = (" ".join(err.split())[-300:]
                                or _("exit code {code}").format(code=code))
            app.report_error(_("tune"), state.tune_error, code="TUNE")
            return
        result = json.loads(out)
        state.schedule_version = int(result["saved_version"])
        app.notify(_("schedule v{version} saved (not live yet)").format(
            version=state.schedule_version), title=_("Guided"))
    elif action == "schedule" and state.schedule_version is not None:
        reply = await app.command("schedule_activate", control=True,
                                  version=state.schedule_version)
        if reply is not None:
            state.schedule_live = True
            app.notify(_("schedule v{version} is live").format(
                version=state.schedule_version), title=_("Guided"))
    elif action == "verify":
        run_id = await start("compare-bench", {})
        if run_id:
            state.verify_run = str(run_id)


async def guided_flow(app: FertibenchApp, state: GuidedState, *,
                      start: Callable[[str, dict[str, Any]], Any]) -> None:
    """F5's ``^g``: the dialog on the flow's state (taken from the last procedure result
    first), then its step; again after a step that starts no procedure."""
    tracker = app.procedures
    state.take_identify(tracker.name, tracker.result)
    state.take_verify(tracker.run_id, tracker.result)
    while True:
        action = await app.push_screen_wait(GuidedScreen(state))
        if action is None:
            return
        await guided_step(app, state, action, start=start)
        if action in ("identify", "verify"):  # a procedure runs now: F5 shows it
            return
