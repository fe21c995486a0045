"""What the TUI knows about the engine: a plain mirror, no Textual, no I/O.

All state lives in the engine; ``BenchState`` only keeps the latest telemetry, the last
``status`` / ``get_params`` replies, the alarm list (engine alarms plus the UI's own
command errors), who holds control and a 60 s trend history for the plots. The app
feeds it messages from the link and the screens render from it. Texts the engine sent
with their code (an alarm's ``message_msg``) are kept as :class:`control.text.Msg` and
rendered where they are drawn, in the language the HMI has then.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from app.i18n import _
from control.text import Msg, from_field

TREND_WINDOW_S = 60.0
"""Length of the trend plots, in engine-clock seconds."""

#: Telemetry keys of the trend plots per rig: (target flow, actual flow, drive output).
TREND_KEYS = {
    "granular": ("target_flow_g_min", "flow_g_min", "voltage_v"),
    "liquid": ("target_flow_m3_h", "flow_m3_h", "frequency_hz"),
}


@dataclass
class Alarm:
    """One alarm-list row. ``source`` is ``engine`` (acknowledged through the engine) or
    ``ui`` (a refused command or lost connection, acknowledged locally); ``time_s`` is
    the engine clock [s] (``None`` for UI entries that happened while disconnected);
    ``message`` is a :class:`Msg` when it came with its code (``app.i18n.render`` it)."""

    id: Any
    code: str
    message: str
    severity: str = "warning"
    time_s: float | None = None
    acknowledged: bool = False
    source: str = "engine"

    @property
    def key(self) -> str:
        """Unique key across sources (row key in the alarm table)."""
        return f"{self.source}:{self.id}"


def fmt(value: Any, spec: str = ".1f", unit: str = "") -> str:
    """``value`` formatted with ``spec`` and ``unit``; ``—`` when missing or not finite."""
    if value is None or isinstance(value, bool) or not isinstance(value, int | float):
        return "—"
    if not math.isfinite(value):
        return "—"
    text = format(value, spec)
    return f"{text} {unit}" if unit else text


def subtable(data: Mapping[str, Any], key: str) -> dict[str, Any]:
    """``data[key]`` when it is a table (a dict of the engine's JSON), else ``{}``."""
    value = data.get(key)
    return value if isinstance(value, dict) else {}


@dataclass
class BenchState:
    """Mirror of the engine as seen through the link (see module doc)."""

    telemetry: dict[str, Any] = field(default_factory=dict)
    status: dict[str, Any] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    connected: bool = False
    connection_note: str = field(default_factory=lambda: Msg("connecting"))
    client_id: int | None = None
    controller: int | None = None
    alarms: dict[str, Alarm] = field(default_factory=dict)
    history: deque[tuple[float, float, float, float]] = field(
        default_factory=lambda: deque(maxlen=4000))
    #: Commands the UI or the engine refused (a typo, an unreachable target): what the
    #: operator tried, not a condition of the bench, so not alarms. Newest last.
    refusals: deque[str] = field(default_factory=lambda: deque(maxlen=50))
    _ui_alarm_seq: int = 0

    # -- derived -------------------------------------------------------------------------

    def get(self, key: str, default: Any = None) -> Any:
        """Telemetry first, then the status reply."""
        if key in self.telemetry:
            return self.telemetry[key]
        return self.status.get(key, default)

    @property
    def rig(self) -> str:
        return str(self.get("rig") or "granular")

    @property
    def mode(self) -> str | None:
        """Engine mode (``stop|manual|auto|procedure``) or ``None`` before first contact."""
        mode = self.get("mode")
        return str(mode) if mode else None

    @property
    def running(self) -> bool:
        """True when the engine is out of the safe stop state."""
        return self.mode not in (None, "stop")

    @property
    def have_control(self) -> bool:
        return self.client_id is not None and self.controller == self.client_id

    @property
    def control_text(self) -> str:
        """Who holds control, for the status bar: ``you``, ``free`` or ``client N`` (in
        the current language)."""
        if self.have_control:
            return _("you")
        if self.controller is None:
            return _("free")
        return _("client {client_id}").format(client_id=self.controller)

    @property
    def alarms_active(self) -> int:
        """Unacknowledged alarms: the engine's (its own count when known) plus the UI's
        own (a lost engine link, a drawing failure) -- every open row of the list."""
        count = self.telemetry.get("alarms_active")
        if not isinstance(count, int):
            count = sum(1 for a in self.alarms.values()
                        if a.source == "engine" and not a.acknowledged)
        return count + sum(1 for a in self.alarms.values()
                           if a.source == "ui" and not a.acknowledged)

    def alarm_counts(self) -> tuple[int, int]:
        """``(open, acknowledged)`` rows of the alarm list."""
        rows = list(self.alarms.values())
        acknowledged = sum(1 for a in rows if a.acknowledged)
        return len(rows) - acknowledged, acknowledged

    def devices(self) -> dict[str, dict[str, Any]]:
        """``{name: {ok, error}}`` of every device, from telemetry or status."""
        devices = self.get("devices") or {}
        return devices if isinstance(devices, dict) else {}

    @property
    def lab(self) -> dict[str, Any] | None:
        """The lab replication's headline ``{state, backlog, rejected, last_sync_at}`` of
        telemetry (the ``status`` reply's fuller table before the first snapshot;
        ``state``: app.lab.shipper.STATES), or ``None`` when the bench has no lab."""
        lab = self.get("lab")
        if not isinstance(lab, dict) or lab.get("configured") is False or "state" not in lab:
            return None
        return lab

    def param(self, section: str, key: str, default: Any = None) -> Any:
        """One value of the last ``get_params`` reply."""
        sect = self.params.get(section)
        return sect.get(key, default) if isinstance(sect, dict) else default

    def sorted_alarms(self) -> list[Alarm]:
        """Unacknowledged first, then newest first."""
        rows = list(self.alarms.values())
        rows.reverse()
        return sorted(rows, key=lambda a: a.acknowledged)

    # -- updates -------------------------------------------------------------------------

    def update_telemetry(self, data: dict[str, Any]) -> None:
        """Store a telemetry snapshot and extend the trend history."""
        self.telemetry = data
        keys = TREND_KEYS.get(str(data.get("rig") or self.rig))
        t_s = data.get("t_s")
        if keys is None or not isinstance(t_s, int | float):
            return
        target, actual, drive = (data.get(k) for k in keys)
        if not (isinstance(target, int | float) and isinstance(actual, int | float)
                and isinstance(drive, int | float)):
            return
        if self.history and t_s < self.history[-1][0]:
            self.history.clear()  # engine restarted: its clock began again
        self.history.append((float(t_s), float(target), float(actual), float(drive)))
        while self.history and self.history[0][0] < t_s - TREND_WINDOW_S:
            self.history.popleft()

    def apply_status(self, status: dict[str, Any]) -> None:
        """Store a ``status`` reply and replace the engine alarms with its list."""
        self.status = status
        engine_alarms = status.get("alarms")
        if isinstance(engine_alarms, list):
            for key in [k for k, a in self.alarms.items() if a.source == "engine"]:
                del self.alarms[key]
            for raw in engine_alarms:
                if isinstance(raw, dict):
                    self._put_engine_alarm(raw)

    def apply_session(self, session: dict[str, Any]) -> None:
        """Store a ``session`` reply: our client id and the controller."""
        self.client_id = session.get("client_id")
        self.controller = session.get("controller")

    def apply_event(self, name: str, data: dict[str, Any]) -> None:
        """Update the mirror from one engine event."""
        if name == "alarm":
            self._put_engine_alarm(data)
        elif name == "alarm_acknowledged":
            alarm = self.alarms.get(f"engine:{data.get('id')}")
            if alarm is not None:
                alarm.acknowledged = True
        elif name == "mode_changed":
            for key in ("mode", "run_id"):
                if key in data:
                    self.telemetry[key] = data[key]
                    self.status[key] = data[key]
        elif name == "control_changed":
            self.controller = data.get("controller")

    def _put_engine_alarm(self, raw: dict[str, Any]) -> Alarm:
        alarm = Alarm(id=raw.get("id"), code=str(raw.get("code", "?")),
                      message=_message_of(raw),
                      severity=str(raw.get("severity", "warning")),
                      time_s=raw.get("time_s"), acknowledged=bool(raw.get("acknowledged")))
        self.alarms.pop(alarm.key, None)
        self.alarms[alarm.key] = alarm
        return alarm

    def add_refusal(self, message: str) -> None:
        """Record a refused command (see ``refusals``)."""
        self.refusals.append(message)

    def add_ui_alarm(self, code: str, message: str, severity: str = "warning") -> Alarm:
        """Record a UI-side problem (refused command, lost link) in the alarm list."""
        self._ui_alarm_seq += 1
        t_s = self.telemetry.get("t_s")
        alarm = Alarm(id=self._ui_alarm_seq, code=code, message=message, severity=severity,
                      time_s=t_s if isinstance(t_s, int | float) else None, source="ui")
        self.alarms[alarm.key] = alarm
        return alarm

    def trend(self) -> tuple[list[float], list[float], list[float], list[float]]:
        """History as columns: times [s], target flow, actual flow, drive output."""
        if not self.history:
            return [], [], [], []
        t, target, actual, drive = zip(*self.history, strict=True)
        return list(t), list(target), list(actual), list(drive)


def _message_of(raw: Mapping[str, Any]) -> str:
    """An alarm's message: its code (``message_msg``) as a :class:`Msg` when it came with
    one (rendered in the client's language where shown), else the text as sent."""
    value = from_field(raw, "message")
    return value if isinstance(value, Msg) else str(value or "")
