"""Fixtures of the lab tests: a real PostgreSQL (tests/lab/pg_local.py) for the session,
a fresh database per test, and benches (a data directory and a config naming the lab)."""

from __future__ import annotations

import itertools

import pytest

from tests.lab.pg_local import Bench, LocalPostgres, make_bench

__all__ = ["Bench", "make_bench"]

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


@pytest.fixture(scope="module")
def two(pg_server, tmp_path_factory):
    """Two benches with runs, points, results and alarms, shipped into one new lab
    (tests/lab/two_benches.py), shared by a module's tests."""
    from tests.lab.two_benches import fill

    if not pg_server.running():
        pg_server.start()
    url = pg_server.create_database(f"two{next(_names)}")
    return fill(tmp_path_factory.mktemp("two"), url)
