"""Fixtures of the lab tests: a real PostgreSQL (tests/lab/pg_local.py) for the session,
a fresh database per test, and benches (a data directory and a config naming the lab)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.lab.pg_local import LocalPostgres

_names = itertools.count(1)


@pytest.fixture(scope="session")
def pg_server():
    """One server for the session's tests (a test that stops it starts it again)."""
    server = LocalPostgres().start()
    yield server
    server.destroy()


@pytest.fixture
def lab_url(pg_server) -> str:
    """The URL of a new empty lab database."""
    if not pg_server.running():
        pg_server.start()
    return pg_server.create_database(f"lab{next(_names)}")


@dataclass(frozen=True)
class Bench:
    """A bench of a test: ``config`` names it and the lab; ``data`` holds its store."""

    name: str
    config: Path
    data: Path

    @property
    def store(self) -> Path:
        return self.data / "fertibench.sqlite"


def make_bench(root: Path, name: str, url: str, extra: str = "") -> Bench:
    """A bench ``name`` under ``root`` replicating to ``url`` (``extra``: more TOML,
    e.g. ``[lab]`` keys after the URL)."""
    data = root / name / "data"
    data.mkdir(parents=True)
    config = root / name / "bench.toml"
    config.write_text(f'[bench]\nname = "{name}"\n\n[lab]\ndatabase_url = "{url}"\n'
                      f"sync_interval_s = 0.2\nretry_max_s = 2.0\n{extra}", encoding="utf-8")
    return Bench(name, config, data)
