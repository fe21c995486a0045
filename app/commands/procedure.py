"""``fertibench procedure NAME``: run a bench procedure headless through the engine.

On the simulated bench the engine this command starts runs as fast as possible
(``--time-scale max`` unless given), and the simulated scale supplies the weights. On
a real bench the weights come from the configured scale (``--scale``) or a CSV of typed
weights (``--weights FILE``: columns ``point_key,repetition,weighed_g`` or just
``weighed_g`` in catch order). Operator steps a headless run cannot do (place a
container, set a gate by hand) need ``--yes``; a fit that fails its checks is saved only
with ``--override-reason``; a new calibration becomes live only with ``--activate``.
An engine this command had to start is stopped again at the end; one it attached to
keeps running.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from app import config as config_mod

NAMES = ("calibrate-speed", "calibrate-discharge", "flowmeter-accuracy", "constant-speed")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("procedure", help="run a bench procedure headless",
                       description=__doc__.split("\n\n")[1])
    p.add_argument("name", choices=NAMES)
    p.add_argument("--config", help="bench config TOML (default: embedded simulated bench)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--weights", help="CSV of typed weights (point_key,repetition,weighed_g)")
    src.add_argument("--scale", action="store_true", help="weigh on the configured scale "
                     "(the default when one is configured)")
    p.add_argument("--repetitions", type=int, help="repetitions per point (constant-speed, "
                   "flowmeter-accuracy)")
    p.add_argument("--options", help="JSON object of further procedure options")
    p.add_argument("--resume", metavar="RUN_ID", help="continue an aborted run")
    p.add_argument("--time-scale", default=None, help="when this command starts the engine "
                   "on the simulated bench (default there: max)")
    p.add_argument("--yes", action="store_true", help="confirm operator prompts")
    p.add_argument("--override-reason", help="save a calibration that fails its checks")
    p.add_argument("--activate", action="store_true", help="make a new calibration live")
    p.add_argument("--json", action="store_true", help="print run_id and the summary as JSON")
    p.set_defaults(func=run_procedure)


def read_weights(path: str) -> list[dict[str, Any]]:
    """Typed weights from a CSV; errors name the row and the column."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"--weights: cannot read {path}: {exc.strerror}") from None
    rows = list(csv.DictReader(line for line in text.splitlines() if line.strip()))
    if not rows or "weighed_g" not in rows[0]:
        raise ValueError(f"--weights: {path} needs a header with a weighed_g column")
    out = []
    for i, row in enumerate(rows, start=2):
        try:
            mass = float(row["weighed_g"])
        except (TypeError, ValueError):
            raise ValueError(f"--weights: row {i}: weighed_g must be a number, "
                             f"got {row['weighed_g']!r}") from None
        if not mass > 0:
            raise ValueError(f"--weights: row {i}: weighed_g must be > 0 g, got {mass:g}")
        key = row.get("point_key") or None
        rep = int(row["repetition"]) if row.get("repetition") else None
        out.append({"point_key": key, "repetition": rep, "weighed_g": mass})
    return out


class Responder:
    """Answers the procedure's input requests for a headless run."""

    def __init__(self, args: argparse.Namespace, weights: list[dict[str, Any]] | None) -> None:
        self.args = args
        self.weights = weights
        self.answered: set[tuple] = set()
        self.problem: str | None = None

    def _weight_for(self, req: dict) -> float | None:
        assert self.weights is not None
        for w in self.weights:
            if w["point_key"] == req["point_key"] and w["repetition"] in (None,
                                                                          req["repetition"]):
                self.weights.remove(w)
                return w["weighed_g"]
        for w in self.weights:
            if w["point_key"] is None:
                self.weights.remove(w)
                return w["weighed_g"]
        return None

    def answer(self, req: dict) -> tuple[str, dict] | None:
        """The input to send for request ``req``, or None (nothing to do / wait)."""
        tag = (tuple(req["accepts"]), req["point_key"], req["repetition"], req["prompt"])
        if tag in self.answered:
            return None
        accepts, a = req["accepts"], self.args
        guard = {k: req[k] for k in ("point_key", "repetition") if req.get(k) is not None}
        reply: tuple[str, dict] | None = None
        if "weight" in accepts and self.weights is not None:
            mass = self._weight_for(req)
            if mass is None:
                self.problem = f"--weights has no weight for {req['point_key']}"
                return None
            reply = ("weight", {"value": mass, "unit": "g", **guard})
        elif "override" in accepts and req["required"]:
            if not a.override_reason:
                self.problem = f"{req['prompt']} (re-run with --override-reason TEXT)"
                return None
            reply = ("override", {"reason": a.override_reason, **guard})
        elif "activate" in accepts:
            reply = ("activate", {"activate": bool(a.activate)})
        elif "confirm" in accepts and req["required"]:
            if not a.yes:
                self.problem = f"operator step: {req['prompt']} (re-run with --yes)"
                return None
            reply = ("confirm", guard)
        elif "weight" in accepts and req["required"]:
            self.problem = f"{req['prompt']} (no scale reading: give --weights FILE)"
            return None
        if reply is not None:
            self.answered.add(tag)
        return reply


def run_procedure(args: argparse.Namespace) -> int:
    from app.engine.ipc import IpcClient
    from app.engine.launcher import ensure_engine, stop_engine
    from app.engine.store import Store
    from app.reports import default_store_path

    cfg = config_mod.load(args.config)
    options: dict[str, Any] = json.loads(args.options) if args.options else {}
    if not isinstance(options, dict):
        raise ValueError("--options must be a JSON object")
    if args.repetitions is not None:
        options["repetitions"] = args.repetitions
    weights = read_weights(args.weights) if args.weights else None
    if weights is not None:
        options["use_scale"] = False  # the file's weights, not the scale's
    scale = args.time_scale or ("max" if cfg.bench.simulated else None)
    sock, started = ensure_engine(cfg, args.config, scale)
    responder = Responder(args, weights)
    try:
        with IpcClient(sock, timeout_s=30.0) as client:
            client.call("take_control")
            client.subscribe()
            start = {"resume_run_id": args.resume} if args.resume else \
                {"procedure": args.name, "options": options}
            run_id = client.call("procedure_start", **start)["run_id"]
            _follow(client, run_id, responder, quiet=args.json)
    finally:
        if started:  # an engine this command started (e.g. at max speed) ends with it
            stop_engine(cfg.bench.name)
    store = Store(default_store_path())
    try:
        result = store.result(run_id)
        run = store.run(run_id)
    finally:
        store.close()
    summary = result.summary if result is not None else {}
    out = {"run_id": run_id, "status": run.status, **summary}
    if responder.problem:
        out["problem"] = responder.problem
    if args.json:
        print(json.dumps(out, indent=2, default=str))
    else:
        _print(out)
    return 0 if run.status == "completed" and summary.get("passed", True) else 1


def _follow(client: Any, run_id: str, responder: Responder, *, quiet: bool) -> str:
    """Events and telemetry until the run ends; answers input requests."""
    console = Console(stderr=True)
    while True:
        msg = client.poll(2.0)
        if msg is None:
            continue
        if msg.type == "event" and msg.event == "run_ended" and msg.data.get("run_id") == run_id:
            return msg.data.get("status", "completed")
        if msg.type == "event" and msg.event == "procedure" and not quiet:
            d = msg.data
            if d["kind"] in ("state", "point", "warning"):
                console.print(f"[{d['progress'] * 100:5.1f} %] {d['step']}: {d['message']}")
        if msg.type != "telemetry":
            continue
        proc = msg.data.get("procedure")
        if not proc or not proc.get("awaiting"):
            continue
        reply = responder.answer(proc["awaiting"])
        if reply is not None:
            kind, data = reply
            result = client.call("procedure_input", run_id=run_id, kind=kind, data=data)
            if result.get("confirm_required"):
                if not responder.args.yes:
                    responder.problem = f"{result['confirm_required']} (re-run with --yes)"
                    client.call("procedure_abort", run_id=run_id)
                else:
                    client.call("procedure_input", run_id=run_id, kind=kind,
                                data={**data, "confirm": True})
        elif responder.problem:
            client.call("procedure_abort", run_id=run_id)


def _print(out: dict) -> None:
    table = Table(title=f"{out['run_id']} ({out['status']})")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for key, value in out.items():
        if key in ("run_id", "status") or isinstance(value, list | dict):
            continue
        table.add_row(key, f"{value:.4g}" if isinstance(value, float) else str(value))
    Console().print(table)
    points = out.get("points")
    if points:
        pt = Table(title="points")
        for col in points[0]:
            pt.add_column(col, justify="right")
        for p in points:
            pt.add_row(*(f"{v:.4g}" if isinstance(v, float) else str(v) for v in p.values()))
        Console().print(pt)
