"""``fertibench commission``: the guided I/O check of a bench, through the engine.

Runs the ``commission`` procedure step by step with the technician (link and program
version, the heartbeat watchdog's trip time, each roller and the shaft turned by hand,
the DA on a voltmeter, the motor's start and stop voltages, the scale's zero, check
weight and tare); each step is stored as it passes or fails, and the verdict is
recorded for the bench's device configuration. On a terminal it asks for each
confirmation and reading; ``--yes`` confirms every step and, on the simulated bench,
takes the simulated voltmeter's reading (the simulated hands turn the rollers and put
the check weight on). On a real bench manual, auto and the procedures refuse to start
until commissioning has passed for the current device configuration, unless
overridden with ``--override REASON`` (recorded). ``--status`` shows the state.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from rich.console import Console
from rich.table import Table

from app import config as config_mod
from app.commands._args import plain_help, time_scale
from app.commands._headless import Responder, follow
from app.commands.procedure import _person, parse_options
from app.i18n import field, render
from control.text import Msg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("commission", help="commission the bench's devices (guided I/O check)",
                       description=plain_help(__doc__.split("\n\n", 1)[1]))
    p.add_argument("--config", help="bench config TOML (default: embedded simulated bench)")
    p.add_argument("--options", help="JSON object of commissioning options (tolerances, "
                   "da_points_v, test_mass_g, ...)")
    p.add_argument("--operator", type=_person("--operator"), help="who commissions "
                   "(recorded; default: the last one recorded)")
    p.add_argument("--yes", action="store_true", help="confirm every step (on the simulated "
                   "bench also take the simulated voltmeter's readings)")
    p.add_argument("--resume", metavar="RUN_ID", help="continue an interrupted commissioning")
    p.add_argument("--time-scale", default=None, type=time_scale,
                   help="when this command starts the engine on the simulated bench: X "
                        "(0.1-10) or 'max' (default there: max)")
    what = p.add_mutually_exclusive_group()
    what.add_argument("--override", metavar="REASON", type=_person("--override"),
                      help="let this device configuration run without a passed "
                           "commissioning; the reason is recorded")
    what.add_argument("--status", action="store_true", help="show the commissioning state")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run_commission, override_reason=None, activate=False,
                   allow_implausible=False)


class AskingResponder(Responder):
    """On a terminal: asks the technician for each confirmation and reading."""

    def answer(self, req: dict) -> tuple[str, dict] | None:
        tag = (tuple(req["accepts"]), req["point_key"], req["repetition"], req["prompt"])
        if tag in self.answered or not req["required"]:
            return None
        self.answered.add(tag)
        guard = {k: req[k] for k in ("point_key", "repetition") if req.get(k) is not None}
        print(f"\n{field(req, 'prompt')}", flush=True)
        while True:
            if "reading" in req["accepts"]:
                text = input("  reading [V]: ").strip()
                try:
                    return "reading", {"value": float(text), **guard}
                except ValueError:
                    print("  " + render(Msg("not a number: {text!r} (use a decimal point)",
                                            text=text)))
                    continue
            if "repeat" in req["accepts"]:
                text = input("  [r] repeat the step, [Enter] record it as failed: ")
                return ("repeat" if text.strip().lower() in ("r", "repeat") else "confirm",
                        guard)
            input("  [Enter] when done: ")
            return "confirm", guard


def run_commission(args: argparse.Namespace) -> int:
    from app.engine.ipc import IpcClient
    from app.engine.launcher import ensure_engine, stop_engine

    cfg = config_mod.load(args.config)
    if args.status:
        return _status(cfg, args)
    options = parse_options(args.options)
    from app.engine.procedures import options_for

    options_for("commission", options)  # refused here, before an engine starts
    scale = args.time_scale or ("max" if cfg.bench.simulated else None)
    sock, started = ensure_engine(cfg, args.config, scale)
    interactive = not args.yes and not args.json and sys.stdin.isatty()
    responder = AskingResponder(args, None) if interactive else Responder(args, None)
    try:
        with IpcClient(sock, timeout_s=30.0) as client:
            if args.override:
                client.call("take_control")
                state = client.call("commission_override", reason=args.override,
                                    operator=args.operator or "")["commissioning"]
                _print_state(state, args.json)
                return 0
            client.call("take_control")
            client.subscribe()
            if args.resume:
                start: dict[str, Any] = {"resume_run_id": args.resume}
            else:
                offered = client.call("status")
                start = {"procedure": "commission", "options": options,
                         "operator": args.operator if args.operator is not None
                         else offered.get("operator_default", "")}
            run_id = client.call("procedure_start", **start)["run_id"]
            follow(client, run_id, responder, quiet=args.json, line=_step_line)
            summary = client.call("status").get("last_procedure") or {}
    finally:
        if started:
            stop_engine(cfg.bench.name)
    out = {"run_id": run_id, "status": summary.get("status"),
           **(summary.get("summary") or {"passed": False, "steps": []})}
    if responder.problem:
        out["problem"] = responder.problem
    if args.json:
        print(json.dumps(out, indent=2, default=str))
    else:
        _print_steps(out)
    return 0 if out["status"] == "completed" and out.get("passed") else 1


def _step_line(d: dict[str, Any]) -> str | None:
    """One line per stored step (and the start and the end)."""
    body = d.get("data") or {}
    if d["kind"] == "point" and isinstance(body.get("data"), dict):
        step = body["data"]
        verdict = "ok    " if step.get("passed") else "FAILED"
        detail = step.get("summary") if step.get("passed") else step.get("message")
        return f"{verdict} {step.get('title')}: {detail}"
    if d["kind"] == "state" or d["kind"] == "warning":
        return f"{d['kind']}: {d['message']}"
    return None


def _status(cfg: config_mod.Config, args: argparse.Namespace) -> int:
    from app.engine import commissioning
    from app.engine.ipc import EngineUnavailable, IpcClient
    from app.engine.paths import read_running
    from app.engine.store import Store
    from app.reports import default_store_path

    running = read_running(cfg.bench.name)
    if running is not None:
        try:
            with IpcClient(running.socket, timeout_s=5.0) as client:
                _print_state(client.call("status")["commissioning"], args.json)
                return 0
        except EngineUnavailable:
            pass
    with Store(default_store_path()) as store:
        _print_state(commissioning.current(store, cfg).to_dict(), args.json)
    return 0


def _print_state(state: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(state, indent=2))
        return
    sim = " (simulated bench: never gated)" if state["simulated"] else ""
    words = {"none": "not commissioned", "passed": "passed", "failed": "failed",
             "overridden": "overridden"}
    line = (f"commissioning: {words.get(state['state'], state['state'])}{sim}; "
            f"device configuration {state['devices_hash']}")
    if state.get("in_progress"):
        line += f"; in progress now (run {state['in_progress']})"
    if state.get("at"):
        line += f", {state['at']}"
    if state.get("run_id"):
        line += f", run {state['run_id']}"
    if state.get("reason"):
        line += f", reason: {state['reason']}"
    print(line)
    if not state["allows_runs"]:
        print("  runs are refused until commissioning passes (fertibench commission)")


def _print_steps(out: dict[str, Any]) -> None:
    console = Console(highlight=False)
    console.print(f"commissioning {'PASSED' if out.get('passed') else 'NOT PASSED'}: run "
                  f"{out['run_id']} ({out['status']})", markup=False)
    table = Table()
    for col in ("step", "passed", "result"):
        table.add_column(col)
    for s in out.get("steps", []):
        table.add_row(s["title"], "yes" if s["passed"] else "NO",
                      s.get("summary") if s["passed"] else s["message"])
    console.print(table)
    if out.get("watchdog_trip_ms") is not None:
        console.print(f"watchdog trip {out['watchdog_trip_ms']} ms on the PLC clock "
                      f"(configured {out['configured_watchdog_ms']} ms)", markup=False)
    if out.get("problem"):
        console.print(render(Msg("stopped: {problem}", problem=out["problem"])), markup=False)
