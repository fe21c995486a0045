"""Command-line entry point: ``fertibench [COMMAND] ...``.

Without a command it opens the HMI (Textual) on the bench's engine, starting the engine
on the embedded simulated bench when none runs; when not on a terminal it prints the
headless demo instead (the four segment targets under the default controller).
Subcommands live in :mod:`app.commands` and are discovered at start-up.

Exit codes: 0 success, 1 a run that failed its own check, 2 bad arguments or input
(one line on stderr, never a traceback).

``--lang en|zh`` may stand anywhere on the line (``fertibench report RUN --lang zh``):
it is the language of the HMI, the messages, the errors and the reports, before the
configuration's ``[ui] language`` and ``LC_ALL`` / ``LC_MESSAGES`` / ``LANG``
(:func:`app.i18n.resolve_language`). ``--help`` stays English.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import re
import sys
from collections.abc import Sequence
from typing import NoReturn

from app import __version__, commands
from app.engine.ipc_protocol import IpcError
from app.i18n import N_, LanguageError, normalize, render, resolve_language, set_language
from control.text import Msg


class ArgumentError(Exception):
    """Bad command-line input found after parsing (exit code 2)."""


#: argparse's own errors (its English, Python 3.11), as messages in our catalog: the
#: pattern and the template that renders the same English from the pattern's groups.
_ARGPARSE_ERRORS: tuple[tuple[re.Pattern[str], str], ...] = tuple(
    (re.compile(pattern), template) for pattern, template in (
        (r"the following arguments are required: (?P<names>.+)",
         N_("the following arguments are required: {names}")),
        (r"unrecognized arguments: (?P<args>.*)", N_("unrecognized arguments: {args}")),
        (r"argument (?P<flag>\S+): invalid choice: (?P<value>.+?) \(choose from "
         r"(?P<choices>.*)\)", N_("argument {flag}: invalid choice: {value} (choose from {choices})")),
        (r"argument (?P<flag>\S+): expected one argument",
         N_("argument {flag}: expected one argument")),
        (r"argument (?P<flag>\S+): expected at least one argument",
         N_("argument {flag}: expected at least one argument")),
        (r"argument (?P<flag>\S+): invalid (?P<type>\S+) value: (?P<value>.+)",
         N_("argument {flag}: invalid {type} value: {value}")),
        (r"argument (?P<flag>\S+): not allowed with argument (?P<other>\S+)",
         N_("argument {flag}: not allowed with argument {other}")),
        (r"argument (?P<flag>\S+): ignored explicit argument (?P<value>.+)",
         N_("argument {flag}: ignored explicit argument {value}")),
        (r"ambiguous option: (?P<option>\S+) could match (?P<matches>.+)",
         N_("ambiguous option: {option} could match {matches}")),
    ))


def _argparse_message(message: str) -> str:
    """argparse's error ``message`` in the process's language: one of its common errors
    through :data:`_ARGPARSE_ERRORS`; ``argument --x: must be ...`` (a field's message
    with the name left out, :data:`app.commands._args.FIELD_LESS`) as ``--x must be
    ...``, the commands' own wording; anything else as it is."""
    from app.commands._args import FIELD_LESS

    flag, sep, rest = message.removeprefix("argument ").partition(": ")
    if message.startswith("argument ") and sep and (rest in FIELD_LESS
                                                    or rest.startswith("must ")):
        return f"{flag} {rest}"
    for pattern, template in _ARGPARSE_ERRORS:
        found = pattern.fullmatch(message)
        if found:
            return render(Msg(template, **found.groupdict()))
    return message


def error_line(prog: str, message: str, *, see_help: bool = True) -> str:
    """The one line of a bad input on stderr, in the process's language (no newline)."""
    if see_help:
        return render(Msg("{prog}: error: {message} (see {prog} --help)", prog=prog,
                          message=message))
    return render(Msg("{prog}: error: {message}", prog=prog, message=message))


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage block), exit code 2, in the
    process's language; the subcommands' parsers are of this class too
    (``add_subparsers`` uses it)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, error_line(self.prog, _argparse_message(message)) + "\n")


def _parser() -> argparse.ArgumentParser:
    from app.commands._args import time_scale

    parser = _Parser(
        prog="fertibench",
        description="Bench-test precision fertilization controllers (granular and liquid rigs).",
    )
    parser.add_argument("--version", action="version", version=f"fertibench {__version__}")
    parser.add_argument("--lang", metavar="LANG",
                        help="language: en or zh (中文); anywhere on the line, also after a "
                             "command; default: the config's [ui] language, then "
                             "LC_ALL / LC_MESSAGES / LANG")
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


def _take_lang(argv: list[str]) -> tuple[str | None, list[str]]:
    """``--lang X`` / ``--lang=X`` wherever it stands, and the line without it."""
    rest, lang, i = [], None, 0
    while i < len(argv):
        arg = argv[i]
        if arg == "--lang":
            if i + 1 == len(argv):
                raise LanguageError(Msg("{field} needs a value: {choices}", field="--lang",
                                        choices="en, zh"))
            lang, i = argv[i + 1], i + 2
            continue
        if arg.startswith("--lang="):
            lang = arg.split("=", 1)[1]
        elif arg == "--":
            rest += argv[i:]
            break
        else:
            rest.append(arg)
        i += 1
    return lang, rest


def _config_language(argv: list[str]) -> str | None:
    """The ``[ui] language`` of the ``--config FILE`` on the line, read leniently (the
    command's own load reports a bad file): the errors before it follow it too."""
    import tomllib

    from app.config import read_input_file

    for i, arg in enumerate(argv):
        path = argv[i + 1] if arg == "--config" and i + 1 < len(argv) else (
            arg.split("=", 1)[1] if arg.startswith("--config=") else None)
        if path:
            try:  # the config's own reader: regular files of at most 1 MiB only
                ui = tomllib.loads(read_input_file(path, "config")).get("ui", {})
            except (OSError, ValueError):
                return None
            value = ui.get("language") if isinstance(ui, dict) else None
            return value if isinstance(value, str) and value else None
    return None


def choose_language(argv: list[str], environ: dict[str, str] | None = None
                    ) -> tuple[str, list[str]]:
    """The process's language (``--lang``, the config's, the environment's) and the
    command line without ``--lang``; :class:`LanguageError` for a bad one."""
    lang, rest = _take_lang(argv)
    config = _config_language(rest)
    try:
        return resolve_language(lang, config, environ), rest
    except LanguageError:
        if lang is None:  # a bad [ui] language: the config's own load names it
            return resolve_language(None, None, environ), rest
        raise


def _fallback_language(argv: list[str]) -> str:
    """The language to say that ``--lang`` is bad in: a good ``--lang`` elsewhere on the
    line, else the config's, else the environment's."""
    values = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--lang"]
    values += [a.split("=", 1)[1] for a in argv if a.startswith("--lang=")]
    for value in values:
        if normalize(value):
            return normalize(value) or "en"
    __, rest = _take_lang([a for a in argv if a != "--lang"])
    try:
        return resolve_language(None, _config_language(rest))
    except LanguageError:
        return resolve_language(None, None)


#: Exit code of a command whose stdout was closed under it (``| head``): the shell's
#: 128 + SIGPIPE, what a tool killed by the signal ends with.
BROKEN_PIPE_EXIT = 141


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); the exit code.

    A stdout closed by its reader (``fertibench status | head -1``) ends the command
    quietly with :data:`BROKEN_PIPE_EXIT`: what was printed so far stands, no error line
    (Python's recipe: stdout pointed at ``os.devnull`` so the exit's flush cannot fail
    again)."""
    try:
        code = _main(argv)
        sys.stdout.flush()  # a write the buffer held fails here, not at the exit
        return code
    except BrokenPipeError:
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):  # a stdout without a descriptor (tests' capture)
            pass
        return BROKEN_PIPE_EXIT


def _main(argv: Sequence[str] | None) -> int:
    line_in = list(sys.argv[1:] if argv is None else argv)
    try:
        lang, line = choose_language(line_in)
    except LanguageError as exc:
        set_language(_fallback_language(line_in))
        print(error_line("fertibench", render(exc), see_help=False), file=sys.stderr)
        return 2
    set_language(lang)
    parser = _parser()
    try:
        args = parser.parse_args(line)
    except SystemExit as exc:  # --help / --version (0) or a bad argument (2, one line)
        return exc.code if isinstance(exc.code, int) else 2
    func = getattr(args, "func", None)
    if func is None:
        func = _default
    try:
        return int(func(args) or 0)
    except BrokenPipeError:
        raise  # stdout closed by its reader: main ends quietly
    except (ArgumentError, ValueError, IpcError, RuntimeError, OSError) as exc:
        # Bad input, an engine that refused or is unreachable: one line, exit code 2.
        prog = f"fertibench {args.command}" if args.command else "fertibench"
        print(error_line(prog, render(exc), see_help=False), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
