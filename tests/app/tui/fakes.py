"""A fake engine link that replays frozen telemetry, and a text dump of the screen.

``FakeLink`` speaks the protocol's shapes (docs/engine-protocol.md) without an engine:
``start`` posts a connect and a fixed series of telemetry frames (60 s of a manual run at
100 kg/h, generated from a fixed seed), and ``call`` answers from canned handlers that
follow the protocol (``check_target`` uses the paper calibration, so 200 kg/h at a
10 mm gate is refused exactly as the engine refuses it). Calls are recorded.
"""

from __future__ import annotations

import dataclasses
import io
import math
import random
from typing import Any

from rich.console import Console

from app.config import Config, controller_kind
from app.engine import _json
from app.engine.ipc import EngineError, EngineUnavailable
from app.engine.ipc_schema import COMMANDS
from app.tui.link import EngineConnectionRestored, EngineEvent, TelemetryUpdated
from control.calibration import PAPER_CALIBRATION, OutOfRange
from control.hall_control import HALL_DEFAULT
from control.schedule import PAPER_TABLE2
from control.text import Msg, text_of

SEED = 7
FRAMES = 121  # 60 s at 0.5 s
CLIENT_ID = 3


def frozen_telemetry(seed: int = SEED, frames: int = FRAMES) -> list[dict[str, Any]]:
    """Telemetry of a manual 100 kg/h run: the flow rises to the target over ~3 s."""
    rng = random.Random(seed)
    target_flow = 100.0 * 1000.0 / 60.0 / 2.0  # g/min per motor
    cal = PAPER_CALIBRATION
    target_rpm = cal.speed_for_flow_rpm(target_flow, 10.0)
    target_v = cal.voltage_for_speed_v(target_rpm)
    out = []
    for i in range(frames):
        t_s = 100.0 + 0.5 * i
        frac = 1.0 - math.exp(-0.5 * i / 1.0)
        rpm = target_rpm * frac + rng.gauss(0.0, 0.15)
        flow = cal.flow_for_speed_g_min(max(rpm, 0.0), 10.0)
        out.append({
            "t_s": t_s, "cycle": 1000 + 5 * i, "rig": "granular", "mode": "manual",
            "safe": False, "run_id": 12, "alarms_active": 1,
            "lateness_ms": {"p50": 0.4, "p99": 1.8, "max": 3.1}, "overruns": 0,
            "devices": {"plc": {"ok": True, "error": None},
                        "scale": {"ok": True, "error": None}},
            "comms_ok": True, "target_rate_kg_ha": 300.0, "target_rate_kg_h": 100.0,
            "speed_source": "sensors", "speed_1_kmh": 4.02, "speed_2_kmh": 3.97,
            "speed_kmh": 4.02, "target_flow_g_min": target_flow,
            "target_speed_rpm": target_rpm, "target_voltage_v": target_v,
            "shaft_speed_rpm": rpm, "flow_g_min": flow,
            "voltage_v": min(5.0, target_v + 1.5 * (1.0 - frac)),
            "error_rpm": target_rpm - rpm, "pid": {"p": 0.1, "i": 0.2, "d": 0.0, "ff": 3.1},
            "target_limited": False, "catch_g": 0.0,
        })
    return out


def engine_params(cfg: Config | None = None) -> dict[str, Any]:
    """``get_params`` of an engine on ``cfg`` (default config: the built-in predictive
    schedule)."""
    cfg = cfg or Config()
    kind = controller_kind(cfg)
    return {"machine": dataclasses.asdict(cfg.machine),
            "controller": dataclasses.asdict(cfg.controller),
            "alarms": dataclasses.asdict(cfg.alarms),
            "calibration": dataclasses.asdict(cfg.calibration),
            "schedule": (HALL_DEFAULT if kind == "predictive" else PAPER_TABLE2).to_dict(),
            "controller_running": {"kind": kind, "side": cfg.controller.side}}


#: An alarm as the engine raises it (app/engine/safety.py): its text with its code.
ALARM = {"id": 5, "code": "OFF_RATE",
         "message": Msg("flow {flow_g_min:.0f} g/min is {error_pct:.0f} % off the target "
                        "{target_g_min:.0f} g/min", flow_g_min=633.0, error_pct=12.0,
                        target_g_min=719.0),
         "time_s": 97.5, "acknowledged": False, "severity": "warning"}


def wire(data: Any) -> Any:
    """``data`` as a client receives it from the engine: through the protocol's JSON, so
    every message with a code arrives as its text plus ``<key>_msg``."""
    return _json.loads(_json.dumps_lenient(data))


class FakeLink:
    """Duck-typed ``app.tui.link.Link`` (see module doc)."""

    def __init__(self, frames: list[dict[str, Any]] | None = None, *,
                 params: dict[str, Any] | None = None, controller: int | None = None,
                 mode: str = "manual") -> None:
        self.socket_path = "fake.sock"
        self.latest_seq = 0
        self.frames = frozen_telemetry() if frames is None else frames
        for frame in self.frames:
            frame["mode"] = mode
        self.params = params or engine_params()
        self.controller = controller
        self.mode = mode
        self.calls: list[tuple[str, dict[str, Any]]] = []
        self.alarms = [dict(ALARM)]
        self.app: Any = None
        self._connected = False

    # -- Link ----------------------------------------------------------------------------

    def start(self, app: Any) -> None:
        self.app = app
        self._connected = True
        app.post_message(EngineConnectionRestored(self.socket_path, True))
        for frame in self.frames:
            self.push(frame)

    def stop(self) -> None:
        self._connected = False

    @property
    def connected(self) -> bool:
        return self._connected

    async def call(self, cmd: str, /, **args: Any) -> dict[str, Any]:
        # What the TUI sends must be what the engine declares (app.engine.ipc_schema):
        # every TUI test checks its commands and arguments against the protocol.
        assert cmd in COMMANDS, f"the TUI sent {cmd!r}, which the engine does not know"
        extra = set(args) - COMMANDS[cmd].allowed(args)
        assert not extra, f"the TUI sent {cmd} with undeclared argument(s) {sorted(extra)}"
        self.calls.append((cmd, args))
        if not self._connected:
            raise EngineUnavailable("not connected to the engine (reconnecting)")
        handler = getattr(self, f"_{cmd}", None)
        if handler is None:
            return {}
        return wire(handler(**args))  # type: ignore[no-any-return]

    # -- test helpers --------------------------------------------------------------------

    def push(self, frame: dict[str, Any]) -> None:
        """Post one telemetry frame to the app."""
        self.latest_seq += 1
        self.app.post_message(TelemetryUpdated(wire(dict(frame)), self.latest_seq))

    def event(self, name: str, data: dict[str, Any]) -> None:
        self.app.post_message(EngineEvent(name, wire(data)))

    def sent(self, cmd: str) -> list[dict[str, Any]]:
        """Arguments of every call of ``cmd`` so far."""
        return [a for c, a in self.calls if c == cmd]

    # -- canned commands -----------------------------------------------------------------

    def _status(self) -> dict[str, Any]:
        return {"running": True, "pid": 1, "socket": self.socket_path, "bench": "default",
                "rig": "granular", "simulated": True, "mode": self.mode, "run_id": 12,
                "alarms": self.alarms, "time_scale": 1.0, "config_source": "<embedded>",
                "config_hash": "0123456789ab", "calibration_version": "paper",
                "devices": self.frames[-1]["devices"] if self.frames else {}}

    def _get_params(self) -> dict[str, Any]:
        return self.params

    def _session(self) -> dict[str, Any]:
        return {"client_id": CLIENT_ID, "control": self.controller == CLIENT_ID,
                "controller": self.controller, "telemetry": True, "events": True}

    def _take_control(self, force: bool = False) -> dict[str, Any]:
        if self.controller not in (None, CLIENT_ID) and not force:
            raise EngineError(f"control is held by client {self.controller}")
        previous, self.controller = self.controller, CLIENT_ID
        return {"control": True, "client_id": CLIENT_ID, "previous": previous}

    def _check_target(self, kind: str, value: float, speed_kmh: float | None = None
                      ) -> dict[str, Any]:
        machine = self.params["machine"]
        motors, gate = machine["motors"], machine["gate_mm"]
        cal = PAPER_CALIBRATION
        try:
            if kind == "voltage_v":
                speed = cal.speed_for_voltage_rpm(value)
                reach = cal.check_reachable_speed(speed, what=f"{value:g} V")
                flow = cal.flow_for_speed_g_min(speed, gate)
            else:
                flow = value * 1000.0 / 60.0 / motors
                reach = cal.check_reachable_flow(flow, gate, motors=motors)
        except (OutOfRange, ValueError) as exc:
            return {"reachable": False, "reason": text_of(exc), "target_speed_rpm": None,
                    "target_voltage_v": None, "target_flow_g_min": None}
        return {"reachable": True, "reason": None, "target_speed_rpm": reach.speed_rpm,
                "target_voltage_v": reach.voltage_v, "target_flow_g_min": flow}

    def _set_mode(self, mode: str, **args: Any) -> dict[str, Any]:
        if self.controller != CLIENT_ID:
            raise EngineError("set_mode needs control: send take_control first")
        self.mode = mode
        return {"mode": mode, "run_id": None if mode == "stop" else 13}

    #: What ``schedule_versions`` answers (tests set it).
    schedule_listing: dict[str, Any] = {"live": None, "kind": "predictive", "versions": []}

    def _schedule_versions(self) -> dict[str, Any]:
        return self.schedule_listing

    def _schedule_activate(self, version: int) -> dict[str, Any]:
        for v in self.schedule_listing["versions"]:
            v["active"] = v["version"] == version
        self.schedule_listing["live"] = version
        return {"controller_running": {"kind": "predictive", "schedule_version": version}}

    def _set_params(self, **sections: Any) -> dict[str, Any]:
        changed = {}
        for section, values in sections.items():
            if section == "schedule":
                changed["schedule"] = ["table", "table"]
                self.params["schedule"] = values
                continue
            for key, new in values.items():
                old = self.params[section].get(key)
                self.params[section][key] = new
                changed[f"{section}.{key}"] = [old, new]
        return {"changed": changed}

    def _ack_alarm(self, id: Any = None, all: bool = False) -> dict[str, Any]:
        acked = [a["id"] for a in self.alarms if all or a["id"] == id]
        for alarm in self.alarms:
            if alarm["id"] in acked:
                alarm["acknowledged"] = True
        return {"acknowledged": acked}

    def _bump_rate(self, steps: int) -> dict[str, Any]:
        return {"target": 300.0 * (1 + 0.1 * steps)}


def screen_text(app: Any) -> str:
    """The visible screen as plain text (what the SVG snapshot shows, without styles)."""
    width, height = app.size
    console = Console(width=width, height=height, file=io.StringIO(), force_terminal=True,
                      color_system=None, record=True, legacy_windows=False)
    console.print(app.screen._compositor.render_update(
        full=True, screen_stack=app._background_screens))
    return console.export_text(styles=False)


def flat_text(app: Any) -> str:
    """:func:`screen_text` with runs of whitespace collapsed (wrapped lines join up)."""
    return " ".join(screen_text(app).split())
