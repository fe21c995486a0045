"""``fertibench init``, ``probe`` and ``sim-plc``: set up and check a bench."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path

from rich.console import Console

from app import config as config_mod
from app.commands._args import DURATION_MAX_S, number, whole
from control.text import Msg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("init", help="write a commented bench config template",
                       description="Write a commented TOML config that loads to the "
                                   "embedded default; edit it for your rig.")
    p.add_argument("path", nargs="?", default="bench.toml", help="file to write (bench.toml)")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.set_defaults(func=run_init)

    p = sub.add_parser("probe", help="read every device of the configured rig once",
                       description="Connect each device of the configured rig, read it once "
                                   "and report name, kind, transport, ok, reading, latency.")
    p.add_argument("--config", help="bench config TOML (default: embedded simulated bench)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run_probe)

    p = sub.add_parser("sim-plc", help="run the simulated FX3U standalone (Modbus TCP)",
                       description="Serve the simulated granular bench's FX3U on "
                                   "127.0.0.1:PORT until interrupted.")
    p.add_argument("--port", type=whole(1, 65535), default=5020,
                   help="TCP port on 127.0.0.1 (5020)")
    p.add_argument("--config", help="bench config TOML ([simulator] and [machine] are used)")
    p.add_argument("--hands", action="store_true",
                   help="read the technician's hands from stdin, one per line: 'turn "
                        "wheel_1|wheel_2|shaft [REVOLUTIONS] [SECONDS]' (commissioning "
                        "practice: the rollers and the shaft turned by hand)")
    p.add_argument("--duration-s", type=number(0.0, DURATION_MAX_S, "s", lo_open=True),
                   default=None, help=argparse.SUPPRESS)
    p.set_defaults(func=run_sim_plc)


def run_init(args: argparse.Namespace) -> int:
    from app.template import template

    path = Path(args.path)
    if path.exists() and not args.force:
        raise ValueError(Msg("path {path} exists; use --force to overwrite", path=path))
    path.write_text(template(), encoding="utf-8")
    print(f"wrote {path}")
    return 0


def run_probe(args: argparse.Namespace) -> int:
    from app.engine.device_setup import open_devices

    cfg = config_mod.load(args.config)
    with open_devices(cfg, time.monotonic) as devices:
        results = [r.as_dict() for r in devices.probe()]
    ok = all(r["ok"] for r in results)
    if args.json:
        print(json.dumps({"rig": cfg.bench.rig, "simulated": cfg.bench.simulated, "ok": ok,
                          "devices": results}, indent=2))
    else:
        # One block per device, a reading per line: a table of them cut every name and
        # error at 80 columns; these lines wrap whole instead.
        console = Console(highlight=False)
        console.print(f"probe: {cfg.bench.rig} rig"
                      f"{' (simulated)' if cfg.bench.simulated else ''} - {cfg.source}",
                      markup=False)
        for r in results:
            verdict = "OK" if r["ok"] else "FAIL"
            console.print(f"{r['name']}: {r['kind']} over {r['transport']}: {verdict} in "
                          f"{r['latency_ms']:.1f} ms", markup=False)
            for key, value in (r["reading"] or {}).items():
                console.print(f"    {key} = {value}", markup=False)
            if r["error"]:
                console.print(f"    error: {r['error']}", markup=False)
    return 0 if ok else 1


def _hands(sim) -> None:
    """``--hands``: 'turn SENSOR [REVOLUTIONS] [SECONDS]' lines from stdin; each gets
    one reply line, ``ok`` or ``error: ...`` naming the bad word."""
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        try:
            if words[0] != "turn" or not 2 <= len(words) <= 4:
                raise ValueError(Msg("expected 'turn SENSOR [REVOLUTIONS] [SECONDS]', got "
                                     "{line!r}",
                                     line=line.strip()))
            revolutions = float(words[2]) if len(words) > 2 else 1.0
            seconds = float(words[3]) if len(words) > 3 else 2.0
            sim.hand_turn(words[1], revolutions, seconds)
            print("ok", flush=True)
        except ValueError as exc:
            print(f"error: {exc}", flush=True)


def run_sim_plc(args: argparse.Namespace) -> int:
    from app.engine.device_setup import make_simulator

    if not 1 <= args.port <= 65535:
        raise ValueError(Msg("--port must be within [1, 65535], got {port}", port=args.port))
    cfg = config_mod.load(args.config)
    if cfg.bench.rig != "granular":
        raise ValueError(Msg("sim-plc serves the granular rig's FX3U; bench.rig is 'liquid'"))
    sim = make_simulator(cfg, time.monotonic, plc_port=args.port)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    with sim:
        sim.start_ticking()
        print(f"simulated FX3U on 127.0.0.1:{sim.plc_port} (Modbus TCP, station 1); "
              "Ctrl-C to stop", flush=True)
        if args.hands:
            threading.Thread(target=_hands, args=(sim,), name="sim-hands",
                             daemon=True).start()
        try:
            done.wait(args.duration_s)
        except KeyboardInterrupt:
            pass
    return 0
