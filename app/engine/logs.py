"""Logging to a file in the data directory (never to a TUI's terminal).

pymodbus logs every timeout at ERROR with raw frame dumps; its logger is capped at
WARNING and routed to the same file.
"""

from __future__ import annotations

import logging
import sys

from app.engine.paths import data_dir


def configure_file_logging(name: str, *, console: bool = False,
                           level: int = logging.INFO) -> None:
    path = data_dir() / name
    handlers: list[logging.Handler] = [logging.FileHandler(path, encoding="utf-8")]
    if console and sys.stderr.isatty():
        handlers.append(logging.StreamHandler())
    logging.basicConfig(level=level, handlers=handlers, force=True,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("pymodbus").setLevel(logging.WARNING)
