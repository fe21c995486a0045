"""Tuned schedules are versioned like calibrations: saved, shown as a diff, live only
after confirmation.

A schedule version is a store record of kind ``schedule`` (the calibrations table:
version, created_at, coefficients = the ``{key, segments}`` mapping, data = how it was
tuned, active flag). ``fertibench tune --method robust --save`` stores one (inactive);
activating it (``--activate`` / ``fertibench schedule activate N`` / the parameters page)
makes it the one the predictive controller runs -- at once in a running engine (the
``schedule_activate`` command), otherwise at the next start. Every run records the
schedule version and gains it ran with (run meta ``controller``).
"""

from __future__ import annotations

from typing import Any

from app.engine.store import Store
from control.hall_control import HALL_DEFAULT
from control.schedule import GainSchedule
from control.text import Msg

SCHEDULE_KIND = "schedule"
_FIELDS = ("kp", "ki_per_s", "kd_s", "correction")


def save_schedule(store: Store, schedule: GainSchedule, data: dict[str, Any], *,
                  note: str = "", activate: bool = False) -> int:
    """Store ``schedule`` as a new version (active only with ``activate``)."""
    if not schedule.predictive:
        raise ValueError(Msg("schedule: every segment needs a correction gain (a schedule from "
                             "'fertibench tune --method robust')"))
    return store.save_calibration(SCHEDULE_KIND, schedule.to_dict(), data, note=note,
                                  activate=activate)


def active_schedule(store: Store) -> tuple[int | None, GainSchedule]:
    """(version, schedule) that the predictive controller runs: the active stored version,
    else the built-in HALL_DEFAULT (version None)."""
    active = store.active_calibration(SCHEDULE_KIND)
    if active is None:
        return None, HALL_DEFAULT
    return active.version, GainSchedule.from_dict(active.coefficients)


def schedule_version(store: Store, version: int) -> GainSchedule:
    """The stored schedule ``version``; ValueError naming it when it is not a schedule."""
    record = store.calibration(version)
    if record.kind != SCHEDULE_KIND:
        raise ValueError(Msg("version: {version} is a {kind} calibration, not a schedule",
                             version=version, kind=record.kind))
    return GainSchedule.from_dict(record.coefficients)


def schedule_diff(old: GainSchedule, new: GainSchedule) -> list[dict[str, Any]]:
    """One row per segment (matched by range) and field that differs: what changes."""
    rows = []
    olds = {(s.low, s.high): s for s in old.segments}
    for seg in new.segments:
        before = olds.get((seg.low, seg.high))
        for field in _FIELDS:
            value = seg.correction if field == "correction" else getattr(seg.gains, field)
            prev = None if before is None else (
                before.correction if field == "correction" else getattr(before.gains, field))
            if prev != value:
                rows.append({"segment": f"{seg.low:g}-{seg.high:g} V", "field": field,
                             "old": prev, "new": value})
    return rows


def describe_versions(store: Store) -> list[dict[str, Any]]:
    """Every stored schedule version, newest first (for ``schedule list``)."""
    return [{"version": c.version, "created_at": c.created_at, "active": bool(c.active),
             "note": c.note, "data": c.data} for c in store.calibrations(SCHEDULE_KIND)]
