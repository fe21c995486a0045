"""The ``[lab]`` config section: where this bench replicates its store, and how.

``database_url`` empty (the default): no lab, nothing is shipped (the store still queues
every record in its outbox, so a lab configured later receives the whole history).

The password is never in the config or the logs: a ``database_url`` with a password in it
is refused (naming ``lab.database_url``); it comes from ``password_file`` (its first line;
the file must not be readable by group or others, as libpq's ``.pgpass``), else from the
environment variable :data:`PASSWORD_ENV`, else libpq's own ways (``PGPASSWORD``,
``~/.pgpass``) or none (trust / peer authentication on a local socket).
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, urlsplit

from app.bounds import Bound, bounded, check_fields
from control.text import Msg

__all__ = ["PASSWORD_ENV", "LabSection", "password", "url_without_secrets"]

PASSWORD_ENV = "FERTIBENCH_LAB_PASSWORD"
"""Environment variable holding the lab database's password (when no ``password_file``)."""

_SCHEMES = ("postgresql", "postgres")


def _rng(name: str, value: Any, b: Bound) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or \
            not b.lo <= value <= b.hi:
        if b.unit:
            raise ValueError(Msg("{name} must be within [{lo:g}, {hi:g}] {unit}, got "
                                 "{value!r}", name=name, lo=b.lo, hi=b.hi, unit=b.unit,
                                 value=value))
        raise ValueError(Msg("{name} must be within [{lo:g}, {hi:g}], got {value!r}",
                             name=name, lo=b.lo, hi=b.hi, value=value))


@dataclass(frozen=True)
class LabSection:
    """``database_url`` a ``postgresql://user@host:port/dbname`` URL without a password
    (empty: no lab); ``password_file`` (see the module doc); ``sync_interval_s`` how often
    the shipper looks at the outbox when idle; ``batch_size`` records per lab transaction;
    ``connect_timeout_s`` a connection attempt's limit; ``retry_max_s`` the longest wait
    between attempts while the lab is unreachable (the wait doubles from 1 s up to it)."""

    database_url: str = ""
    password_file: str = ""
    sync_interval_s: float = bounded(1.0, 0.1, 600.0, "s")
    batch_size: int = bounded(500, 1, 10_000, integer=True)  # records per transaction
    connect_timeout_s: float = bounded(5.0, 1.0, 120.0, "s")
    retry_max_s: float = bounded(30.0, 1.0, 3600.0, "s")

    def __post_init__(self) -> None:
        check_fields(self, _rng)
        if self.database_url:
            check_url(self.database_url)
        if self.password_file and not self.database_url:
            raise ValueError(Msg("password_file is set but database_url is empty: give the "
                                 "lab's postgresql:// URL too"))

    @property
    def configured(self) -> bool:
        return bool(self.database_url)


def check_url(url: str) -> None:
    """Refuse (``ValueError`` naming ``database_url``) anything but a ``postgresql://``
    URL without a password, with a port (in the authority or ``?port=``) in [1, 65535]."""
    name = "database_url"
    if any(ord(c) < 32 for c in url) or len(url) > 2000:
        raise ValueError(Msg("{name} must be a postgresql:// URL of at most 2000 printable "
                             "characters", name=name))
    try:
        parts = urlsplit(url)
        parts.port  # noqa: B018 - raises on a port that is not a number in [0, 65535]
    except ValueError as exc:
        raise ValueError(Msg("{name} is not a valid URL ({reason}), got {url!r}",
                             name=name, reason=str(exc), url=url)) from None
    if parts.scheme not in _SCHEMES:
        raise ValueError(Msg("{name} must start with postgresql:// (or postgres://), got "
                             "{url!r}", name=name, url=url))
    query = parse_qs(parts.query)
    if parts.password is not None or "password" in query:
        raise ValueError(Msg("{name} must not hold the password (it would be in the config "
                             "and in logs): put it in [lab] password_file or the environment "
                             "variable {env}", name=name, env=PASSWORD_ENV))
    if not parts.path.strip("/") and "dbname" not in query:
        raise ValueError(Msg("{name} must name the database "
                             "(postgresql://user@host/DBNAME), got {url!r}", name=name, url=url))
    for port in query.get("port", []):
        if not (port.isdigit() and 1 <= int(port) <= 65535):
            raise ValueError(Msg("{name} must give its port as a whole number within [1, "
                                 "65535], got {port!r}", name=name, port=port))


def url_without_secrets(url: str) -> str:
    """What logs and status show of the lab: ``host[:port]/dbname`` (the URL holds no
    password; the user name is left out too)."""
    parts = urlsplit(url)
    query = parse_qs(parts.query)
    host = parts.hostname or (query.get("host") or ["local socket"])[0]
    port_text = str(parts.port) if parts.port else (query.get("port") or [""])[0]
    port = f":{port_text}" if port_text else ""
    dbname = parts.path.strip("/") or (query.get("dbname") or [""])[0]
    return f"{host}{port}/{dbname}"


_PASSWORD_MAX_BYTES = 4096


def password(lab: LabSection, environ: dict[str, str] | None = None) -> str | None:
    """The lab password (see the module doc), or ``None`` (libpq's own ways). A problem
    with ``password_file`` raises ``ValueError`` naming ``lab.password_file``."""
    env = os.environ if environ is None else environ
    if not lab.password_file:
        return env.get(PASSWORD_ENV) or None
    path = os.path.expanduser(lab.password_file)
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(Msg("lab.password_file: {path} is not a regular file", path=path))
        if st.st_mode & 0o077:
            raise ValueError(Msg("lab.password_file: {path} is readable by others (mode "
                                 "{mode:o}); chmod 600 it", path=path,
                                 mode=stat.S_IMODE(st.st_mode)))
        if st.st_size > _PASSWORD_MAX_BYTES:
            raise ValueError(Msg("lab.password_file: {path} is larger than {limit} bytes",
                                 path=path, limit=_PASSWORD_MAX_BYTES))
        with open(path, encoding="utf-8") as f:
            first = f.readline().rstrip("\r\n")
    except OSError as exc:
        raise ValueError(Msg("lab.password_file: cannot read {path}: {strerror}",
                             path=path, strerror=exc.strerror)) from None
    except UnicodeDecodeError:
        raise ValueError(Msg("lab.password_file: {path} is not UTF-8 text", path=path)) from None
    if not first:
        raise ValueError(Msg("lab.password_file: {path} is empty (the password is its first "
                             "line)", path=path))
    return first
