"""What a client reads of the bench's records through the engine: recent procedure runs,
a run's stored points and its report.

The TUI never opens the engine's store (tests/test_layering.py): the engine knows which
database it writes (``--data``), and these run on the IPC command thread (the store is
guarded by its own lock), never on the control loop -- rendering a report with its plots
takes longer than a cycle.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from app.engine.procedures import PROCEDURES
from app.engine.procedures.catch import CATCH_SUFFIX
from app.engine.recorder import read_cycle_log
from app.engine.store import NotFound, Store
from app.i18n import DEFAULT
from app.reports import render
from control.text import Msg

#: Statuses a run can be resumed from.
RESUMABLE = ("aborted", "failed")
#: Most runs one ``procedure_runs`` lists.
MAX_RUNS = 500


def procedure_runs(store: Store, limit: int = 30, resumable: bool = True) -> list[dict[str, Any]]:
    """Recent procedure runs, newest first: ``{id, kind, status, started_at, points}``
    (``points``: measured points, the catches' own records not counted); only resumable
    ones unless ``resumable`` is false."""
    out = []
    for r in store.runs(limit):
        if r.kind not in PROCEDURES or (resumable and r.status not in RESUMABLE):
            continue
        points = sum(1 for p in store.points(r.id) if not p.point_key.endswith(CATCH_SUFFIX))
        out.append({"id": r.id, "kind": r.kind, "status": r.status,
                    "started_at": r.started_at, "points": points})
    return out


def run_points(store: Store, run_id: str) -> list[dict[str, Any]]:
    """``{point_key, repetition, data}`` of every point stored for ``run_id``
    (``NotFound`` for an unknown run)."""
    store.run(run_id)
    return [{"point_key": p.point_key, "repetition": p.repetition, "data": p.data}
            for p in store.points(run_id)]


def latest_procedure_run(store: Store) -> str | None:
    """The newest procedure run's id (any status), or None."""
    runs = procedure_runs(store, limit=50, resumable=False)
    return runs[0]["id"] if runs else None


def report_path(reports_dir: Path, run_id: str, lang: str = DEFAULT) -> Path:
    """Where the HTML report of ``run_id`` goes: ``<reports_dir>/<run_id>.html`` in
    English, ``<run_id>.<lang>.html`` in another language (two clients in two languages
    each get theirs); the id reduced to a safe file name."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in run_id)
    return reports_dir / (f"{safe}.html" if lang == DEFAULT else f"{safe}.{lang}.html")


def write_report(store: Store, run_id: str, reports_dir: Path, lang: str = DEFAULT) -> Path:
    """Render the HTML report of procedure run ``run_id`` (its records and, while it
    exists, its cycle log) in ``lang`` (``en``/``zh``: the asking client's) into
    :func:`report_path`; ``ValueError`` with one line."""
    try:
        run = store.run(run_id)
    except NotFound:
        raise ValueError(Msg("run_id: no run {run_id!r} in {path}",
                             run_id=run_id, path=store.path)) from None
    if run.kind not in PROCEDURES:
        raise ValueError(Msg("run_id: {run_id!r} is a {kind} run, not a procedure",
                             run_id=run_id, kind=run.kind))
    points, result = store.points(run_id), store.result(run_id)
    log = None
    if run.log_path and Path(run.log_path).is_file():
        log = read_cycle_log(run.log_path)
    text = render(run, points, result, log, "html", lang)
    out = report_path(reports_dir, run_id, lang)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    return out
