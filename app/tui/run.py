"""Entry points: ``run_tui`` (plain ``fertibench``: start or attach to the engine, then
open the HMI) and ``run_app`` (open the HMI on a given engine socket; ``fertibench
attach``). Logging goes to ``tui.log`` in the data directory, never to the terminal the
TUI draws on (pymodbus's logger is capped at WARNING there too)."""

from __future__ import annotations

import logging
import os
from pathlib import Path

from app.engine.logs import configure_file_logging

log = logging.getLogger(__name__)

LOG_NAME = "tui.log"


def configure_logging() -> None:
    """Route every logger (pymodbus included) to ``<data dir>/tui.log``."""
    configure_file_logging(LOG_NAME, console=False)
    logging.captureWarnings(True)


def run_app(socket_path: str | os.PathLike[str]) -> int:
    """Run the HMI on the engine listening at ``socket_path`` until the user closes it."""
    from app.tui.app import FertibenchApp
    from app.tui.link import EngineLink

    link = EngineLink(Path(socket_path))
    app = FertibenchApp(link)  # in the process's language (cli.main set it)
    try:
        app.run()
    finally:
        link.stop()
    return 0


def run_tui(config_path: str | None = None, time_scale: str | float | None = None) -> int:
    """Plain ``fertibench``: attach to the bench's engine or start it detached (so it
    survives the TUI and the SSH session), then open the HMI on it."""
    from app.config import load
    from app.engine.launcher import ensure_engine

    configure_logging()
    cfg = load(config_path)
    socket, started = ensure_engine(cfg, config_path, time_scale)
    log.info("%s the engine of bench %r at %s", "started" if started else "attached to",
             cfg.bench.name, socket)
    return run_app(socket)
