"""``fertibench reproduce``: both papers' headline tables and figures beside ours.

Writes one self-contained report (``--out FILE``; HTML with inline SVG figures, or
``--format md``): for each paper table the paper's value, ours on the paper's model,
ours on the simulated bench and the explanation of the difference; an SVG per figure.
Granular rig: the paper's model is control.granular at the PLC's 100 ms on an ideal
sensor; the simulated bench is the sensor-faithful Hall loop (control.hall_sim, the
compiled kernel that replays the engine) running the engine's predictive controller.
Liquid rig: control.liquid_loop at 0.1 s, tau = 6 s (L1) for the bench and the rig's
tables, tau = 11 s only for the paper's own simulation (Table 1); the fair baseline
(positional PID) beside the paper's incremental one.

``--engine`` adds the granular paper's controllers *through the engine* on the simulated
bench (``fertibench compare-bench``: the start-gain PID, G Table 2 as printed and the
predictive schedule, steps from rest to 50, 35, 19, 6.5 r/min, metrics on the
simulator's truth), the column the Hall kernel cannot give for the paper's own gains;
it adds the engine run's ~10 s and is recorded in a temporary bench store.

Deterministic: the same ``--seed`` gives the same bytes (``--engine``'s table is the
engine's, deterministic on the stepped clock for a given simulator seed). The searches run at the
papers' budgets (GA 50 x 200, PSO 10 x 50, bat algorithm 50 x 1000, twice): 12-16 s on
a 2-CPU machine with numba's compiled kernels cached, about 40 s the first time (when
they compile); the command prints its own run time.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from app.commands._args import plain_help, whole
from app.i18n import _
from app.reports.reproduce import Reproduction, render_html, render_md
from control.text import Msg

FORMATS = ("html", "md")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="the papers' tables and figures beside ours",
                       description=plain_help(__doc__.split("\n\n", 1)[1]),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", metavar="FILE", required=True, help="report file to write")
    p.add_argument("--format", choices=FORMATS, default=None,
                   help="html (default; md when FILE ends in .md) or md")
    p.add_argument("--seed", type=whole(0, 2**32 - 1), default=0,
                   help="seed of every search and random draw (default 0)")
    p.add_argument("--engine", action="store_true",
                   help="also run the granular paper's controllers through the engine on "
                        "the simulated bench (compare-bench, ~10 s)")
    p.set_defaults(func=run)


def build(seed: int, *, ba_iterations: int = 1000) -> Reproduction:
    """Both papers' sections for ``seed`` (the work of the command); ``ba_iterations``
    the bat algorithm's budget (the paper's 1000; lower only for quick checks)."""
    from app.reports import paper_granular, paper_liquid

    g, g_facts, g_budgets = paper_granular.section(seed)
    li, l_facts, l_budgets = paper_liquid.section(seed, ba_iterations=ba_iterations)
    return Reproduction(seed, [g, li], [*g_budgets, *l_budgets], {**g_facts, **l_facts})


def engine_rows() -> list[dict]:
    """``fertibench compare-bench --json``'s rows on the default simulated granular
    bench, run in a temporary bench store (data and runtime directories)."""
    import json
    import os
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory(prefix="fb-reproduce-") as tmp:
        env = {**os.environ, "FERTIBENCH_DATA_DIR": str(Path(tmp) / "data"),
               "FERTIBENCH_RUNTIME_DIR": str(Path(tmp) / "run")}
        done = subprocess.run([sys.executable, "-m", "app.cli", "compare-bench", "--json"],
                              env=env, capture_output=True, text=True, check=False)
    if done.returncode not in (0, 1):  # 1: a controller failed a case, still rows
        raise ValueError(Msg("--engine: compare-bench failed: {stderr}",
                             stderr=done.stderr.strip()[-300:]))
    return list(json.loads(done.stdout)["rows"])


def with_engine_table(rep: Reproduction, rows: list[dict]) -> Reproduction:
    """``rep`` with the engine's table appended to the granular section."""
    from dataclasses import replace

    from app.reports.paper_engine import engine_table

    sections = [replace(s, tables=[*s.tables, engine_table(rows)]) if s.id == "granular"
                else s for s in rep.sections]
    return replace(rep, sections=sections)


def check_out(path: str) -> tuple[Path, bool]:
    """The output path, refused with a clear message before any work is done: it must
    be a file in an existing directory that we may write (opened for appending, so an
    existing report is not truncated yet). Returns the path and whether it existed."""
    out = Path(path)
    if out.is_dir():
        raise ValueError(Msg("--out {path}: is a directory, give a file name", path=path))
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(Msg("--out {path}: directory {parent} does not exist",
                             path=path, parent=parent))
    existed = out.exists()
    try:
        with out.open("a", encoding="utf-8"):
            pass
    except OSError as exc:
        raise ValueError(Msg("--out {path}: cannot write ({reason})",
                             path=path, reason=exc.strerror or exc)) from None
    return out, existed


def run(args: argparse.Namespace) -> int:
    out, existed = check_out(args.out)
    fmt = args.format or ("md" if out.suffix.lower() == ".md" else "html")
    start = time.perf_counter()
    try:
        rep = build(args.seed)
        if args.engine:
            rep = with_engine_table(rep, engine_rows())
    except BaseException:
        if not existed:
            out.unlink(missing_ok=True)  # no empty report left behind
        raise
    text = render_md(rep) if fmt == "md" else render_html(rep)
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ValueError(Msg("--out {out}: {reason}", out=args.out,
                             reason=exc.strerror or exc)) from None
    tables = sum(len(s.tables) for s in rep.sections)
    figures = sum(len(s.figures) for s in rep.sections)
    print(_("wrote {out} ({fmt}, {tables} tables, {figures} figures, seed {seed}) in "
            "{elapsed_s:.1f} s").format(out=out, fmt=fmt, tables=tables, figures=figures,
                                        seed=args.seed,
                                        elapsed_s=time.perf_counter() - start))
    return 0
