"""The engine's command handler (docs/engine-protocol.md): validates arguments on the
IPC thread, then runs the change on the loop thread via ``Engine.submit``.

Arguments are strict: an unknown argument, a wrong type or a value out of range is an
error reply naming the argument and the allowed values; nothing is clipped.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.config import ConfigError, build, controller_kind
from app.engine._checks import person_text
from app.engine.handler_records import RecordCommands
from app.engine.ipc import CommandError
from app.engine.ipc_schema import COMMANDS, GranularTargetKind, LiquidTargetKind, arg_bound
from app.engine.rigs import CommandRefused, GranularRig, GranularTarget
from app.engine.store import NotFound
from control.calibration import OutOfRange
from control.rates import MANUAL_PRESETS_KG_H
from control.schedule import GainSchedule
from control.text import Msg, text_of

if TYPE_CHECKING:
    from app.engine.core import Engine

PARAM_SECTIONS = ("machine", "controller", "alarms")


def _num(args: dict, name: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    value = args.get(name)
    number = not isinstance(value, bool) and isinstance(value, int | float) \
        and math.isfinite(value)
    if number and isinstance(value, int | float) and lo <= value <= hi:
        return float(value)
    shown = f"{value:g}" if number else repr(value)
    if math.isfinite(hi):
        raise CommandError(Msg("{name} must be a finite number within [{lo:g}, {hi:g}], got "
                               "{value}", name=name, lo=lo, hi=hi, value=shown))
    raise CommandError(Msg("{name} must be a finite number >= {lo:g}, got {value}",
                           name=name, lo=lo, value=shown))


def _declared_only(cmd: str, args: dict[str, Any]) -> None:
    """Refuse an argument that app.engine.ipc_schema does not declare for ``cmd`` (the
    one list of each command's arguments; the docs are generated from it)."""
    spec = COMMANDS[cmd]
    allowed = spec.allowed(args)
    extra = sorted(set(args) - allowed)
    if extra:
        label = f"{cmd} {args['mode']}" if spec.variants and isinstance(
            args.get("mode"), str) and args["mode"] in dict(spec.variants) else cmd
        raise CommandError(Msg("{label}: unknown argument(s) {extra}; allowed: {allowed}",
                               label=label, extra=extra, allowed=sorted(allowed)))


#: The manual target arguments per rig and the target kind each sets.
GRANULAR_MANUAL: dict[str, GranularTargetKind] = {
    "preset_kg_h": "rate_kg_h", "rate_kg_h": "rate_kg_h", "voltage_v": "voltage_v",
    "speed_rpm": "speed_rpm"}
LIQUID_MANUAL: dict[str, LiquidTargetKind] = {"flow_m3_h": "flow_m3_h",
                                               "frequency_hz": "frequency_hz"}

#: Longest engine-side run duration [s of bench time] (a week).
MAX_RUN_DURATION_S = 7 * 24 * 3600.0


def _run_limits(args: dict, caller: int | None) -> tuple[float | None, int | None] | None:
    """Pop ``duration_s`` and ``stop_on_disconnect`` off a set_mode's arguments:
    (duration, leasing client) or None when neither was given."""
    if "duration_s" not in args and "stop_on_disconnect" not in args:
        return None
    if args.get("mode") == "stop":
        raise CommandError(Msg("set_mode stop: duration_s and stop_on_disconnect limit a run"))
    duration = args.pop("duration_s", None)
    if duration is not None:
        if isinstance(duration, bool) or not isinstance(duration, int | float) or not (
                math.isfinite(duration) and 0.0 < duration <= MAX_RUN_DURATION_S):
            raise CommandError(Msg("duration_s must be a number in (0, {MAX_RUN_DURATION_S:g}] "
                                   "s, got {duration!r}",
                                   MAX_RUN_DURATION_S=MAX_RUN_DURATION_S, duration=duration))
        duration = float(duration)
    lease = args.pop("stop_on_disconnect", False)
    if not isinstance(lease, bool):
        raise CommandError(Msg("stop_on_disconnect must be true or false, got {lease!r}",
                               lease=lease))
    return duration, (caller if lease else None)


class EngineHandler(RecordCommands):
    """Callable handler for :class:`app.engine.ipc.IpcServer`."""

    #: Commands that need control: those app.engine.ipc_schema declares so.
    CONTROL_COMMANDS = frozenset(n for n, c in COMMANDS.items() if c.control)

    def __init__(self, engine: Engine, socket_path: Path) -> None:
        """Built on a finished engine (it owns the config); ``socket_path`` is where the
        server listens (``status`` names it)."""
        self.engine = engine
        self.socket_path = Path(socket_path)
        self._caller: int | None = None

    def on_client_closed(self, client_id: int) -> None:
        """A client disconnected: a run it leased (``stop_on_disconnect``) stops."""
        engine = self.engine
        if engine.lease_client == client_id:
            engine.submit(lambda: engine.client_gone(client_id))

    def __call__(self, client_id: int, cmd: str, args: dict[str, Any]) -> dict[str, Any]:
        self._caller = client_id  # commands run one at a time on the IPC command thread
        method = getattr(self, f"cmd_{cmd}", None)
        if method is None:
            known = sorted(n[4:] for n in dir(self) if n.startswith("cmd_"))
            raise CommandError(Msg("unknown command {cmd!r}; known: {known}",
                                   cmd=cmd, known=', '.join(known)))
        _declared_only(cmd, args)
        try:
            return method(args) or {}
        except (CommandRefused, OutOfRange, ConfigError, ValueError) as exc:
            raise CommandError(text_of(exc)) from None

    # read commands ---------------------------------------------------------------
    def cmd_status(self, args: dict) -> dict:
        e = self.engine
        cfg = e.cfg
        try:  # on the loop thread (the procedure changes there); a stuck loop: unknown
            procedure = e.submit(e.procedure_context.describe, timeout_s=2.0)
        except Exception:  # noqa: BLE001 - status must answer whatever the loop does
            procedure = None
        return {"running": True, "pid": os.getpid(), "socket": str(self.socket_path),
                "bench": cfg.bench.name, "rig": cfg.bench.rig, "simulated": cfg.bench.simulated,
                "mode": e.mode, "run_id": e.runbook.run_id, "session_id": e.runbook.session_id,
                "alarms": e.alarms.snapshot(), "time_scale": e.time_scale,
                "clock_held": e.held_for_operator(),
                "config_source": cfg.source, "config_hash": cfg.hash,
                "calibration_version": e.runbook.calibration_version,
                "devices": e.device_states(), "t_s": e.now_s,
                "scheduling": e.scheduling,
                "procedure": procedure,
                # what the next procedure start offers: the last values used, else config
                **e.runbook.people_defaults(),
                "last_procedure": e.procedure_context.last_procedure,
                "commissioning": e.commissioning.to_dict(e.commissioning_run()),
                "program_refusal": e.program_refusal,
                "lab": e.lab_status() if e.lab_status is not None else {"configured": False}}

    def cmd_get_params(self, args: dict) -> dict:
        cfg, rig = self.engine.cfg, self.engine.rig
        out = {k: dataclasses.asdict(getattr(cfg, k)) for k in PARAM_SECTIONS}
        out["calibration"] = dataclasses.asdict(cfg.calibration)
        if isinstance(rig, GranularRig):
            cal = rig.calibration
            out["calibration"].update(
                slope_rpm_per_v=cal.speed.slope_rpm_per_v, intercept_rpm=cal.speed.intercept_rpm,
                c0_g_min=cal.discharge.c0_g_min, cn_g_min_per_rpm=cal.discharge.cn_g_min_per_rpm,
                cl_g_min_per_mm=cal.discharge.cl_g_min_per_mm, version=cal.version)
            if rig.schedule is not None:
                out["schedule"] = rig.schedule.to_dict()
        # What actually runs ("default" resolved) and where its schedule came from.
        out["controller_running"] = dict(self.engine.runbook.controller)
        return out

    def cmd_check_target(self, args: dict) -> dict:
        rig = self.engine.rig
        kind = args.get("kind")
        if not isinstance(rig, GranularRig):
            raise CommandError(Msg("check_target: the liquid rig checks flow targets in set_mode"))
        value = _num(args, "value", 0.0)
        flow = None  # a voltage target has no flow to report, reachable or not
        try:
            if kind in ("preset", "rate_kg_h"):
                flow = rig.flow_for_rate_kg_h(value)
            elif kind == "rate_kg_ha":
                b = arg_bound("check_target", "speed_kmh")
                flow = rig.flow_for_rate_kg_ha(value, _num(args, "speed_kmh", b.lo, b.hi))
            elif kind == "voltage_v":
                vmax = rig.calibration.max_voltage_v
                if value > vmax:
                    raise CommandRefused(Msg("voltage_v must be within [0, {vmax:g}] V "
                                             "(calibration.max_voltage_v), got {value:g} V",
                                             vmax=vmax, value=value))
                speed = rig.calibration.speed_for_voltage_rpm(value)
                return {"reachable": True, "reason": None, "target_speed_rpm": speed,
                        "target_voltage_v": value, "target_flow_g_min": None}
            else:
                raise CommandError(Msg("kind must be one of preset, rate_kg_h, rate_kg_ha, "
                                       "voltage_v; got {kind!r}",
                                       kind=kind))
            speed, volts = rig.check_flow(flow)
        except CommandRefused as exc:
            return {"reachable": False, "reason": text_of(exc), "target_speed_rpm": None,
                    "target_voltage_v": None, "target_flow_g_min": flow}
        return {"reachable": True, "reason": None, "target_speed_rpm": speed,
                "target_voltage_v": volts, "target_flow_g_min": flow}

    # control commands ------------------------------------------------------------
    def cmd_set_mode(self, args: dict) -> dict:
        args = dict(args)
        limits = _run_limits(args, self._caller)
        result = self._set_mode(args)
        if result.get("run_id") is not None and limits is not None:
            duration, lease = limits
            self._on_loop(lambda: self.engine.limit_run(duration_s=duration,
                                                        lease_client=lease))
        return result

    def _set_mode(self, args: dict) -> dict:
        mode = args.get("mode")
        rig = self.engine.rig
        if mode == "stop":
            self._on_loop(lambda: self.engine.enter_mode("stop"))
            return {"mode": "stop", "run_id": None}
        if mode == "manual":
            given = [k for k in ("preset_kg_h", "rate_kg_h", "voltage_v", "speed_rpm",
                                 "flow_m3_h", "frequency_hz") if k in args]
            if len(given) != 1:
                raise CommandError(Msg("set_mode manual needs exactly one of preset_kg_h, "
                                       "rate_kg_h, voltage_v, speed_rpm (granular) or "
                                       "flow_m3_h, frequency_hz (liquid); got {given}",
                                       given=given))
            key = given[0]
            b = arg_bound("set_mode", key)
            value = _num(args, key, b.lo, b.hi)
            if key == "preset_kg_h" and value not in MANUAL_PRESETS_KG_H:
                raise CommandError(Msg("preset_kg_h must be one of {MANUAL_PRESETS_KG_H}, got "
                                       "{value:g}",
                                       MANUAL_PRESETS_KG_H=list(MANUAL_PRESETS_KG_H), value=value))
            if isinstance(rig, GranularRig):
                if key not in GRANULAR_MANUAL:
                    raise CommandError(Msg("{key} is for the liquid rig", key=key))
                target = GranularTarget(GRANULAR_MANUAL[key], value)

                def apply() -> str | None:
                    rig.set_target(target)
                    return self.engine.enter_mode("manual")
            else:
                if key not in LIQUID_MANUAL:
                    raise CommandError(Msg("{key} is for the granular rig", key=key))
                liquid_kind = LIQUID_MANUAL[key]

                def apply() -> str | None:
                    rig.set_target(liquid_kind, value)
                    return self.engine.enter_mode("manual")
            return {"mode": "manual", "run_id": self._on_loop(apply)}
        if mode == "auto":
            if not isinstance(rig, GranularRig):
                raise CommandError(Msg("mode 'auto' follows the ground speed: granular rig only"))
            b = arg_bound("set_mode", "rate_kg_ha")
            rate = (_num(args, "rate_kg_ha", b.lo, b.hi) if "rate_kg_ha" in args
                    else self.engine.cfg.machine.target_rate_kg_ha)
            source = args.get("speed_source", "sensors")
            if source not in ("sensors", "fixed"):
                raise CommandError(Msg("speed_source must be 'sensors' or 'fixed', got "
                                       "{source!r}",
                                       source=source))
            b = arg_bound("set_mode", "speed_kmh")
            speed = _num(args, "speed_kmh", b.lo, b.hi) if source == "fixed" else 0.0
            target = GranularTarget("auto", rate, source, speed)

            def apply_auto() -> str | None:
                rig.set_target(target)
                return self.engine.enter_mode("auto")
            return {"mode": "auto", "run_id": self._on_loop(apply_auto)}
        raise CommandError(Msg("mode must be one of 'stop', 'manual', 'auto'; got {mode!r}",
                               mode=mode))

    def cmd_bump_rate(self, args: dict) -> dict:
        steps = args.get("steps")
        if steps not in (1, -1):
            raise CommandError(Msg("steps must be +1 or -1, got {steps!r}", steps=steps))
        rig = self.engine.rig
        if not isinstance(rig, GranularRig) or rig.target.kind not in ("auto", "rate_kg_h"):
            raise CommandError(Msg("bump_rate needs a rate target (manual rate or auto mode)"))
        pct = self.engine.cfg.machine.rate_step_pct

        def apply() -> float:
            t = rig.target
            rig.set_target(dataclasses.replace(t, value=t.value * (1 + steps * pct / 100)))
            self.engine.note_new_target()
            return rig.target.value
        return {"target": self._on_loop(apply)}

    def cmd_ack_alarm(self, args: dict) -> dict:
        if args.get("all") is True:
            return {"acknowledged": self._on_loop(lambda: self.engine.alarms.acknowledge())}
        alarm_id = args.get("id")
        if isinstance(alarm_id, bool) or not isinstance(alarm_id, int):
            raise CommandError(Msg("id must be an alarm id (integer) or all=true, got "
                                   "{alarm_id!r}",
                                   alarm_id=alarm_id))
        return {"acknowledged": self._on_loop(lambda: self.engine.alarms.acknowledge(alarm_id))}

    def cmd_set_params(self, args: dict) -> dict:
        e = self.engine
        cfg = e.cfg
        changes: dict[str, list] = {}
        new_sections = {}
        for section in PARAM_SECTIONS:
            if section not in args:
                continue
            part = args[section]
            if not isinstance(part, dict):
                raise CommandError(Msg("{section} must be a table of keys", section=section))
            old = getattr(cfg, section)
            merged = {**dataclasses.asdict(old), **part}
            new = build(type(old), merged, section)
            new_sections[section] = new
            for k in part:
                if getattr(old, k) != getattr(new, k):
                    changes[f"{section}.{k}"] = [getattr(old, k), getattr(new, k)]
        schedule = getattr(e.rig, "schedule", None)
        if "schedule" in args:
            schedule = GainSchedule.from_dict(args["schedule"])
            changes["schedule"] = ["(previous)", schedule.to_dict()]
        new_cfg = dataclasses.replace(cfg, **new_sections)
        if new_cfg.controller.sample_time_s != cfg.controller.sample_time_s:
            raise CommandError(Msg("controller.sample_time_s: changes need an engine restart "
                                   "(the schedule and the records are set up for the period)"))

        meta = None
        if "schedule" not in args and controller_kind(new_cfg) != controller_kind(cfg):
            # Another kind of controller: its own schedule (built-in / stored / preset).
            from app.engine.service import resolve_schedule

            try:
                schedule, meta = resolve_schedule(new_cfg, e.runbook.store)
            except ValueError as exc:
                raise CommandError(text_of(exc)) from None

        def apply() -> None:
            rig = e.rig
            if isinstance(rig, GranularRig):
                rig.reconfigure(new_cfg, rig.calibration, schedule)
            else:  # the liquid rig has no speed calibration
                rig.reconfigure(new_cfg, None, schedule)
            e.cfg = new_cfg
            if meta is not None:
                e.runbook.controller = meta
        self._on_loop(apply)
        e.publish("event", "params_changed", {"changed": changes})
        return {"changed": changes}

    def cmd_sim_set(self, args: dict) -> dict:
        sim = self._sim()
        b = arg_bound("sim_set", "ground_speed_kmh")
        speed = _num(args, "ground_speed_kmh", b.lo, b.hi)
        self._on_loop(lambda: sim.set_ground_speed_kmh(speed))
        return {}

    def cmd_sim_faults(self, args: dict) -> dict:
        sim = self._sim()
        if "clear" in args:
            if args["clear"] is not True or len(args) > 1:
                raise CommandError(Msg("sim_faults: clear must be true and given alone (clear "
                                       "every fault), got {args!r}",
                                       args=args))
            self._on_loop(sim.clear_faults)
            return {"faults": sim.describe_faults()}
        return {"faults": self._on_loop(lambda: sim.set_faults(**args))}

    def _sim(self) -> Any:
        sim = self.engine.devices.sim
        if sim is None:
            raise CommandError(Msg("sim commands need the simulated bench (bench.simulated = "
                                   "true)"))
        return sim

    def cmd_procedure_start(self, args: dict) -> dict:
        name, options = args.get("procedure"), args.get("options")
        resume = args.get("resume_run_id")
        people = {}
        for key in ("operator", "material"):
            if args.get(key) is not None:
                try:
                    people[key] = person_text(key, args[key])
                except ValueError as exc:
                    raise CommandError(text_of(exc)) from None
        if resume is None and not isinstance(name, str):
            from app.engine.procedures import PROCEDURES

            raise CommandError(Msg("procedure must name a procedure ({procedures})",
                                   procedures=', '.join(PROCEDURES)))
        if options is not None and not isinstance(options, dict):
            raise CommandError(Msg("options must be a table of procedure options"))
        try:
            run_id = self._on_loop(lambda: self.engine.start_procedure(name, options, resume,
                                                                       **people))
        except NotFound:
            raise CommandError(Msg("resume_run_id: unknown run id {resume!r} (not in this "
                                   "bench's store)",
                                   resume=resume)) from None
        return {"run_id": run_id}

    def _procedure(self, args: dict) -> Any:
        proc = self.engine.procedure
        run_id = args.get("run_id")
        if proc is None or run_id != self.engine.runbook.run_id:
            raise CommandError(Msg("run_id: no procedure {run_id!r} is running", run_id=run_id))
        return proc

    def cmd_procedure_input(self, args: dict) -> dict:
        kind, data = args.get("kind"), args.get("data") or {}
        if not isinstance(kind, str) or not isinstance(data, dict):
            raise CommandError(Msg("procedure_input needs kind (weight, confirm, tachometer, "
                                   "override, activate) and a data table"))

        def apply() -> dict:
            from app.engine.procedures import ConfirmRequired

            proc = self._procedure(args)
            try:
                point = proc.submit_input(kind, data)
            except ConfirmRequired as exc:
                return {"accepted": False, "confirm_required": text_of(exc)}
            return {"accepted": True, "point": point}
        return self._on_loop(apply)

    def cmd_procedure_abort(self, args: dict) -> dict:
        self._on_loop(lambda: self._procedure(args).abort())
        return {}

    def cmd_procedure_status(self, args: dict) -> dict:
        return {"procedure": self._on_loop(self.engine.procedure_context.describe)}

    def cmd_commission_override(self, args: dict) -> dict:
        """Let this device configuration run without a passed commissioning; the
        ``reason`` (and ``operator``) are recorded (app.engine.commissioning)."""
        try:
            reason = person_text("reason", args.get("reason"), max_len=400)
            operator = person_text("operator", args.get("operator") or "")
        except ValueError as exc:
            raise CommandError(text_of(exc)) from None
        if not reason:
            raise CommandError(Msg("reason must say why commissioning is overridden"))
        e = self.engine

        def apply() -> dict:
            e.runbook.store.add_commissioning(e.cfg.bench.name, e.cfg.devices_hash,
                                              "overridden", reason=reason,
                                              operator=operator or None)
            e.refresh_commissioning()
            return e.commissioning.to_dict()
        return {"commissioning": self._on_loop(apply)}

    def cmd_shutdown(self, args: dict) -> dict:
        self.engine.request_stop()
        return {}
