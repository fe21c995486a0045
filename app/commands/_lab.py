"""The lab database for a command (``--lab``, ``lab export``): the ``[lab]`` section of
the bench config, a connection, and its errors as one-line refusals (``ValueError``:
exit code 2, no traceback)."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from control.text import Msg

__all__ = ["add_lab_options", "lab_config", "lab_connection", "lab_only_options"]


def add_lab_options(p: argparse.ArgumentParser, *, flag: bool = True) -> None:
    """``--lab`` (when ``flag``), ``--bench NAME`` and ``--config FILE``."""
    if flag:
        p.add_argument("--lab", action="store_true",
                       help="read the lab database ([lab] in the config) instead of this "
                            "bench's store")
    p.add_argument("--bench", metavar="NAME",
                   help="only this bench of the lab (its name or bench id)")
    p.add_argument("--config", metavar="FILE", help="bench config TOML with a [lab] section")


def lab_only_options(args: argparse.Namespace) -> None:
    """Refuse ``--bench`` / ``--config`` without ``--lab``."""
    for option, value in (("--bench", args.bench), ("--config", args.config)):
        if value is not None:
            raise ValueError(Msg("{option} is only used with --lab", option=option))


def lab_config(config_path: str | None) -> Any:
    """The bench config at ``config_path``; refused unless it names a lab."""
    from app import config as config_mod

    cfg = config_mod.load(config_path)
    if not cfg.lab.configured:
        raise ValueError(Msg("no lab database configured: set [lab] database_url in the "
                             "bench config and give it with --config FILE"))
    return cfg


@contextmanager
def lab_connection(config_path: str | None) -> Iterator[tuple[Any, Any]]:
    """``(connection, LabSection)`` of the config's lab; its errors as ``ValueError``."""
    from app.lab import pg

    cfg = lab_config(config_path)
    try:
        conn = pg.connect(cfg.lab, cfg.bench.name)
    except pg.LabError as exc:
        raise ValueError(exc.args[0]) from None
    try:
        with conn:
            yield conn, cfg.lab
    except pg.LabError as exc:
        raise ValueError(exc.args[0]) from None
