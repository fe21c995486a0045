"""What the engine protocol carries: every command's arguments, the telemetry keys and the
events, declared once.

:data:`COMMANDS` is the single owner of each command's argument names: the handler
(:class:`app.engine.handler.EngineHandler`) refuses an argument that is not declared
here before its method runs, and ``docs/engine-protocol.md``'s tables are generated from
this module (``python -m app.engine.ipc_doc --write docs/engine-protocol.md``; a test
fails when the document, the handler's ``cmd_*`` methods, its control set or the live
telemetry drift from it). The value checks (ranges, units) stay with the handler and
the rigs, next to what they protect; each :class:`Arg` says them in words for the table.

The telemetry payload is typed (:class:`CoreTelemetry`, :class:`GranularTelemetry`,
:class:`LiquidTelemetry`): the rigs' ``telemetry()`` return these, so mypy refuses a key
that is not declared, and a test compares a live snapshot of each rig with them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, TypedDict

from app.bounds import Bound
from control.text import Msg

ArgType = Literal["number", "integer", "bool", "string", "table", "list", "any"]

#: The engine's modes (telemetry ``mode``; ``set_mode`` takes the first three).
Mode = Literal["stop", "manual", "auto", "procedure"]
#: Granular targets (app.engine.rigs.GranularTarget.kind; "none" before the first).
GranularTargetKind = Literal["none", "voltage_v", "rate_kg_h", "auto", "speed_rpm",
                             "flow_g_min"]
#: Liquid targets (app.engine.rig_liquid.LiquidRig.set_target).
LiquidTargetKind = Literal["flow_m3_h", "frequency_hz"]
#: Where auto mode's ground speed comes from.
SpeedSource = Literal["sensors", "fixed"]


@dataclass(frozen=True)
class Arg:
    """One argument: its JSON type, whether it must be given, what it means; ``bound``:
    its range and unit (app.bounds), which the handler checks and the CLI's flags use."""

    name: str
    type: ArgType
    doc: str = ""
    required: bool = False
    bound: Bound | None = None

    def render(self) -> str:
        head = f"`{self.name}{'' if self.required else '?'}`"
        parts = [p for p in (self.bound.text if self.bound else "", self.doc) if p]
        return f"{head} ({self.type}{': ' + ' '.join(parts) if parts else ''})"


@dataclass(frozen=True)
class Command:
    """One command: ``control`` -- the client must hold control; ``args`` -- every
    argument it accepts (or, for ``set_mode``, ``variants``: the arguments per ``mode``);
    ``open_args`` -- the names are checked by the callee (``sim_faults``: the simulator's
    fault names, listed in the doc); ``result`` -- what a success reply carries."""

    name: str
    control: bool
    result: str
    args: tuple[Arg, ...] = ()
    variants: tuple[tuple[str, tuple[Arg, ...]], ...] = ()
    server: bool = False
    doc: str = ""

    def allowed(self, args: dict[str, Any]) -> set[str]:
        """Argument names allowed for these ``args``; with ``variants`` (set_mode), those
        of the given ``mode`` plus ``args`` unless that variant is empty (stop)."""
        if not self.variants:
            return {a.name for a in self.args}
        for mode, variant in self.variants:
            if args.get("mode") == mode:
                shared = self.args if variant else ()
                return {"mode", *(a.name for a in (*variant, *shared))}
        return {"mode"}


def _a(name: str, type_: ArgType, doc: str = "", required: bool = False,
       bound: Bound | None = None) -> Arg:
    return Arg(name, type_, doc, required, bound)


def arg_bound(cmd: str, name: str) -> Bound:
    """The declared range of argument ``name`` of ``cmd`` (set_mode: of any mode)."""
    c = COMMANDS[cmd]
    for a in (*c.args, *(x for _, v in c.variants for x in v)):
        if a.name == name and a.bound is not None:
            return a.bound
    raise KeyError(Msg("{cmd}.{name} declares no range", cmd=cmd, name=name))


_RUN_LIMITS = (
    _a("duration_s", "number", "bench seconds in (0, 604800]: the engine ends the run then, "
       "whatever happens to the client (`run_ended.ended_by` \"duration reached\")"),
    _a("stop_on_disconnect", "bool", "the run stops within 1 s of this client's disconnect "
       "(status `aborted`); the TUI sets neither (its runs survive a dropped SSH session)"),
)
#: The manual targets' bounds come before the rig's own (calibration, pump) checks:
#: beyond them a number is a typing error, and the rate formulas would overflow.
_MANUAL = (
    _a("preset_kg_h", "number", "200, 150, 100 or 50 (granular)", bound=Bound(0, 200, "kg/h")),
    _a("rate_kg_h", "number", "(granular; then the calibration's reach)",
       bound=Bound(0, 10_000, "kg/h")),
    _a("voltage_v", "number", "within the calibration's max (granular, open loop)",
       bound=Bound(0, 10, "V")),
    _a("speed_rpm", "number", "(granular, closed-loop shaft speed)",
       bound=Bound(0, 1000, "r/min")),
    _a("flow_m3_h", "number", "(liquid)", bound=Bound(0, 100, "m³/h")),
    _a("frequency_hz", "number", "(liquid, open loop)", bound=Bound(0, 400, "Hz")),
)
_AUTO = (
    _a("rate_kg_ha", "number", "(default machine.target_rate_kg_ha)",
       bound=Bound(0, 5000, "kg/ha")),
    _a("speed_source", "string", "\"sensors\" (default) or \"fixed\""),
    _a("speed_kmh", "number", "with speed_source \"fixed\"", bound=Bound(0, 30, "km/h")),
)
_RUN_ID = _a("run_id", "string", "the running procedure's run", required=True)

COMMANDS: dict[str, Command] = {c.name: c for c in (
    # server -----------------------------------------------------------------------
    Command("take_control", False, "`{control, client_id, previous}`",
            (_a("force", "bool", "take it over from the client that holds it"),),
            server=True),
    Command("release_control", False, "`{released}`", server=True),
    Command("subscribe", False, "`{telemetry, events}`",
            (_a("telemetry", "bool", "default true"), _a("events", "bool", "default true")),
            server=True, doc="clients start unsubscribed"),
    Command("unsubscribe", False, "`{telemetry, events}`",
            (_a("telemetry", "bool", "default true"), _a("events", "bool", "default true")),
            server=True),
    Command("session", False, "`{client_id, control, controller, telemetry, events, "
            "events_dropped}`: who am I, who holds control",
            server=True),
    # engine: reading ----------------------------------------------------------------
    Command("status", False,
            "`{running, pid, socket, bench, rig, simulated, mode, run_id, session_id, "
            "alarms:[alarm...], time_scale, clock_held, config_source, config_hash, "
            "calibration_version, devices:{name: {ok, error}}, t_s, scheduling, procedure, "
            "operator_default, material_default, last_procedure, commissioning, "
            "program_refusal, lab}` (`scheduling`: what the loop thread was granted, e.g. "
            "\"SCHED_FIFO 10\"; `time_scale` 1, a factor up to 10 or \"max\"; `clock_held`: "
            "at \"max\" the bench clock stands still while a procedure waits for the "
            "operator; `procedure`: the running one as in telemetry; `last_procedure`: "
            "`{run_id, name, status, state, passed, summary, points_done, points_total, "
            "ended_at_s}` of the last one that ended; `commissioning`: `{state, "
            "devices_hash, simulated, allows_runs, at, run_id, reason, operator}` "
            "(docs/commissioning.md); `program_refusal`: why the PLC is not driven, else null; "
            "`lab`: the lab replication (docs/lab.md): `{configured: false}` or `{configured, "
            "state, lab, bench_id, backlog, rejected, oldest_queued_at, last_attempt_at, "
            "last_sync_at, last_error, failing_since, shipped_total}`)"),
    Command("get_params", False,
            "`{machine, controller, alarms, calibration, schedule?, controller_running}` "
            "(the config sections; `controller_running`: what runs, `\"default\"` resolved, "
            "with `schedule_source`, `schedule_version`)"),
    Command("check_target", False,
            "`{reachable, reason, target_speed_rpm, target_voltage_v, target_flow_g_min}` "
            "(granular)",
            (_a("kind", "string", "preset, rate_kg_h, rate_kg_ha or voltage_v", required=True),
             _a("value", "number", ">= 0 in the kind's unit", required=True),
             _a("speed_kmh", "number", "for rate_kg_ha", bound=Bound(0, 30, "km/h")))),
    Command("run_summary", False,
            "the `run_ended` summary of a run that ended in this engine session",
            (_a("run_id", "string", "a run of this engine session", required=True),)),
    Command("procedure_status", False, "`{procedure}` (as in telemetry, null when none runs)"),
    Command("procedure_runs", False,
            "`{runs: [{id, kind, status, started_at, points}]}`, newest first (`points`: "
            "measured points, not the catches' records)",
            (_a("limit", "integer", "[1, 500] recent runs looked at, default 30"),
             _a("resumable", "bool", "default true: only aborted or failed runs"))),
    Command("run_points", False, "`{points: [{point_key, repetition, data}]}`",
            (_a("run_id", "string", "a run in this bench's store", required=True),)),
    Command("write_report", False,
            "`{run_id, path}`: the HTML report written into the engine's "
            "`<data dir>/reports/` (a path on the engine's machine)",
            (_a("run_id", "string", "a procedure run; default the newest one"),
             _a("lang", "string", "the report's language, en or zh (the client's); default "
                "en; a zh report goes to `<run_id>.zh.html`"))),
    Command("schedule_versions", False,
            "`{live, kind, versions:[{version, created_at, note, active, diff:[{segment, "
            "field, old, new}]}]}` (diff against the schedule that runs)"),
    # engine: control ----------------------------------------------------------------
    Command("set_mode", True,
            "`{mode, run_id}`: leaving stop starts a run; an unreachable target is an error "
            "with the reason (never clipped)",
            _RUN_LIMITS, variants=(("stop", ()), ("manual", _MANUAL), ("auto", _AUTO)),
            doc="`mode` is \"stop\", \"manual\" (exactly one target) or \"auto\" "
                "(granular); a later set_mode with duration_s or stop_on_disconnect "
                "replaces both"),
    Command("set_params", True,
            "`{changed: {\"section.key\": [old, new]}}`; applied bumplessly at the next cycle",
            (_a("machine", "table", "partial [machine] section"),
             _a("controller", "table", "partial [controller] section"),
             _a("alarms", "table", "partial [alarms] section"),
             _a("schedule", "table", "`{key, segments}`, a whole schedule"))),
    Command("schedule_activate", True,
            "`{controller_running}`; the predictive controller switches bumplessly",
            (_a("version", "integer", ">= 1, a stored schedule version", required=True),)),
    Command("plant_model_activate", True,
            "`{version, model}`; the controller's model becomes the identified plant (in "
            "stop only)",
            (_a("version", "integer", ">= 1, a stored plant-model version", required=True),)),
    Command("bump_rate", True, "`{target}` (the new rate)",
            (_a("steps", "integer", "+1 or -1 (± machine.rate_step_pct)", required=True),)),
    Command("ack_alarm", True, "`{acknowledged: [ids]}`",
            (_a("id", "integer", "an alarm id"), _a("all", "bool", "true: every alarm"))),
    Command("sim_set", True, "`{}` (simulated bench only)",
            (_a("ground_speed_kmh", "number", required=True, bound=Bound(0, 30, "km/h")),)),
    Command("sim_faults", True, "`{faults}` (simulated bench only)",
            (_a("clear", "bool", "true: clear every fault"),
             *(_a(n, "number", "probability [0, 1]") for n in
               ("drop_probability", "corrupt_probability")),
             _a("delay_s", "number", "Modbus reply delay [s]"),
             _a("slow_byte_s", "number", "gap between reply bytes [s]"),
             _a("outage_s", "number", "Modbus outage, both directions [s]"),
             *(_a(n, "bool") for n in ("wheel_1_stuck", "wheel_2_stuck", "shaft_stuck",
                                       "hopper_empty", "scale_unstable", "scale_no_reply")),
             _a("wheel_1_slip", "number", "fraction of travel the wheel-1 roller sees"),
             _a("scale_error_reply", "string", "\"ES\", \"EL\" or null")),
            doc="ranges: devices/sim/faults.py"),
    Command("procedure_start", True,
            "`{run_id}`; on a real bench every procedure but commission is refused until "
            "the device configuration is commissioned or overridden",
            (_a("procedure", "string", "calibrate-speed, calibrate-discharge, "
                "flowmeter-accuracy, constant-speed, commission, identify, sequence or "
                "compare-bench (not with resume_run_id)"),
             _a("options", "table", "the procedure's options (procedure docs)"),
             _a("resume_run_id", "string", "resume this interrupted run"),
             _a("operator", "string", "at most 80 printable characters"),
             _a("material", "string", "at most 80 printable characters"))),
    Command("procedure_input", True,
            "`{accepted, point}` or `{accepted: false, confirm_required}`",
            (_RUN_ID,
             _a("kind", "string", "weight `{value, unit, confirm?}`, confirm `{}`, "
                "tachometer `{speed_rpm}`, reading `{value}` (an instrument reading), "
                "repeat `{}`, override `{reason}`, activate `{activate}`", required=True),
             _a("data", "table", "by kind; may carry point_key / repetition"))),
    Command("procedure_abort", True, "`{}`", (_RUN_ID,)),
    Command("commission_override", True,
            "`{commissioning}`: the device configuration may run without a passed "
            "commissioning; recorded with the reason",
            (_a("reason", "string", "1-400 printable characters", required=True),
             _a("operator", "string", "at most 80 printable characters"))),
    Command("shutdown", True, "`{}`, then the engine commands the safe state and exits"),
)}


# ------------------------------------------------------------------------ telemetry
class LatenessMs(TypedDict):
    """Cycle lateness [ms] over the last window (None before the first)."""

    p50: float | None
    p99: float | None
    max: float | None


class DeviceState(TypedDict):
    ok: bool
    error: str | None


class CommissioningTelemetry(TypedDict):
    state: str
    simulated: bool
    allows_runs: bool
    in_progress: str | None  # the run id of a commissioning running now


class LabTelemetry(TypedDict):
    """The lab replication's headline (app.lab.shipper.STATES; ``backlog`` records
    queued, ``rejected`` set aside, ``last_sync_at`` ISO UTC of the last success,
    ``last_sync_age_s`` wall seconds since it while the lab fails (else None),
    ``last_error`` why it fails (a text with its code; None while it works))."""

    state: str
    backlog: int
    rejected: int
    last_sync_at: str | None
    last_sync_age_s: float | None
    last_error: str | None


class CoreTelemetry(TypedDict):
    """Always present (app.engine.core.Engine.telemetry)."""

    t_s: float
    cycle: int
    rig: str
    mode: Mode
    safe: bool
    run_id: str | None
    alarms_active: int
    lateness_ms: LatenessMs
    overruns: int
    comms_ok: bool
    devices: dict[str, DeviceState]
    time_scale: float | str
    clock_held: bool
    commissioning: CommissioningTelemetry
    procedure: dict[str, Any] | None
    lab: LabTelemetry | None


class HallRegisters(TypedDict):
    """The PLC's raw shaft registers of the last read (None before the first)."""

    plc_clock_ms: int | None
    shaft_count_raw: int | None
    shaft_period_raw: int | None
    shaft_edge_raw: int | None


class GranularTelemetry(HallRegisters):
    """The granular rig's keys (app.engine.rigs.GranularRig.telemetry); ``catch_g`` is
    added on the simulated bench."""

    target_rate_kg_ha: float
    target_rate_kg_h: float
    speed_source: SpeedSource
    speed_1_kmh: float
    speed_2_kmh: float
    speed_kmh: float
    target_flow_g_min: float
    target_speed_rpm: float
    target_voltage_v: float
    shaft_speed_rpm: float
    flow_g_min: float
    voltage_v: float
    error_rpm: float | None
    pid: dict[str, float]
    target_limited: bool
    shaft_pulses: int
    plc_watchdog: bool
    predicted_speed_rpm: float | None
    bias_rpm: float | None
    model_lag_s: float | None
    model_gain_error_pct: float | None
    segment: int | None
    control_mode: int
    true_shaft_speed_rpm: float | None
    true_flow_g_min: float | None


class LiquidTelemetry(TypedDict):
    """The liquid rig's keys (app.engine.rig_liquid.LiquidRig.telemetry)."""

    target_flow_m3_h: float
    flow_m3_h: float
    frequency_hz: float
    error_m3_h: float
    vfd_output_hz: float | None
    comms_loss_stop: str | None
    true_flow_m3_h: float | None


#: Keys only the simulated granular bench adds.
SIM_GRANULAR_KEYS = ("catch_g",)

#: Events: name -> the keys of its ``data`` (``...``: more, named in the text).
EVENTS: dict[str, str] = {
    "alarm": "`{id, code, message, time_s, acknowledged, severity: \"stop\"|\"warning\"}`",
    "alarm_acknowledged": "`{id, by?}` (`by` \"run ended\" for warnings cleared at the end)",
    "mode_changed": "`{mode, run_id}`",
    "run_ended": "`{run_id, status, ..., ended_by?}` (`ended_by` when the engine ended it: "
                 "\"duration reached\", \"client N disconnected (--stop-on-disconnect)\")",
    "procedure": "`{run_id, state, step, progress, message, ...}`",
    "params_changed": "`{changed}`",
    "calibration_activated": "`{version, kind}`",
    "plant_model_activated": "`{version, rig}` (an identified plant model made live)",
    "comms_restored": "`{time_s}`",
    "commissioning_changed": "the `commissioning` dict of `status`",
    "control_changed": "`{controller, previous, forced, reason}` (server)",
    "events_dropped": "`{count, total}` (server, before the next events after a stall)",
}
