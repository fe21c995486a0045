"""Alarms: time, code, message, severity, acknowledged flag; every one recorded.

An alarm is raised once per episode: while an alarm of the same code is open, or was
acknowledged while its condition went on (the condition asked within ``EPISODE_GAP_S``),
the same condition does not raise it again (the list would flood at 10 Hz, and an
acknowledged warning would come straight back).
``severity="stop"`` alarms latch the safe state: the engine refuses to drive again
until every such alarm is acknowledged (comms lost, stall, the PLC's watchdog, a run of
implausible reads). Every such *trip* is its own alarm row, even while an earlier one
of the same code waits for acknowledgement. ``"warning"`` alarms only
inform (wheel sensors disagree, off-rate, target limited, scale unstable); those raised
in a run close by themselves when the run ends (:meth:`AlarmManager.close_run`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from app.engine.store import Store
from control.text import Msg, message_of
from devices.errors import DeviceError

log = logging.getLogger(__name__)

CODES = {
    "COMMS_LOST": "stop",
    "STALL": "stop",
    "DEVICE_ERROR": "warning",
    "WHEEL_DISAGREE": "warning",
    "OFF_RATE": "warning",
    "TARGET_LIMITED": "warning",
    "SCALE_UNSTABLE": "warning",
    "SENSOR_FAULT": "warning",
}


def message_for(value: object) -> Msg:
    """A text with its code (for an alarm, a device's state) from an exception or a
    text: a device error is its device and its detail (a :class:`Msg` when the driver
    gave one, else the driver's own text, shown as it is); anything else its
    :class:`Msg` or, without one, its text as it is. The English is ``str(value)``."""
    if isinstance(value, DeviceError):
        return Msg("{device}: {detail}", device=value.device, detail=value.detail)
    return message_of(value) or Msg("{text}", text=str(value))


#: A condition that asks for its alarm again within this many seconds [engine time] of
#: its last ask is the same episode: acknowledging it quiets it until the condition has
#: been gone that long (the checks ask every cycle while their condition holds).
EPISODE_GAP_S = 5.0


@dataclass
class AlarmRecord:
    """``message`` is a :class:`Msg`: events, telemetry and the store carry its code, so
    every client renders it in its own language (``app.i18n.field(data, "message")``)."""

    id: int
    code: str
    message: Msg
    time_s: float
    severity: str
    acknowledged: bool = False
    run_id: str | None = None  # the run it was raised in (the session's id outside runs)

    def as_dict(self) -> dict[str, Any]:
        """The fields; ``message`` stays the :class:`Msg` (``with_codes`` adds
        ``message_msg`` when it is sent or stored)."""
        out = asdict(self)
        out["message"] = self.message  # not a copy that may have lost its code
        return out


class AlarmManager:
    """Open alarms in memory, every alarm in the store, events to the clients."""

    def __init__(self, store: Store, run_id: Callable[[], str],
                 publish: Callable[[str, dict[str, Any]], None]) -> None:
        self.store = store
        self._run_id = run_id
        self._publish = publish
        self.alarms: list[AlarmRecord] = []
        self._seen: dict[str, float] = {}  # code -> last time its condition asked [s]

    def raise_alarm(self, code: str, message: Msg, time_s: float, *,
                    severity: str | None = None, repeat: bool = False) -> AlarmRecord | None:
        """Raise ``code`` unless an unacknowledged one is open; returns the new alarm.

        ``severity`` overrides the code's (a trip of a warning-class device is a stop);
        ``repeat``: a *trip* (the engine stopped because of it) is recorded every time,
        even while one of the same code waits for acknowledgement -- the once-per-episode
        rule is for conditions that persist cycle after cycle."""
        if not isinstance(message, Msg):  # a bug (mypy says so), not a reason to stop
            log.error("alarm %s raised with a plain text (no code, shown untranslated): %r",
                      code, message)
        if code not in CODES:
            raise ValueError(Msg("code must be one of {codes}, got {code!r}",
                                 codes=sorted(CODES), code=code))
        severity = severity or CODES[code]
        if severity not in ("stop", "warning"):
            raise ValueError(Msg("severity must be 'stop' or 'warning', got {severity!r}",
                                 severity=severity))
        if not repeat:
            seen, self._seen[code] = self._seen.get(code), time_s
            if any(a.code == code and not a.acknowledged for a in self.alarms):
                return None
            if seen is not None and time_s - seen <= EPISODE_GAP_S:
                return None  # acknowledged, but the condition never went away
        run_id = self._run_id()
        stored = self.store.add_alarm(run_id, time_s, code, message)
        alarm = AlarmRecord(stored.id, code, message, time_s, severity, run_id=run_id)
        self.alarms.append(alarm)
        del self.alarms[:-200]  # keep the recent ones in memory; all are in the store
        self._publish("alarm", alarm.as_dict())
        return alarm

    def acknowledge(self, alarm_id: int | None = None) -> list[int]:
        """Acknowledge one alarm (or all with ``None``); returns the ids acknowledged."""
        done = []
        if alarm_id is not None and not any(a.id == alarm_id for a in self.alarms):
            raise ValueError(Msg("id: no open alarm {alarm_id}", alarm_id=alarm_id))
        for a in self.alarms:
            if not a.acknowledged and (alarm_id is None or a.id == alarm_id):
                a.acknowledged = True
                self.store.ack_alarm(a.id)
                done.append(a.id)
                self._publish("alarm_acknowledged", {"id": a.id})
        return done

    def close_run(self, run_id: str) -> list[int]:
        """The run ``run_id`` ended: its open *warnings* are closed (acknowledged, the
        event saying ``by: "run ended"``) -- an off-rate or a limited target of a run
        that is over is no longer a condition of the bench, and stays in the store and
        the run's report. Stop-class alarms stay open: they latch the safe state until
        the operator acknowledges them. Returns the ids closed."""
        done = []
        for a in self.alarms:
            if a.run_id == run_id and a.severity == "warning":
                self._seen.pop(a.code, None)  # a new run: a new episode
            if a.run_id == run_id and not a.acknowledged and a.severity == "warning":
                a.acknowledged = True
                self.store.ack_alarm(a.id)
                done.append(a.id)
                self._publish("alarm_acknowledged", {"id": a.id, "by": Msg("run ended")})
        return done

    @property
    def unacknowledged(self) -> list[AlarmRecord]:
        return [a for a in self.alarms if not a.acknowledged]

    @property
    def latched(self) -> list[AlarmRecord]:
        """Unacknowledged stop-severity alarms: driving is refused while any is open."""
        return [a for a in self.alarms if not a.acknowledged and a.severity == "stop"]

    def snapshot(self) -> list[dict[str, Any]]:
        return [a.as_dict() for a in self.alarms[-50:]]
