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

Deterministic: the same ``--seed`` gives the same bytes. The searches run at the
papers' budgets (GA 50 x 200, PSO 10 x 50, bat algorithm 50 x 1000, twice): 12-16 s on
a 2-CPU machine with numba's compiled kernels cached, about 40 s the first time (when
they compile); the command prints its own run time.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from app.commands._args import plain_help, whole
from app.reports.reproduce import Reproduction, render_html, render_md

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
    p.set_defaults(func=run)


def build(seed: int, *, ba_iterations: int = 1000) -> Reproduction:
    """Both papers' sections for ``seed`` (the work of the command); ``ba_iterations``
    the bat algorithm's budget (the paper's 1000; lower only for quick checks)."""
    from app.reports import paper_granular, paper_liquid

    g, g_facts, g_budgets = paper_granular.section(seed)
    li, l_facts, l_budgets = paper_liquid.section(seed, ba_iterations=ba_iterations)
    return Reproduction(seed, [g, li], [*g_budgets, *l_budgets], {**g_facts, **l_facts})


def check_out(path: str) -> tuple[Path, bool]:
    """The output path, refused with a clear message before any work is done: it must
    be a file in an existing directory that we may write (opened for appending, so an
    existing report is not truncated yet). Returns the path and whether it existed."""
    out = Path(path)
    if out.is_dir():
        raise ValueError(f"--out {path}: is a directory, give a file name")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"--out {path}: directory {parent} does not exist")
    existed = out.exists()
    try:
        with out.open("a", encoding="utf-8"):
            pass
    except OSError as exc:
        raise ValueError(f"--out {path}: cannot write ({exc.strerror or exc})") from None
    return out, existed


def run(args: argparse.Namespace) -> int:
    out, existed = check_out(args.out)
    fmt = args.format or ("md" if out.suffix.lower() == ".md" else "html")
    start = time.perf_counter()
    try:
        rep = build(args.seed)
    except BaseException:
        if not existed:
            out.unlink(missing_ok=True)  # no empty report left behind
        raise
    text = render_md(rep) if fmt == "md" else render_html(rep)
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"--out {args.out}: {exc.strerror or exc}") from None
    tables = sum(len(s.tables) for s in rep.sections)
    figures = sum(len(s.figures) for s in rep.sections)
    print(f"wrote {out} ({fmt}, {tables} tables, {figures} figures, seed {args.seed}) in "
          f"{time.perf_counter() - start:.1f} s")
    return 0
