"""``fertibench history``: past runs and their results, newest first.

Reads the bench database (``app.reports.default_store_path()``). The table shows the run
id, procedure, start time (UTC), status, operator, material, verdict and the headline
figures of the result, in the language of ``--lang``; on a terminal too narrow for all of
them readably (80 columns), the run id (never cut: ``fertibench report`` takes it) with
the headline figures below it, the status and the verdict (the procedure and the start
time are in the id). ``--json`` prints ``{"runs": [{id, kind, rig, started_at,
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

from rich.cells import cell_len
from rich.console import Console, Group
from rich.padding import Padding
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


#: Width in cells below which a wrapping column (bench, operator, material) is no longer
#: readable: the full layout is used only when every such column keeps at least this.
READABLE_CELLS = 10
#: Cells a bordered table spends per column (two of padding, one of border) and once.
_PER_COLUMN, _ONCE = 3, 1


def _started(value: Any) -> str:
    """A stored start time (ISO UTC) as ``2026-12-18 06:53:34`` (the header says UTC)."""
    text = "" if value is None else str(value)
    if len(text) >= 19 and text[10] == "T":
        return f"{text[:10]} {text[11:19]}"
    return text


def _verdict(row: dict[str, Any]) -> str:
    return "–" if row["passed"] is None else (_("passed") if row["passed"] else
                                              _("not passed"))


def _readable(texts: list[str]) -> int:
    """The least width a wrapping column of ``texts`` may get: its widest word, at
    least :data:`READABLE_CELLS` (or its whole width when that is smaller)."""
    widest = max((cell_len(t) for t in texts), default=0)
    longest_word = max((cell_len(w) for t in texts for w in t.split()), default=0)
    return max(min(widest, READABLE_CELLS), longest_word)


def _headers() -> dict[str, str]:
    """The columns' headers in the current language, by their English name."""
    return {"bench": pgettext("history column", "bench"),
            "run": pgettext("history column", "run"),
            "procedure": pgettext("history column", "procedure"),
            "started (UTC)": pgettext("history column", "started (UTC)"),
            "status": pgettext("history column", "status"),
            "operator": pgettext("history column", "operator"),
            "material": pgettext("history column", "material"),
            "result": pgettext("history column", "result"),
            "headline": pgettext("history column", "headline")}


def _fit(naturals: list[int], floors: list[int], room: int) -> list[int]:
    """Widths of the wrapping columns in ``room`` cells: their natural widths, the widest
    narrowed first, none below its floor (``sum(floors) <= room``)."""
    widths = list(naturals)
    while sum(widths) > room:
        i = max((k for k in range(len(widths)) if widths[k] > floors[k]),
                key=lambda k: widths[k])
        widths[i] -= 1
    return widths


def runs_table(rows: list[dict[str, Any]], title: str, width: int, *,
               lab: bool = False) -> Table:
    """The history's table for a terminal ``width`` cells wide: every field in its own
    column when they all fit readably (the run id whole, each wrapping column at least
    :func:`_readable`), else the compact layout (run id with the headline figures below
    it, bench, status, result: the procedure and the start time are in the run id).
    Headers, status, procedure and verdict are in the current language; cells are
    :class:`~rich.text.Text` (a material such as ``[bold]`` is shown as typed)."""
    from app.reports.words import word
    from app.tui.procedures.options import procedure_title

    headers = _headers()

    def col(name: str) -> str:
        return headers[name]

    table = Table(title=title)
    ids = [r["id"] for r in rows]
    id_width = max(cell_len(col("run")), *(cell_len(i) for i in ids))
    status = [str(word(r["status"])) for r in rows]
    verdict = [_verdict(r) for r in rows]
    benches = [str(r.get("bench") or "") for r in rows] if lab else []
    kinds = [procedure_title(r["kind"]) for r in rows]
    started = [_started(r["started_at"]) for r in rows]
    people = [[r["operator"] or "" for r in rows], [r["material"] or "" for r in rows]]
    headlines = [_headline(r) for r in rows]

    def natural(header: str, texts: list[str]) -> int:
        return max(cell_len(header), *(cell_len(t) for t in texts))

    fixed = [natural(col(c), t) for c, t in (("run", ids), ("procedure", kinds),
                                             ("started (UTC)", started), ("status", status),
                                             ("result", verdict))]
    wrapped = ((("bench", benches),) if lab else ()) + (
        ("operator", people[0]), ("material", people[1]), ("headline", headlines))
    floors = [max(cell_len(col(c)), _readable(t)) for c, t in wrapped]
    naturals = [natural(col(c), t) for c, t in wrapped]
    room = width - sum(fixed) - _PER_COLUMN * (len(fixed) + len(wrapped)) - _ONCE
    if sum(floors) <= room:
        widths = dict(zip((c for c, __ in wrapped), _fit(naturals, floors, room),
                          strict=True))
        if lab:
            table.add_column(col("bench"), overflow="fold", width=widths["bench"])
        # The run id is never cut (it is what `fertibench report` takes).
        table.add_column(col("run"), no_wrap=True, min_width=id_width)
        for name in ("procedure", "started (UTC)", "status"):
            table.add_column(col(name), no_wrap=True)
        for name in ("operator", "material"):
            table.add_column(col(name), overflow="fold", width=widths[name])
        table.add_column(col("result"), no_wrap=True)
        table.add_column(col("headline"), overflow="fold", width=widths["headline"])
        for i in range(len(rows)):
            cells = [ids[i], kinds[i], started[i], status[i], people[0][i], people[1][i],
                     verdict[i], headlines[i]]
            table.add_row(*(Text(c) for c in ([benches[i]] if lab else []) + cells))
        return table
    # Compact: the headline figures wrap below the run id, indented by 2, in a column as
    # wide as the longest id or figure, wider up to the whole headline where there is room.
    others = ([floors[0]] if lab else []) + [fixed[3], fixed[4]]  # bench, status, result
    room = width - sum(others) - _PER_COLUMN * (1 + len(others)) - _ONCE
    longest = max((cell_len(h) for h in headlines), default=0)
    table.add_column(Text(f"{col('run')}\n  {col('headline')}"), no_wrap=True,
                     width=max(id_width, cell_len(col("headline")) + 2,
                               _readable(headlines) + 2, min(room, longest + 2)))
    if lab:
        table.add_column(col("bench"), overflow="fold")
    table.add_column(col("status"), no_wrap=True)
    table.add_column(col("result"), no_wrap=True)
    for i in range(len(rows)):
        first = Group(Text(ids[i]), Padding(Text(headlines[i], no_wrap=False, overflow="fold"),
                                            (0, 0, 0, 2))) if headlines[i] else Text(ids[i])
        table.add_row(first, *(Text(c) for c in ([benches[i]] if lab else []) +
                               [status[i], verdict[i]]))
    return table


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
        print(_("no runs yet in {path}").format(path=path))
        return 0
    console = Console()
    console.print(runs_table(rows, _("Runs in {path}").format(path=path), console.width))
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
    console = Console()
    console.print(runs_table(rows, _("Runs in the lab {lab}").format(lab=where),
                             console.width, lab=True))
    return 0
