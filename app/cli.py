"""Command-line entry point: ``fertibench [COMMAND] ...``.

Without a command it opens the HMI (Textual) on the bench's engine, starting the engine
on the embedded simulated bench when none runs; when not on a terminal it prints the
headless demo instead (the four segment targets under the default controller).
Subcommands live in :mod:`app.commands` and are discovered at start-up.

Exit codes: 0 success, 1 a run that failed its own check, 2 bad arguments or input
(one line on stderr, never a traceback).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence
from typing import NoReturn

from app import __version__, commands
from app.engine.ipc_protocol import IpcError


class ArgumentError(Exception):
    """Bad command-line input found after parsing (exit code 2)."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage block), exit code 2; the
    subcommands' parsers are of this class too (``add_subparsers`` uses it)."""

    def error(self, message: str) -> NoReturn:
        # "argument --x: must be ..." (app.commands._args) -> "--x must be ...", the
        # commands' own wording
        flag, sep, rest = message.removeprefix("argument ").partition(": ")
        if message.startswith("argument ") and sep and rest.startswith("must "):
            message = f"{flag} {rest}"
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    from app.commands._args import time_scale

    parser = _Parser(
        prog="fertibench",
        description="Bench-test precision fertilization controllers (granular and liquid rigs).",
    )
    parser.add_argument("--version", action="version", version=f"fertibench {__version__}")
    parser.add_argument("--config", dest="tui_config", metavar="FILE",
                        help="bench config for the HMI (default: embedded simulated bench)")
    parser.add_argument("--time-scale", dest="tui_time_scale", metavar="X", type=time_scale,
                        help="simulated bench only: clock X times real time (0.1-10) or "
                             "'max' when the HMI starts the engine")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):  # helper modules, no subcommand of their own
            continue
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(sub)
    return parser


def _default(args: argparse.Namespace) -> int:
    """Plain ``fertibench``: the HMI on a terminal; the headless demo table otherwise."""
    if sys.stdin.isatty() and sys.stdout.isatty():
        from app.tui import run_tui

        return run_tui(args.tui_config, args.tui_time_scale)
    from app.commands.demo import run_demo

    print("fertibench: not a terminal, showing the headless demo (run it in a terminal "
          "for the HMI)", file=sys.stderr)
    return run_demo(args)


def main(argv: Sequence[str] | None = None) -> int:
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help / --version (0) or a bad argument (2, one line)
        return exc.code if isinstance(exc.code, int) else 2
    func = getattr(args, "func", None)
    if func is None:
        func = _default
    try:
        return int(func(args) or 0)
    except (ArgumentError, ValueError, IpcError, RuntimeError, OSError) as exc:
        # Bad input, an engine that refused or is unreachable: one line, exit code 2.
        print(f"fertibench {args.command or ''}: error: {exc}".replace("  ", " "),
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
