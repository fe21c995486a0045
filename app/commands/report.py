"""``fertibench report``: render a procedure run's report (html, md, csv, json).

Reads the run, its points and result from the bench database
(``app.reports.default_store_path()``) and, when the run's cycle log still exists, its
traces for the flow-vs-time plots. ``--from-log FILE`` renders from a cycle log alone
(no database needed; RUN_ID may then be omitted, and must match the log if given).
Output goes to stdout or ``--out FILE``; the report is deterministic.

HTML and Markdown are rendered in the language of ``--lang en|zh`` (anywhere on the
line: ``fertibench report RUN --lang zh``), else the config's ``[ui] language``, else
the environment's, and say which; render the same run again with the other ``--lang``
for the other language. CSV and JSON keep their English machine headers.

``--lab`` renders the lab database's copy of the run instead (``[lab]`` of ``--config
FILE``; ``--bench NAME`` when the run id is on several benches): the same report as on
its bench, without the traces (the cycle log stays on the bench). Its "Bench" row is the
bench the run's meta names, else the lab's name of the bench it came from.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from app.commands._args import plain_help
from app.commands._lab import add_lab_options, lab_connection, lab_only_options
from app.engine.recorder import read_cycle_log
from app.engine.store import NotFound, Store
from app.reports import FORMATS, default_store_path, render, render_from_log
from app.reports.fromlog import report_inputs_from_log
from control.text import Msg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="render a procedure run's report (html/md/csv/json)",
                       description=plain_help(__doc__.split("\n\n", 1)[1]),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_id", nargs="?", metavar="RUN_ID", help="the run to report on")
    p.add_argument("--format", default="html", help=f"one of {', '.join(FORMATS)} (html)")
    p.add_argument("--out", metavar="FILE", help="write to FILE instead of stdout")
    p.add_argument("--from-log", metavar="FILE", help="render from this cycle log alone")
    add_lab_options(p)
    p.set_defaults(func=run)


def _from_store(run_id: str, fmt: str) -> str:
    path = default_store_path()
    if not path.exists():
        raise ValueError(Msg("no bench database at {path}; run a procedure first (or set "
                             "FERTIBENCH_DATA_DIR)",
                             path=path))
    with Store(path) as store:
        try:
            run_rec = store.run(run_id)
        except NotFound:
            raise ValueError(Msg("RUN_ID {run_id!r}: no such run in {path} (see fertibench "
                                 "history)",
                                 run_id=run_id, path=path)) from None
        points, result = store.points(run_id), store.result(run_id)
    log = None
    if run_rec.log_path and Path(run_rec.log_path).is_file():
        log = read_cycle_log(run_rec.log_path)
    return render(run_rec, points, result, log, fmt)


def _from_lab(args: argparse.Namespace, fmt: str) -> str:
    """The lab's copy of the run (no cycle log: the report without the traces)."""
    from app.lab.queries import check_bench_text, lab_run

    bench = None if args.bench is None else check_bench_text(args.bench)
    with lab_connection(args.config) as (conn, lab):
        found = lab_run(conn, args.run_id, bench, lab=lab)
    run_rec = found.run
    meta = run_rec.meta if isinstance(run_rec.meta, dict) else {}
    if not meta.get("bench"):  # a run recorded before its meta named the bench
        run_rec = replace(run_rec, meta={**meta, "bench": found.bench})
    return render(run_rec, found.points, found.result, None, fmt)


def run(args: argparse.Namespace) -> int:
    fmt = args.format
    if fmt not in FORMATS:
        raise ValueError(Msg("--format must be one of {formats}, got {fmt!r}",
                             formats=', '.join(FORMATS), fmt=fmt))
    if args.lab:
        if args.from_log:
            raise ValueError(Msg("--from-log and --lab exclude each other: a report comes "
                                 "from a cycle log or from the lab database"))
        if args.run_id is None:
            raise ValueError(Msg("RUN_ID is required with --lab"))
        text = _from_lab(args, fmt)
    elif args.from_log:
        lab_only_options(args)
        log = Path(args.from_log)
        if not log.is_file():
            raise ValueError(Msg("--from-log: no such file {log}", log=log))
        if args.run_id is not None:
            logged = report_inputs_from_log(log)[0]["id"]
            if logged != args.run_id:
                raise ValueError(Msg("--from-log: {log} is the log of run {logged!r}, not "
                                     "{run_id!r}",
                                     log=log, logged=logged, run_id=args.run_id))
        text = render_from_log(log, fmt)
    elif args.run_id is None:
        raise ValueError(Msg("RUN_ID is required (or give --from-log FILE)"))
    else:
        lab_only_options(args)
        text = _from_store(args.run_id, fmt)
    if args.out:
        try:
            Path(args.out).write_text(text, encoding="utf-8")
        except OSError as exc:
            raise ValueError(Msg("--out: cannot write {out}: {strerror}",
                                 out=args.out, strerror=exc.strerror)) from None
    else:
        sys.stdout.write(text)
    return 0
