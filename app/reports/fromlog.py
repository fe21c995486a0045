"""Re-render a report from a run's cycle log alone (no database).

What the engine must write (``CycleRecorder`` meta header and columns):

* meta (``# key: <JSON>`` lines): ``run_id`` and the recorder's required ``started_at``,
  ``config_hash``, ``calibration_version``, ``seed``; plus ``kind`` (the procedure name,
  e.g. ``"constant-speed"``; ``procedure`` is accepted too), ``procedure_options`` (the
  options dict, :func:`app.engine.procedures.run_meta`), ``rig``, ``operator``,
  ``material``, ``gate_mm`` (the machine's gate, mm) and ``software_version``;
* columns ``t_s`` [s] (= ``ctx.now_s``), ``flow_g_min``, ``target_flow_g_min``,
  ``voltage_v``, ``shaft_speed_rpm`` for the plots, and ``procedure_record`` (kind
  ``str``): the records emitted since the previous row, joined by
  ``app.engine.procedures.join_log_records`` into a JSON array of
  ``ProcedureEvent.log_record()`` objects -- ``{"point": {"point_key", "repetition",
  "data"}}`` or ``{"result": {"summary", "passed"}}`` -- empty when there were none.

A point recorded twice (replaced) keeps its last record; the run's status is
``completed`` when a result was logged, else ``incomplete``.
"""

from __future__ import annotations

import json
import os
from typing import Any

from app.engine.recorder import read_cycle_log
from control.text import Msg

__all__ = ["report_inputs_from_log", "RECORD_COLUMN"]

RECORD_COLUMN = "procedure_record"


def report_inputs_from_log(path: str | os.PathLike[str]
                           ) -> tuple[dict[str, Any], list[dict[str, Any]],
                                      dict[str, Any] | None, tuple[Any, Any, Any]]:
    """``(run, points, result, cycle_log)`` for :func:`app.reports.render` from a log."""
    meta, columns, rows = read_cycle_log(path)
    kind = meta.get("kind", meta.get("procedure"))
    if not isinstance(kind, str):
        raise ValueError(Msg("{path}: the log header has no 'kind' (procedure name) meta entry",
                             path=path))
    if RECORD_COLUMN not in {c.name for c in columns}:
        raise ValueError(Msg("{path}: the log has no {column!r} column, so it holds no "
                             "procedure points",
                             path=path, column=RECORD_COLUMN))
    points: dict[tuple[str, int], dict[str, Any]] = {}
    result = None
    for i, row in enumerate(rows):
        text = row.get(RECORD_COLUMN)
        if not text:
            continue
        try:
            records = json.loads(text)
        except json.JSONDecodeError:
            raise ValueError(Msg("{path}: row {row} {column} is not JSON",
                                 path=path, row=i + 1, column=RECORD_COLUMN)) from None
        for record in records if isinstance(records, list) else [records]:
            if not isinstance(record, dict):
                raise ValueError(Msg("{path}: row {row} {column} holds {record!r}, not "
                                     "a point or result record",
                                     path=path, row=i + 1, column=RECORD_COLUMN,
                                     record=record))
            if "point" in record:
                p = record["point"]
                points[(p["point_key"], p["repetition"])] = p
            elif "result" in record:
                result = record["result"]
    run = {"id": meta.get("run_id"), "kind": kind, "rig": meta.get("rig"),
           "started_at": meta.get("started_at"), "ended_at": None,
           "status": "completed" if result is not None else "incomplete",
           "config_hash": meta.get("config_hash"),
           "calibration_version": meta.get("calibration_version"), "seed": meta.get("seed"),
           "operator": meta.get("operator"), "material": meta.get("material"),
           "meta": {k: v for k, v in meta.items()}, "log_path": os.fspath(path)}
    return run, list(points.values()), result, (meta, columns, rows)
