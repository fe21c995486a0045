"""What the operator can make the engine do, as coroutines run in Textual workers.

A mixin of ``FertibenchApp``: every flow goes through ``command`` (errors become a
notification and an alarm-list entry with the engine's message, never a traceback),
takes control first when the command needs it (offering to take over from another
client), and asks for confirmation only when the bench would LEAVE stop. STOP itself
never asks and takes control even from another client: it is the safe state.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, TypeVar, overload

from app.engine.ipc import EngineError, EngineTimeout, EngineUnavailable
from app.i18n import N_, _, field, render
from app.tui.dialogs import ConfirmScreen, QuitScreen

if TYPE_CHECKING:
    from rich.console import RenderableType
    from textual.notifications import SeverityLevel
    from textual.screen import Screen

    from app.tui.link import Link
    from app.tui.state import BenchState

    _ResultT = TypeVar("_ResultT")

#: check_target kind -> the set_mode manual argument carrying the value.
MANUAL_ARGS = {"preset": "preset_kg_h", "rate_kg_h": "rate_kg_h", "voltage_v": "voltage_v",
               "flow_m3_h": "flow_m3_h", "frequency_hz": "frequency_hz"}

#: The engine's commands (and the UI's own flows) as a failure's title names them: the
#: command's name in English (what the protocol and the logs call it), a word in others.
COMMAND_NAMES = {
    "set_mode": N_("set_mode"), "check_target": N_("check_target"),
    "set_params": N_("set_params"), "get_params": N_("get_params"),
    "ack_alarm": N_("ack_alarm"), "bump_rate": N_("bump_rate"), "sim_set": N_("sim_set"),
    "take_control": N_("take_control"), "status": N_("status"),
    "schedule_versions": N_("schedule_versions"),
    "schedule_activate": N_("schedule_activate"), "quit": N_("quit"),
    "language": N_("language"),
}


def command_name(what: str) -> str:
    """``what`` (a command or flow name, or a description already in words) as shown."""
    return _(COMMAND_NAMES[what]) if what in COMMAND_NAMES else what


class Operations:
    """Command flows of the app (``self`` is the ``FertibenchApp``)."""

    link: Link
    state: BenchState
    last_error: str | None = None

    if TYPE_CHECKING:  # provided by textual.app.App[None] (the same signatures)
        def notify(self, message: str, *, title: str = "",
                   severity: SeverityLevel = "information", timeout: float | None = None,
                   markup: bool = True) -> None: ...

        @overload
        async def push_screen_wait(self, screen: Screen[_ResultT], *,
                                   mode: str | None = None) -> _ResultT: ...

        @overload
        async def push_screen_wait(self, screen: str, *, mode: str | None = None) -> Any: ...

        async def push_screen_wait(self, screen: Screen[_ResultT] | str, *,
                                   mode: str | None = None) -> _ResultT | Any: ...

        def refresh_screen(self) -> None: ...

        def run_flow(self, coro: Any, what: str) -> None: ...

        def exit(self, result: None = None, return_code: int = 0,
                 message: RenderableType | None = None) -> None: ...

    # -- plumbing ------------------------------------------------------------------------

    def report_error(self, what: str, message: str, code: str = "REFUSED") -> None:
        """Show a failed command: a notification, and ``code`` ``REFUSED`` (a typo, a
        target out of reach: what the operator tried) in the refusals log; any other
        code (``LINK``, ``UI``: the HMI itself failed) as an alarm-list entry."""
        self.last_error = message
        what = command_name(what)
        if code == "REFUSED":
            self.state.add_refusal(f"{what}: {message}")
        else:
            self.state.add_ui_alarm(code, f"{what}: {message}")
        title = (_("{what} refused") if code == "REFUSED" else _("{what} failed")).format(
            what=what)
        self.notify(message, title=title, severity="error", markup=False, timeout=8)
        self.refresh_screen()

    async def command(self, cmd: str, /, *, control: bool = False, force: bool = False,
                      **args: Any) -> dict[str, Any] | None:
        """Send ``cmd``; ``None`` (already reported) if it failed. ``control``: take
        control first (``force``: without asking, for STOP)."""
        if control and not await self.ensure_control(force=force):
            return None
        try:
            return await self.link.call(cmd, **args)
        except EngineError as exc:
            if "control" in str(exc) and control:
                self.state.controller = None  # our idea of who holds control was stale
            self.report_error(cmd, render(exc))
        except (EngineUnavailable, EngineTimeout) as exc:
            self.report_error(cmd, render(exc), code="LINK")
        return None

    async def ensure_control(self, force: bool = False) -> bool:
        """Hold control before a control command; offers to take over when another
        client has it (``force`` takes it without asking). False if not taken."""
        if self.state.have_control:
            return True
        try:
            try:
                reply = await self.link.call("take_control", force=force)
            except EngineError as exc:
                if force:
                    raise
                holder = self.state.control_text
                take = await self.push_screen_wait(ConfirmScreen(
                    _("Control is held by {holder}.").format(holder=holder),
                    [render(exc),
                     *_("Another client (a second TUI or a headless command) is operating\n"
                        "the bench. Take over? It loses control at once.").splitlines()],
                    yes=_("Take over"), no=_("Leave it")))
                if not take:
                    self.notify(_("command not sent: control stays with {holder}").format(
                        holder=holder), severity="warning")
                    return False
                reply = await self.link.call("take_control", force=True)
        except EngineError as exc:
            self.report_error("take_control", render(exc))
            return False
        except (EngineUnavailable, EngineTimeout) as exc:
            self.report_error("take_control", render(exc), code="LINK")
            return False
        self.state.client_id = reply.get("client_id", self.state.client_id)
        self.state.controller = self.state.client_id
        self.refresh_screen()
        return True

    async def confirm_leave_stop(self, description: str) -> bool:
        """Ask before the bench leaves STOP; True at once if it is already running."""
        if self.state.running:
            return True
        start = await self.push_screen_wait(ConfirmScreen(
            _("Start {what}?").format(what=description),
            [_("The bench leaves STOP: the metering motors will turn."),
             _("The engine starts a new run.")], yes=_("Start"), no=_("Cancel")))
        return bool(start)

    def commissioning_refusal(self, kind: str) -> str | None:
        """Why the engine would refuse a run of ``kind`` on this bench (not commissioned
        for its device configuration), before anything is asked or sent; None: it may."""
        info = self.state.get("commissioning")
        if kind == "commission" or not isinstance(info, dict) or info.get("allows_runs", True):
            return None
        if info.get("state") == "failed":
            return _("this bench failed its commissioning: commission it first (F5, "
                     "procedure commission), or override it (fertibench commission "
                     "--override REASON)")
        return _("this bench is not commissioned: commission it first (F5, procedure "
                 "commission), or override it (fertibench commission --override REASON)")

    def refuse(self, description: str, reason: str) -> None:
        """A target the bench cannot reach: nothing is sent, the reason is shown."""
        self.report_error(description, reason)

    # -- flows ---------------------------------------------------------------------------

    async def stop_bench(self) -> bool:
        """Put the engine in the safe state (``set_mode stop``) from anywhere."""
        if not self.link.connected:
            self.report_error(_("STOP"), _("not connected to the engine; STOP was not sent"),
                              code="LINK")
            return False
        result = await self.command("set_mode", control=True, force=True, mode="stop")
        if result is None:
            return False
        self.state.telemetry["mode"] = result.get("mode", "stop")
        self.notify(_("outputs in the safe state"), title=_("STOP"), severity="warning")
        self.refresh_screen()
        return True

    async def check_target(self, kind: str, value: float) -> dict[str, Any] | None:
        """The engine's ``check_target`` reply (``None`` if the call failed)."""
        return await self.command("check_target", kind=kind, value=value)

    async def start_manual(self, kind: str, value: float, description: str,
                           check: dict[str, Any] | None = None) -> bool:
        """Manual mode at ``value`` (``kind`` as in ``check_target``), refused with the
        engine's reason when the calibration and gate width cannot reach it (``check``:
        a ``check_target`` reply already in hand)."""
        if check is None and self.state.rig == "liquid":
            check = {"reachable": None}  # no check_target there: set_mode refuses itself
        if check is None:
            check = await self.check_target(kind, value)
        if check is None:
            return False
        if check.get("reachable") is False:
            self.refuse(description, field(check, "reason") or _("target not reachable"))
            return False
        refusal = None if self.state.running else self.commissioning_refusal("manual")
        if refusal is not None:
            self.refuse(_("manual {what}").format(what=description), refusal)
            return False
        if not await self.confirm_leave_stop(_("manual {what}").format(what=description)):
            return False
        sent = int(value) if kind == "preset" else value
        target_arg: dict[str, Any] = {MANUAL_ARGS[kind]: sent}  # never control/force
        result = await self.command("set_mode", control=True, mode="manual", **target_arg)
        if result is None:
            return False
        # the mirror knows at once (the mode_changed event may come after this reply)
        self.state.telemetry["mode"] = result.get("mode", "manual")
        self.notify(_("manual {what}, run {run_id}").format(
            what=description, run_id=result.get("run_id")), title=_("Running"))
        return True

    async def start_auto(self, speed_source: str = "sensors",
                         speed_kmh: float | None = None) -> bool:
        """Auto mode: the rate follows the measured (or a fixed) ground speed."""
        refusal = None if self.state.running else self.commissioning_refusal("auto")
        if refusal is not None:
            self.refuse(_("auto"), refusal)
            return False
        if not await self.confirm_leave_stop(_("auto (rate follows ground speed)")):
            return False
        args: dict[str, Any] = {"mode": "auto", "speed_source": speed_source}
        if speed_source == "fixed" and speed_kmh is not None:
            args["speed_kmh"] = speed_kmh
        result = await self.command("set_mode", control=True, **args)
        if result is None:
            return False
        self.notify(_("auto, run {run_id}").format(run_id=result.get("run_id")),
                    title=_("Running"))
        return True

    async def bump_rate(self, steps: int) -> None:
        """Target rate ± one ``machine.rate_step_pct`` step."""
        result = await self.command("bump_rate", control=True, steps=steps)
        if result is not None:
            self.notify(_("target {target}").format(target=result.get("target")),
                        title=_("Rate +") if steps > 0 else _("Rate -"))

    async def set_sim_speed(self, speed_kmh: float) -> None:
        """Simulated bench: drive the ground-speed wheels at ``speed_kmh``."""
        if await self.command("sim_set", control=True, ground_speed_kmh=speed_kmh) is not None:
            self.notify(_("simulated ground speed {speed_kmh:g} km/h").format(
                speed_kmh=speed_kmh))

    async def acknowledge(self, key: str | None) -> None:
        """Acknowledge the alarm with row key ``key`` (UI entries locally)."""
        alarm = self.state.alarms.get(key or "")
        if alarm is None or alarm.acknowledged:
            return
        if alarm.source == "ui":
            alarm.acknowledged = True
        elif await self.command("ack_alarm", control=True, id=alarm.id) is not None:
            alarm.acknowledged = True
        self.refresh_screen()

    async def acknowledge_all(self) -> None:
        """Acknowledge every alarm (engine ones through the engine)."""
        if any(a.source == "engine" and not a.acknowledged for a in self.state.alarms.values()):
            if await self.command("ack_alarm", control=True, all=True) is None:
                return
        for alarm in self.state.alarms.values():
            alarm.acknowledged = True
        self.refresh_screen()

    async def take_control(self) -> None:
        """Take control now (palette / ctrl+t); offers to take over if held."""
        if self.state.have_control:
            self.notify(_("this TUI already holds control"))
        elif await self.ensure_control():
            self.notify(_("this TUI now holds control"))

    async def quit_flow(self) -> None:
        """Close the TUI; while a run is active ask: stop the bench or leave it running."""
        if self.link.connected and self.state.running:
            choice = await self.push_screen_wait(QuitScreen(self.state.mode or "?",
                                                            self.state.get("run_id")))
            if choice is None:
                return
            if choice == "stop" and not await self.stop_bench():
                return
        self.exit()
