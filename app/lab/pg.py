"""The one module that imports psycopg (3, binary wheel): connecting to the lab database
and turning psycopg's errors into ours.

- :class:`LabUnavailable`: the server cannot be reached or went away (connection refused,
  timeout, a restart mid-transaction): retried later, nothing is lost.
- :class:`LabRejected`: the server refused one row's content (a data or integrity
  error): that row is set aside in the outbox (``rejected``), the others ship.
- :class:`LabError`: anything else (authentication, a missing database, a bad password
  file, a schema newer than ours via ``app.lab.schema.LabSchemaTooNew``); retried slowly.

Connections run in UTC (``timestamptz`` read back as the bench wrote it) and name
themselves ``fertibench <bench>`` in ``pg_stat_activity``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import psycopg

from app.lab.settings import LabSection, password, url_without_secrets
from control.text import Msg

__all__ = ["IDLE", "Connection", "LabError", "LabRejected", "LabUnavailable", "connect",
           "translated"]

Connection = psycopg.Connection
IDLE = psycopg.pq.TransactionStatus.IDLE
"""A connection's transaction status with no transaction open."""

T = TypeVar("T")


class LabError(Exception):
    """A lab database problem that retrying soon will not fix by itself."""


class LabUnavailable(LabError):
    """The lab server cannot be reached now (retry later)."""


class LabRejected(LabError):
    """The lab server refused a row's content."""


def connect(lab: LabSection, bench: str = "", *,
            environ: dict[str, str] | None = None) -> psycopg.Connection[Any]:
    """A connection to ``lab.database_url`` in autocommit mode: every transaction is an
    explicit ``conn.transaction()`` block. Never psycopg's implicit transactions: a lone
    statement (the idle shipper's ``SELECT 1``) would open one that every later
    ``transaction()`` block only nests into as a savepoint, so the batches it "commits"
    would stay uncommitted until the connection dropped them (and the outbox, told they
    were in, would have forgotten them)."""
    try:
        secret = password(lab, environ)
    except ValueError as exc:
        raise LabError(exc.args[0]) from None
    kwargs: dict[str, Any] = {"autocommit": True,
                              "connect_timeout": max(1, round(lab.connect_timeout_s)),
                              "application_name": f"fertibench {bench}".strip()[:63],
                              "options": "-c TimeZone=UTC"}
    if secret is not None:
        kwargs["password"] = secret
    with translated(lab):
        return psycopg.connect(lab.database_url, **kwargs)


@contextmanager
def translated(lab: LabSection | None = None) -> Iterator[None]:
    """Raise psycopg's errors inside as :class:`LabError` and its kinds, the message
    naming the lab (never the password: the URL holds none)."""
    where = url_without_secrets(lab.database_url) if lab is not None else "the lab database"
    try:
        yield
    except (psycopg.DataError, psycopg.IntegrityError) as exc:
        raise LabRejected(Msg("{where}: refused a record: {error}", where=where,
                              error=_first_line(exc))) from exc
    except psycopg.OperationalError as exc:
        if _is_auth_or_missing(exc):
            raise LabError(Msg("{where}: {error}", where=where, error=_first_line(exc))) from exc
        raise LabUnavailable(Msg("{where} is unreachable: {error}", where=where,
                                 error=_first_line(exc))) from exc
    except psycopg.InterfaceError as exc:  # the connection was closed under us
        raise LabUnavailable(Msg("{where} is unreachable: {error}", where=where,
                                 error=_first_line(exc))) from exc
    except psycopg.Error as exc:
        raise LabError(Msg("{where}: {error}", where=where, error=_first_line(exc))) from exc


def call(lab: LabSection | None, fn: Callable[[], T]) -> T:
    """``fn()`` with its psycopg errors translated."""
    with translated(lab):
        return fn()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


def _is_auth_or_missing(exc: psycopg.OperationalError) -> bool:
    """A refusal the server answered (wrong password, no such database or role): not an
    outage. psycopg reports these as OperationalError with the server's SQLSTATE when it
    has one, else only as text."""
    state = getattr(exc, "sqlstate", None)
    if state is not None:
        return state.startswith("28") or state in ("3D000", "42501")
    text = str(exc)
    return any(s in text for s in ("password authentication failed", "does not exist",
                                   "no password supplied", "authentication failed"))
