"""fertibench application: CLI, engine process, TUI."""

__version__ = "0.1.0"
