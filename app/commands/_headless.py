"""A procedure run headless through the engine, the same for every command that runs
one (``procedure``, ``commission``, ``sequence``, ``compare-bench``): start or attach to
the bench's engine, take control, start the procedure, follow its events and answer its
input requests (:class:`Responder`: typed weights, ``--yes``, ``--override-reason``,
``--activate``), and stop an engine the command started.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from rich.console import Console

from app.i18n import field
from control.text import Msg, from_field

#: A file weight above this multiple of the expected catch mass is refused
#: (unless --allow-implausible): 3000 g for a 240 g catch is a slip, not a measurement.
PLAUSIBLE_FACTOR = 5.0


def engine_text(data: dict[str, Any], key: str) -> str:
    """The engine's text field ``key`` as a message: its code kept as a :class:`Msg`, so a
    message built around it renders in the reader's language."""
    value = from_field(data, key)
    return value if isinstance(value, Msg) else field(data, key)


class Responder:
    """Answers the procedure's input requests for a headless run."""

    def __init__(self, args: argparse.Namespace, weights: list[dict[str, Any]] | None) -> None:
        self.args = args
        self.weights = weights
        self.answered: set[tuple] = set()
        self.problem: str | None = None
        #: The problem is bad input (exit code 2), not an operator step left undone.
        self.refused = False

    def _weight_for(self, req: dict) -> dict[str, Any] | None:
        assert self.weights is not None
        for w in self.weights:
            if w["point_key"] == req["point_key"] and w["repetition"] in (None,
                                                                          req["repetition"]):
                self.weights.remove(w)
                return w
        for w in self.weights:
            if w["point_key"] is None:
                self.weights.remove(w)
                return w
        return None

    def _implausible(self, w: dict[str, Any], req: dict) -> str | None:
        """Why the file weight ``w`` cannot be this catch's (module docstring), or None."""
        expected = req.get("expected_g")
        if self.args.allow_implausible or not expected or not expected > 0:
            return None
        top = PLAUSIBLE_FACTOR * expected
        if w["weighed_g"] <= top:
            return None
        return Msg("--weights line {line}: point {point} repetition {repetition}: weighed_g "
                   "{weighed_g:g} g is outside [0, {top:.6g}] g ({factor:g} x the expected "
                   "{expected:.6g} g); correct the file or give --allow-implausible",
                   line=w["line"], point=req["point_key"], repetition=req["repetition"],
                   weighed_g=w["weighed_g"], top=top, factor=PLAUSIBLE_FACTOR,
                   expected=expected)

    def answer(self, req: dict) -> tuple[str, dict] | None:
        """The input to send for request ``req``, or None (nothing to do / wait)."""
        tag = (tuple(req["accepts"]), req["point_key"], req["repetition"], req["prompt"])
        if tag in self.answered:
            return None
        accepts, a = req["accepts"], self.args
        guard = {k: req[k] for k in ("point_key", "repetition") if req.get(k) is not None}
        reply: tuple[str, dict] | None = None
        if "weight" in accepts and self.weights is not None:
            w = self._weight_for(req)
            if w is None:
                self.problem = Msg("--weights has no weight for {point}",
                                   point=req["point_key"])
                return None
            self.problem = self._implausible(w, req)
            if self.problem is not None:
                self.refused = True
                return None
            reply = ("weight", {"value": w["weighed_g"], "unit": "g", **guard})
        elif "override" in accepts and req["required"]:
            if not a.override_reason:
                self.problem = Msg("{prompt} (re-run with --override-reason TEXT)",
                                   prompt=engine_text(req, "prompt"))
                return None
            reply = ("override", {"reason": a.override_reason, **guard})
        elif "activate" in accepts:
            reply = ("activate", {"activate": bool(a.activate)})
        elif "reading" in accepts and req["required"]:
            # An instrument reading (a voltmeter): only the simulated bench proposes one.
            value = (req.get("proposed") or {}).get("value")
            if value is None or not a.yes:
                prompt = engine_text(req, "prompt")
                self.problem = (Msg("{prompt} (a reading to type: run it on a terminal "
                                    "without --json, or on the F5 page)", prompt=prompt)
                                if value is None else
                                Msg("operator step: {prompt} (re-run with --yes)",
                                    prompt=prompt))
                return None
            reply = ("reading", {"value": value, **guard})
        elif "confirm" in accepts and req["required"]:
            if not a.yes:
                self.problem = Msg("operator step: {prompt} (re-run with --yes)",
                                   prompt=engine_text(req, "prompt"))
                return None
            reply = ("confirm", guard)
        elif "weight" in accepts and req["required"]:
            self.problem = Msg("{prompt} (no scale reading: give --weights FILE)",
                               prompt=engine_text(req, "prompt"))
            return None
        if reply is not None:
            self.answered.add(tag)
        return reply


def run_headless(cfg: Any, config_path: str | None, time_scale: Any,
                 start: Callable[[dict[str, Any]], dict[str, Any]], responder: Responder,
                 *, quiet: bool, line: Callable[[dict[str, Any]], str | None] | None = None,
                 timeout_s: float = 30.0) -> str:
    """A procedure run headless through the engine, the same for every command: start
    the bench's engine (on the simulated bench at ``--time-scale max`` unless given) or
    attach to the running one, take control, start the procedure with the
    ``procedure_start`` arguments ``start(status)`` gives (the engine's status: its
    rig, the offered operator and material), follow it answering its inputs with
    ``responder``, and stop an engine this started. Returns the run id."""
    from app.engine.ipc import IpcClient
    from app.engine.launcher import ensure_engine, stop_engine

    scale = time_scale or ("max" if cfg.bench.simulated else None)
    sock, started = ensure_engine(cfg, config_path, scale)
    try:
        with IpcClient(sock, timeout_s=timeout_s) as client:
            arguments = start(client.call("status"))
            client.call("take_control")
            client.subscribe()
            run_id = str(client.call("procedure_start", **arguments)["run_id"])
            follow(client, run_id, responder, quiet=quiet, line=line or event_line)
    finally:
        if started:  # an engine this command started (e.g. at max speed) ends with it
            stop_engine(cfg.bench.name)
    return run_id


def event_line(d: dict[str, Any]) -> str | None:
    """A progress line of a ``procedure`` event (None: nothing to print)."""
    if d["kind"] in ("state", "point", "warning"):
        return f"[{d['progress'] * 100:5.1f} %] {field(d, 'step')}: {field(d, 'message')}"
    return None


def follow(client: Any, run_id: str, responder: Responder, *, quiet: bool,
            line: Any = event_line) -> str:
    """Events and telemetry until the run ends; answers input requests. ``line`` makes
    the progress line of a ``procedure`` event (None: none)."""
    console = Console(stderr=True, highlight=False)
    while True:
        msg = client.poll(2.0)
        if msg is None:
            continue
        if msg.type == "event" and msg.event == "run_ended" and msg.data.get("run_id") == run_id:
            return msg.data.get("status", "completed")
        if msg.type == "event" and msg.event == "procedure" and not quiet:
            text = line(msg.data)
            if text is not None:
                console.print(text, markup=False)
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
                    responder.problem = Msg("{prompt} (re-run with --yes)",
                                            prompt=engine_text(result, "confirm_required"))
                    client.call("procedure_abort", run_id=run_id)
                else:
                    client.call("procedure_input", run_id=run_id, kind=kind,
                                data={**data, "confirm": True})
        elif responder.problem:
            client.call("procedure_abort", run_id=run_id)


