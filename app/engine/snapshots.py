"""What the engine records and publishes each cycle: the cycle log's row, the rows of
periods an overrun skipped, the telemetry snapshot and the devices' states.

Functions of the :class:`app.engine.core.Engine` they describe (it calls them from its
loop); kept apart so the engine module holds the loop, the modes and the trips.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

from app.engine.ipc_schema import CoreTelemetry, DeviceState, LabTelemetry
from app.engine.procedures import join_log_records
from app.engine.rigs import GranularRig

if TYPE_CHECKING:
    from app.engine.core import Engine


def record_skipped(engine: Engine, timing: Any) -> None:
    """Every period has a row: the grid slots an overrun skipped get one each, at
    their scheduled time, flagged (no cycle ran in them). The late cycle itself
    runs in the slot after them (its start is past their deadlines)."""
    period = engine.cfg.controller.sample_time_s
    for i in range(timing.skipped):
        engine.runbook.record({
            "t_s": timing.deadline_s + i * period, "cycle": timing.index,
            "mode": engine.mode, "lateness_ms": None, "overrun": True, "comms_ok": False,
            "faults": faults_text(engine),
            "rejected": "no cycle in this period: the previous one overran"},
            measured=False)


def faults_text(engine: Engine) -> str:
    """The row's ``faults``: codes of the unacknowledged alarms."""
    return ";".join(sorted({x.code for x in engine.alarms.unacknowledged}))


def cycle_row(engine: Engine, timing: Any, ok: bool, rejected: str | None = None
              ) -> dict[str, Any]:
    row = {"t_s": timing.start_s, "cycle": timing.index, "mode": engine.mode,
           "lateness_ms": timing.lateness_s * 1e3, "overrun": timing.overrun,
           "comms_ok": ok, "faults": faults_text(engine), "rejected": rejected or ""}
    t: dict[str, Any] = dict(engine.rig.telemetry())
    for col in engine.runbook.columns:
        if col.name in t:
            row[col.name] = t[col.name]
    pid = t.get("pid") or {}
    for k in ("p", "i", "d", "ff"):
        row[f"pid_{k}"] = pid.get(k)
    row["procedure_record"] = join_log_records(engine.procedure_context.take_log_records())
    return row


def telemetry(engine: Engine) -> dict[str, Any]:
    """One snapshot: the keys of ipc_schema.CoreTelemetry and the rig's."""
    core: CoreTelemetry = {
        "t_s": engine.now_s, "cycle": engine.cycle_index, "rig": engine.rig.rig,
        "mode": engine.mode, "safe": not engine.driving, "run_id": engine.runbook.run_id,
        "alarms_active": len(engine.alarms.unacknowledged), "lateness_ms": engine.lateness_ms,
        "overruns": engine.scheduler.overruns, "comms_ok": engine.comms_ok,
        "devices": engine.device_states(), "time_scale": engine.time_scale,
        "clock_held": engine.held_for_operator(),
        "commissioning": {"state": engine.commissioning.state,
                          "simulated": engine.commissioning.simulated,
                          "allows_runs": engine.commissioning.allows_runs,
                          "in_progress": engine.commissioning_run()},
        "procedure": engine.procedure_context.describe(),
        "lab": lab_telemetry(engine),
    }
    data: dict[str, Any] = {**core, **engine.rig.telemetry()}
    if engine.devices.sim is not None and isinstance(engine.rig, GranularRig):
        data["catch_g"] = engine.devices.sim.catch_g
    return data


def lab_telemetry(engine: Engine) -> LabTelemetry | None:
    """The replication's headline for the status bar (None without a lab)."""
    if engine.lab_status is None:
        return None
    s = engine.lab_status()
    failing = s["state"] not in ("synced", "shipping")
    return {"state": s["state"], "backlog": s["backlog"], "rejected": s["rejected"],
            "last_sync_at": s["last_sync_at"],
            "last_sync_age_s": _age_s(s["last_sync_at"]) if failing else None,
            "last_error": s["last_error"] if failing else None}


def _age_s(iso: str | None) -> float | None:
    """Wall seconds since ``iso`` (ISO UTC), None without one: the status bar shows how
    long the lab has gone without a sync while it fails (the engine's clock, so every
    client shows the same)."""
    if not iso:
        return None
    try:
        return max(0.0, (datetime.now(UTC) - datetime.fromisoformat(iso)).total_seconds())
    except ValueError:
        return None


def device_states(engine: Engine) -> dict[str, DeviceState]:
    names = [d.name for d in (engine.devices.plc, engine.devices.scale, engine.devices.flowmeter,
                              engine.devices.vfd) if d is not None]
    out: dict[str, DeviceState] = {}
    for name in names:
        bad = bool(not engine.comms_ok and engine.last_error and
                   engine.last_error.startswith(name))
        out[name] = {"ok": not bad, "error": engine.last_error if bad else None}
    return out
