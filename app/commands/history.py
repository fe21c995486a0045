"""``fertibench history``: past runs and their results, newest first.

Reads the bench database (``app.reports.default_store_path()``). The table shows the run
id, procedure, start time (UTC), status, operator, material, verdict and the headline
figures of the result; ``--json`` prints ``{"runs": [{id, kind, rig, started_at,
ended_at, status, operator, material, passed, headline: {...}}]}`` (``passed`` null
without a stored result).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from rich.console import Console
from rich.table import Table
from rich.text import Text

from app.commands._args import plain_help
from app.engine.store import Store
from app.reports import default_store_path
from control.text import Msg

#: Summary keys shown per procedure, with their display format.
HEADLINES = {
    "calibrate-speed": (("slope", ".4f"), ("intercept", ".3f"), ("r2", ".5f"),
                        ("stop_voltage_v", ".2f")),
    "calibrate-discharge": (("intercept", ".3f"), ("coef_n", ".4f"), ("coef_l", ".4f"),
                            ("r2", ".5f")),
    "flowmeter-accuracy": (("error_max_pct", ".2f"), ("error_mean_pct", ".2f")),
    "constant-speed": (("theta_mean_pct", ".2f"), ("theta_min_pct", ".2f"), ("cv_pct", ".3f")),
    "sequence": (("steps_done", "d"), ("steps_planned", "d")),
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("history", help="list past runs and their results",
                       description=plain_help(__doc__.split("\n\n", 1)[1]),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--limit", default="50", metavar="N", help="newest N runs (50)")
    p.set_defaults(func=run)


def _limit(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise ValueError(Msg("--limit must be a whole number >= 1, got {text!r}", text=text)) from None
    if not 1 <= n <= 100_000:
        raise ValueError(Msg("--limit must be a whole number within [1, 100000], got {n}", n=n))
    return n


def history_rows(store: Store, limit: int) -> list[dict[str, Any]]:
    """The newest ``limit`` runs with verdict and headline figures."""
    rows = []
    for r in store.runs(limit):
        result = store.result(r.id)
        summary = result.summary if result is not None and isinstance(result.summary, dict) \
            else {}
        headline = {k: summary.get(k) for k, _ in HEADLINES.get(r.kind, ())}
        rows.append({"id": r.id, "kind": r.kind, "rig": r.rig, "started_at": r.started_at,
                     "ended_at": r.ended_at, "status": r.status, "operator": r.operator,
                     "material": r.material,
                     "passed": None if result is None else result.passed, "headline": headline})
    return rows


def _headline(row: dict[str, Any]) -> str:
    parts = []
    for key, spec in HEADLINES.get(row["kind"], ()):
        value = row["headline"].get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            parts.append(f"{key}={format(value, spec)}")
    return " ".join(parts)


def run(args: argparse.Namespace) -> int:
    limit = _limit(args.limit)
    path = default_store_path()
    if not path.exists():
        rows: list[dict[str, Any]] = []
    else:
        with Store(path) as store:
            rows = history_rows(store, limit)
    if args.json:
        print(json.dumps({"runs": rows}, indent=2, ensure_ascii=False))
        return 0
    if not rows:
        print(f"no runs yet in {path}")
        return 0
    table = Table(title=f"Runs in {path}")
    # The run id is never cut (it is what `fertibench report` takes); the other columns
    # wrap into the width that is left (80 columns over SSH).
    table.add_column("run", no_wrap=True, min_width=max(len(r["id"]) for r in rows))
    for col in ("procedure", "started (UTC)", "status", "operator", "material", "result",
                "headline"):
        table.add_column(col, overflow="fold")
    for r in rows:
        verdict = "–" if r["passed"] is None else ("passed" if r["passed"] else "not passed")
        # Text cells: a material such as "[bold]" is shown as typed, not as rich markup
        table.add_row(*(Text(str(x)) for x in (
            r["id"], r["kind"], r["started_at"], r["status"], r["operator"] or "",
            r["material"] or "", verdict, _headline(r))))
    Console().print(table)
    return 0
