"""``fertibench history``: past runs and their results, newest first.

Reads the bench database (``app.reports.default_store_path()``). The table shows the run
id, procedure, start time (UTC), status, operator, material, verdict and the headline
figures of the result; ``--json`` prints ``{"runs": [{id, kind, rig, started_at,
ended_at, status, operator, material, passed, headline: {...}}]}`` (``passed`` null
without a stored result).

``--lab`` reads the lab database of the config's ``[lab]`` section (``--config FILE``)
instead: the runs of every bench of the lab, newest first, with a bench column
(``--bench NAME``: one bench, by name or bench id); its ``--json`` rows also carry
``bench``, ``bench_id``, ``calibration_version``, ``schedule_version`` and the run's
``points`` ({id, procedure, point_key, repetition, data, created_at, config_hash,
calibration_version, seed}, in id order).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from rich.console import Console
from rich.table import Table
from rich.text import Text

from app.commands._args import plain_help
from app.commands._lab import add_lab_options, lab_connection, lab_only_options
from app.engine.store import Store
from app.engine.store_schema import Result, Run
from app.i18n import _, pgettext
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
    add_lab_options(p)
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
    return [history_row(r, store.result(r.id)) for r in store.runs(limit)]


def history_row(r: Run, result: Result | None) -> dict[str, Any]:
    """One run of the history: its fields, verdict and headline figures."""
    summary = result.summary if result is not None and isinstance(result.summary, dict) \
        else {}
    headline = {k: summary.get(k) for k, __ in HEADLINES.get(r.kind, ())}
    return {"id": r.id, "kind": r.kind, "rig": r.rig, "started_at": r.started_at,
            "ended_at": r.ended_at, "status": r.status, "operator": r.operator,
            "material": r.material,
            "passed": None if result is None else result.passed, "headline": headline}


def _headline(row: dict[str, Any]) -> str:
    parts = []
    for key, spec in HEADLINES.get(row["kind"], ()):
        value = row["headline"].get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            parts.append(f"{key}={format(value, spec)}")
    return " ".join(parts)


def run(args: argparse.Namespace) -> int:
    limit = _limit(args.limit)
    if args.lab:
        return _run_lab(args, limit)
    lab_only_options(args)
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


def _run_lab(args: argparse.Namespace, limit: int) -> int:
    """``history --lab``: the lab's runs across benches (``--bench``: one)."""
    from app.lab.queries import check_bench_text, lab_history
    from app.lab.settings import url_without_secrets

    bench = None if args.bench is None else check_bench_text(args.bench)
    with lab_connection(args.config) as (conn, lab):
        rows = lab_history(conn, limit, bench, lab=lab)
    if args.json:
        print(json.dumps({"runs": rows}, indent=2, ensure_ascii=False))
        return 0
    where = url_without_secrets(lab.database_url)
    if not rows:
        print(_("no runs yet in the lab {lab}").format(lab=where))
        return 0
    table = Table(title=_("Runs in the lab {lab}").format(lab=where))
    table.add_column(pgettext("history column", "bench"), overflow="fold")
    table.add_column(pgettext("history column", "run"), no_wrap=True,
                     min_width=max(len(r["id"]) for r in rows))
    for col in (pgettext("history column", "procedure"),
                pgettext("history column", "started (UTC)"),
                pgettext("history column", "status"), pgettext("history column", "operator"),
                pgettext("history column", "material"), pgettext("history column", "result"),
                pgettext("history column", "headline")):
        table.add_column(col, overflow="fold")
    for r in rows:
        verdict = "–" if r["passed"] is None else (_("passed") if r["passed"] else
                                                   _("not passed"))
        table.add_row(*(Text(str(x)) for x in (
            r["bench"], r["id"], r["kind"], r["started_at"], r["status"], r["operator"] or "",
            r["material"] or "", verdict, _headline(r))))
    Console().print(table)
    return 0
