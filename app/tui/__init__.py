"""The bench HMI (Textual). ``run_tui`` is the entry of plain ``fertibench``; importing
this package does not import Textual (the engine and the headless commands never do)."""

from app.tui.run import run_tui

__all__ = ["run_tui"]
