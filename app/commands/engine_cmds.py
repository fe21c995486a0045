"""``fertibench engine``, ``status``, ``stop-engine`` and ``run``: the engine process and
its headless clients."""

from __future__ import annotations

import argparse
import json
from typing import Any

from rich.console import Console
from rich.table import Table

from app import config as config_mod
from app.commands._args import DURATION_MAX_S, number, time_scale
from app.commands.lab import print_lab_line, stored_lab_status
from app.engine.ipc_schema import arg_bound
from app.i18n import _, field
from control.text import Msg

#: Ranges of ``run``'s targets (the engine checks what the calibration can reach).
#: The flags take the engine's declared ranges (app.engine.ipc_schema), so the command
#: line refuses what set_mode would, with the same range.
_RATE_KG_H = arg_bound("set_mode", "rate_kg_h")
_VOLTAGE_V = arg_bound("set_mode", "voltage_v")  # the D/A's; the calibration may be lower
_RATE_KG_HA = arg_bound("set_mode", "rate_kg_ha")
_SPEED_KMH = arg_bound("set_mode", "speed_kmh")


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="bench config TOML (default: embedded simulated bench)")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("engine", help="run the control-loop engine in the foreground",
                       description="Run the engine: fixed-rate control loop, safety, records, "
                                   "and the socket the TUI and CLI attach to.")
    _common(p)
    p.add_argument("--time-scale", default=None, type=time_scale,
                   help="simulated bench only: run the clock X times real time (0.1-10), "
                        "or 'max'")
    p.set_defaults(func=run_engine)

    p = sub.add_parser("status", help="is an engine running, and in which state")
    _common(p)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run_status)

    p = sub.add_parser("stop-engine", help="stop the engine (safe state first)")
    _common(p)
    p.set_defaults(func=run_stop_engine)

    p = sub.add_parser("run", help="run a mode for a while on the configured bench",
                       description="Start or attach to the engine, run manual or auto mode "
                                   "for DURATION seconds of bench time, stop, print a summary. "
                                   "An engine this command started is stopped at the end.")
    _common(p)
    p.add_argument("--mode", choices=("manual", "auto"), required=True)
    p.add_argument("--rate-kg-h", type=number(_RATE_KG_H.lo, _RATE_KG_H.hi, _RATE_KG_H.unit),
                   help="manual: total rate [kg/h]")
    p.add_argument("--voltage-v", type=number(_VOLTAGE_V.lo, _VOLTAGE_V.hi, _VOLTAGE_V.unit),
                   help="manual: constant control voltage [V]")
    p.add_argument("--rate-kg-ha", type=number(_RATE_KG_HA.lo, _RATE_KG_HA.hi, _RATE_KG_HA.unit),
                   help="auto: target rate [kg/ha]")
    p.add_argument("--speed-kmh", type=number(_SPEED_KMH.lo, _SPEED_KMH.hi, _SPEED_KMH.unit),
                   help="auto: fixed ground speed fed to the controller [km/h] "
                        "(default: the wheel sensors)")
    p.add_argument("--duration-s", type=number(0.0, DURATION_MAX_S, "s", lo_open=True),
                   required=True, help="bench time to run [s], at most 7 days; the engine "
                   "ends the run at this time even if this command dies")
    p.add_argument("--stop-on-disconnect", action="store_true",
                   help="stop the run within 1 s if this command dies or loses the engine "
                        "(default: the run goes on to its duration, like a TUI run)")
    p.add_argument("--time-scale", default=None, type=time_scale,
                   help="when this command starts the engine (simulated bench): X (0.1-10) "
                        "or 'max'")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run_run)


def run_engine(args: argparse.Namespace) -> int:
    from app.engine.logs import configure_file_logging
    from app.engine.service import EngineService

    cfg = config_mod.load(args.config)
    configure_file_logging("engine.log", console=True)
    return EngineService(cfg, time_scale=args.time_scale).run_foreground()


def run_status(args: argparse.Namespace) -> int:
    from app.engine.ipc import EngineUnavailable, IpcClient
    from app.engine.paths import read_running, socket_path

    cfg = config_mod.load(args.config)
    running = read_running(cfg.bench.name)
    out: dict[str, Any]  # the engine's ``status`` reply (JSON), or its stand-in
    if running is None:
        out = {"running": False, "pid": None, "socket": str(socket_path(cfg.bench.name)),
               "mode": None, "rig": cfg.bench.rig, "alarms": []}
    else:
        try:
            with IpcClient(running.socket, timeout_s=5.0) as client:
                out = client.call("status")
        except EngineUnavailable as exc:
            out = {"running": False, "pid": running.pid, "socket": running.socket,
                   "mode": None, "rig": cfg.bench.rig, "alarms": [], "error": str(exc)}
    if not out["running"]:  # the lab's state as the store recorded it
        out["lab"] = stored_lab_status(cfg)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    if not out["running"]:
        print(_("no engine running for bench {bench!r} (socket {socket})").format(
            bench=cfg.bench.name, socket=out["socket"]))
        print_lab_line(out["lab"])
        return 0
    open_alarms = [a for a in out["alarms"] if not a["acknowledged"]]
    line = (_("engine pid {pid} on {socket}: {rig} rig (simulated), mode {mode}, run {run}, "
              "{alarms} open alarm(s)") if out["simulated"] else
            _("engine pid {pid} on {socket}: {rig} rig, mode {mode}, run {run}, {alarms} open "
              "alarm(s)"))
    print(line.format(pid=out["pid"], socket=out["socket"], rig=_(str(out["rig"])),
                      mode=_(str(out["mode"])), run=out["run_id"] or "-",
                      alarms=len(open_alarms)))
    scale = out.get("time_scale", 1.0)
    if scale != 1.0:
        pace = (_("as fast as it can compute") if scale == "max"
                else _("{scale:g} x real time").format(scale=scale))
        clock = (_("  bench clock: {pace} (paused: a procedure waits for the operator); not "
                   "real time") if out.get("clock_held") else
                 _("  bench clock: {pace}; not real time"))
        print(clock.format(pace=pace))
    if out.get("scheduling"):
        print(_("  loop scheduling: {scheduling}").format(scheduling=field(out, "scheduling")))
    comm = out.get("commissioning")
    if comm:
        gate = "" if comm["allows_runs"] else _(" -- runs are refused (fertibench commission)")
        sim = _(" (simulated bench: never gated)") if comm["simulated"] else ""
        print(_("  commissioning: {state} for devices hash {devices_hash}").format(
            state=_(str(comm["state"])), devices_hash=comm["devices_hash"]) + sim + gate)
    if out.get("program_refusal"):
        print(_("  PLC refused: {refusal}").format(refusal=field(out, "program_refusal")))
    print_lab_line(out.get("lab"))
    for a in open_alarms:
        print(f"  [{a['code']}] {field(a, 'message')}")  # the engine's text, in our language
    return 0


def run_stop_engine(args: argparse.Namespace) -> int:
    from app.engine.launcher import stop_engine

    cfg = config_mod.load(args.config)
    if stop_engine(cfg.bench.name):
        print(_("engine stopped (outputs safe)"))
    else:
        print(_("no engine running for bench {bench!r}").format(bench=cfg.bench.name))
    return 0


def _mode_args(args: argparse.Namespace) -> dict:
    if args.duration_s is None or not args.duration_s > 0:
        raise ValueError(Msg("--duration-s must be > 0 s, got {duration_s}",
                             duration_s=args.duration_s))
    if args.mode == "manual":
        given = [a for a in ("rate_kg_h", "voltage_v") if getattr(args, a) is not None]
        if len(given) != 1:
            raise ValueError(Msg("--mode manual needs exactly one of --rate-kg-h or --voltage-v"))
        return {"mode": "manual", given[0]: getattr(args, given[0])}
    if args.rate_kg_h is not None or args.voltage_v is not None:
        raise ValueError(Msg("--mode auto takes --rate-kg-ha and optionally --speed-kmh"))
    out: dict = {"mode": "auto"}
    if args.rate_kg_ha is not None:
        out["rate_kg_ha"] = args.rate_kg_ha
    if args.speed_kmh is not None:
        out.update(speed_source="fixed", speed_kmh=args.speed_kmh)
    return out


def run_run(args: argparse.Namespace) -> int:
    from app.engine.launcher import ensure_engine, stop_engine

    cfg = config_mod.load(args.config)
    mode_args = _mode_args(args)
    sock, started = ensure_engine(cfg, args.config, args.time_scale)
    try:
        summary = _run_mode(sock, mode_args, args.duration_s, args.stop_on_disconnect)
    finally:
        if started:  # an engine this command started ends with it; an attached one stays
            stop_engine(cfg.bench.name)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        _print_summary(summary)
    return 0 if summary.get("status") == "completed" else 1


def _run_mode(sock, mode_args: dict, duration_s: float, stop_on_disconnect: bool = False
              ) -> dict:
    """Start the run with an engine-side duration (and lease), follow it until the
    engine ends it; Ctrl-C stops it."""
    from app.engine.ipc import IpcClient

    with IpcClient(sock, timeout_s=15.0) as client:
        client.call("take_control")
        client.subscribe(telemetry=True, events=False)
        run_id = client.call("set_mode", **mode_args, duration_s=duration_s,
                             stop_on_disconnect=stop_on_disconnect)["run_id"]
        try:
            while True:
                msg = client.poll(0.5)
                if msg is not None and msg.type == "telemetry" \
                        and msg.data.get("run_id") == run_id:
                    continue
                # No news, or a snapshot without our run (maybe one from before it
                # started): ask.
                if client.call("status").get("run_id") != run_id:
                    break  # the engine ended the run (its duration, or a fault)
        finally:
            status = client.call("status")
            if status.get("run_id") == run_id:
                client.call("set_mode", mode="stop")
        return client.call("run_summary", run_id=run_id)


def _print_summary(s: dict) -> None:
    table = Table(title=f"run {s['run_id']} ({s['status']})")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for key, value in s.items():
        if key in ("run_id", "status"):
            continue
        if isinstance(value, float):
            value = f"{value:.3f}"
        table.add_row(key, str(value))
    Console().print(table)
