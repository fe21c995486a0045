"""``fertibench attach``: open the TUI on the engine already running for a bench.

The engine keeps all state, so the reattached TUI shows the same mode, run, alarms and
parameters as before it was closed. Without a running engine: exit code 2 and one line
saying how to start one.
"""

from __future__ import annotations

import argparse

from app import config as config_mod
from app.commands._args import plain_help
from control.text import Msg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("attach", help="reopen the TUI on the running engine of a bench",
                       description=plain_help(__doc__.split("\n\n")[1]))
    p.add_argument("--config", help="bench config TOML (names the bench; default: embedded)")
    p.add_argument("--bench", help="bench name (default: the config's bench.name)")
    p.set_defaults(func=run_attach)


def engine_socket(bench: str) -> str:
    """Socket of the running engine of ``bench``; ``ValueError`` if none runs."""
    from app.engine.paths import read_running

    info = read_running(bench)
    if info is None:
        raise ValueError(Msg("no engine is running for bench {bench!r}; start one with "
                             "`fertibench` (opens the TUI) or `fertibench engine`",
                             bench=bench))
    return info.socket


def run_attach(args: argparse.Namespace) -> int:
    bench = args.bench or config_mod.load(args.config).bench.name
    socket = engine_socket(bench)
    from app.tui.run import configure_logging, run_app

    configure_logging()
    return run_app(socket)
