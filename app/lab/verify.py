"""Checking the lab against a bench, row for row (``fertibench lab sync --verify``,
``bench/lab.py``).

For every replicated table, each row of the bench's store is looked up in the lab under
``(bench_id, key)`` and compared column by column, after the lab's types are brought back
to the store's (``timestamptz`` to its ISO text, ``jsonb`` to the decoded value, booleans
to 0/1 semantics). The counts:

- ``lost``: store rows the lab does not have;
- ``mismatched``: rows the lab has with other content (a change not shipped yet counts
  here until it is);
- ``extra``: lab rows of this bench the store does not have;
- ``duplicated``: lab rows beyond one per store row (the primary key makes it 0 unless the
  schema was tampered with; counted, not assumed).
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from app.engine.store_schema import OUTBOX_TABLES
from app.lab import pg, schema
from app.lab.outbox import lab_row
from app.lab.settings import LabSection

__all__ = ["Verification", "verify"]


@dataclass
class Verification:
    """What :func:`verify` found, per table and in total."""

    bench_id: str
    rows: dict[str, int] = field(default_factory=dict)
    lost: dict[str, int] = field(default_factory=dict)
    mismatched: dict[str, int] = field(default_factory=dict)
    extra: dict[str, int] = field(default_factory=dict)
    duplicated: dict[str, int] = field(default_factory=dict)
    examples: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not any(sum(d.values()) for d in (self.lost, self.mismatched, self.extra,
                                                 self.duplicated))

    def totals(self) -> dict[str, int]:
        return {"rows": sum(self.rows.values()), "lost": sum(self.lost.values()),
                "mismatched": sum(self.mismatched.values()),
                "extra": sum(self.extra.values()),
                "duplicated": sum(self.duplicated.values())}

    def as_dict(self) -> dict[str, Any]:
        return {"bench_id": self.bench_id, "ok": self.ok, **self.totals(),
                "tables": {t: {"rows": self.rows[t], "lost": self.lost[t],
                               "mismatched": self.mismatched[t], "extra": self.extra[t],
                               "duplicated": self.duplicated[t]} for t in self.rows},
                "examples": self.examples[:10]}


def _normal(column: str, value: Any) -> Any:
    """A value as comparable: times as aware datetimes, JSON decoded, the rest as is."""
    if value is None:
        return None
    if column in schema.JSON_COLUMNS:
        return json.loads(value) if isinstance(value, str) else value
    if isinstance(value, datetime):
        return value.astimezone(UTC)
    if column in ("started_at", "ended_at", "created_at", "wall_time", "ack_time"):
        return datetime.fromisoformat(value).astimezone(UTC)
    return value


def verify(store_path: str | Path, conn: Any, lab: LabSection | None = None) -> Verification:
    """Compare the store at ``store_path`` with the lab on ``conn`` (see the module doc)."""
    db = sqlite3.connect(f"file:{Path(store_path)}?mode=ro", uri=True)
    db.row_factory = sqlite3.Row
    try:
        bench_id = db.execute("SELECT bench_id FROM bench_identity").fetchone()[0]
        out = Verification(bench_id)
        for table, key_column in OUTBOX_TABLES.items():
            columns = schema.TABLE_COLUMNS[table]
            local = {str(r[key_column]): tuple(_normal(c, v) for c, v in
                                               zip(columns, lab_row(table, r), strict=True))
                     for r in db.execute(f"SELECT * FROM {table}")}  # noqa: S608
            with pg.translated(lab):
                rows = conn.execute(f"SELECT {', '.join(columns)} FROM {table} "  # noqa: S608
                                    "WHERE bench_id = %s", (bench_id,)).fetchall()
            remote: dict[str, list[tuple[Any, ...]]] = {}
            for r in rows:
                remote.setdefault(str(r[0]), []).append(
                    tuple(_normal(c, v) for c, v in zip(columns, r, strict=True)))
            out.rows[table] = len(local)
            out.lost[table] = sum(1 for k in local if k not in remote)
            out.extra[table] = sum(1 for k in remote if k not in local)
            out.duplicated[table] = sum(len(v) - 1 for v in remote.values())
            mismatched = [k for k, v in local.items() if k in remote and remote[k][0] != v]
            out.mismatched[table] = len(mismatched)
            out.examples += [
                f"{table} {k}: differs in " + ", ".join(
                    c for c, a, b in zip(columns, local[k], remote[k][0], strict=True)
                    if a != b) for k in mismatched[:3]]
            out.examples += [f"{table} {k}: not in the lab" for k in local
                             if k not in remote][:3]
        return out
    finally:
        db.close()
