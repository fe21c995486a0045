"""Subcommands of ``fertibench``. Each module defines ``register(subparsers)``, which adds
its parser and sets ``func`` (a callable taking the parsed args, returning an exit code).
Modules are discovered, so adding a command never edits a shared list; modules whose
name starts with ``_`` are helpers and are skipped."""
