"""``fertibench procedure NAME``: run a bench procedure headless through the engine.

On the simulated bench the engine this command starts runs as fast as possible
(``--time-scale max`` unless given), and the simulated scale supplies the weights. On
a real bench the weights come from the configured scale (``--scale``) or a CSV of typed
weights (``--weights FILE``: columns ``point_key,repetition,weighed_g`` or just
``weighed_g`` in catch order; UTF-8, a BOM allowed; a decimal point, never a comma).
A file weight above 5 x the catch's expected mass (a g/kg slip, a wrong line) is
refused, and the run aborted, unless ``--allow-implausible`` is given; one within that
bound but beyond the procedure's ±50 % still needs ``--yes``. Operator steps a headless
run cannot do (place a container, set a gate by hand) need ``--yes``; a fit that fails its checks is saved only
with ``--override-reason``; a new calibration becomes live only with ``--activate``.
An engine this command had to start is stopped again at the end; one it attached to
keeps running.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from app import config as config_mod
from app.commands._args import field_less, plain_help, time_scale, whole
from app.commands._headless import PLAUSIBLE_FACTOR, Responder, run_headless
from app.i18n import render
from control.text import Msg

NAMES = ("calibrate-speed", "calibrate-discharge", "flowmeter-accuracy", "constant-speed",
         "identify")
WEIGHT_COLUMNS = ("point_key", "repetition", "weighed_g")
#: Heaviest weight a weights file may hold [g]: 100 kg, more than any catch container.
MAX_WEIGHT_G = 100_000.0
_DECIMAL_COMMA = re.compile(r"^\s*[-+]?\d*,\d+\s*$")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("procedure", help="run a bench procedure headless",
                       description=plain_help(__doc__.split("\n\n")[1]))
    p.add_argument("name", choices=NAMES)
    p.add_argument("--config", help="bench config TOML (default: embedded simulated bench)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--weights", help="CSV of typed weights (point_key,repetition,weighed_g)")
    src.add_argument("--scale", action="store_true", help="weigh on the configured scale "
                     "(the default when one is configured)")
    p.add_argument("--repetitions", type=whole(1, 100), help="repetitions per point "
                   "(constant-speed, flowmeter-accuracy), 1-100")
    p.add_argument("--options", help="JSON object of further procedure options")
    p.add_argument("--resume", metavar="RUN_ID", help="continue an aborted run")
    p.add_argument("--time-scale", default=None, type=time_scale,
                   help="when this command starts the engine on the simulated bench: X "
                        "(0.1-10) or 'max' (default there: max)")
    p.add_argument("--operator", type=_person("--operator"), help="who runs the test "
                   "(recorded with the run and in its report; default: the last one "
                   "recorded, else [bench] operator)")
    p.add_argument("--material", type=_person("--material"), help="the fertilizer tested "
                   "(default: the last one recorded, else [bench] material)")
    p.add_argument("--yes", action="store_true", help="confirm operator prompts")
    p.add_argument("--allow-implausible", action="store_true",
                   help=f"--weights: accept a weight above {PLAUSIBLE_FACTOR:g} x the "
                        "expected catch mass (still to be confirmed with --yes)")
    p.add_argument("--override-reason", help="save a calibration that fails its checks")
    p.add_argument("--activate", action="store_true", help="make a new calibration live")
    p.add_argument("--json", action="store_true", help="print run_id and the summary as JSON")
    p.set_defaults(func=run_procedure)


def _person(option: str):
    """argparse type of ``--operator``/``--material`` (engine's rule, named)."""
    from app.engine._checks import person_text

    def parse(text: str) -> str:
        try:
            return person_text(option, text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(field_less(exc, option)) from None
    return parse


def _weight(text: str, where: str) -> float:
    """``weighed_g`` of one line: a finite number in (0, MAX_WEIGHT_G] g."""
    if "," in text:  # quoted "60,5": a decimal comma, or 1,234 -- refused, not guessed
        raise ValueError(Msg("{where}: {text!r} is not a number (use a decimal point)",
                             where=where, text=text.strip()))
    def refused(value: str) -> ValueError:
        return ValueError(Msg("{where}: weighed_g must be a number within (0, {max_g:g}] g, "
                              "got {value!r}", where=where, max_g=MAX_WEIGHT_G, value=value))

    try:
        mass = float(text)
    except ValueError:
        raise refused(text) from None
    if not (math.isfinite(mass) and 0.0 < mass <= MAX_WEIGHT_G):
        raise refused(text.strip())
    return mass


def parse_weights(text: str, source: str = "--weights") -> list[dict[str, Any]]:
    """Typed weights from CSV text (module docstring); ``ValueError`` naming ``source``,
    the line number (blank lines count) and the column."""
    lines = [(n, line) for n, line in enumerate(text.removeprefix("\ufeff").splitlines(),
                                                start=1) if line.strip()]
    if not lines:
        raise ValueError(Msg("{source}: empty; it needs a header with a weighed_g column",
                             source=source))
    header = [h.strip() for h in next(csv.reader([lines[0][1]]))]
    if "weighed_g" not in header:
        raise ValueError(Msg("{source}: line {line}: needs a header with a weighed_g column, "
                             "got {header!r}",
                             source=source, line=lines[0][0], header=lines[0][1].strip()))
    for name in header:
        if name not in WEIGHT_COLUMNS or header.count(name) > 1:
            raise ValueError(Msg("{source}: line {line}: column {name!r} is unknown or "
                                 "repeated; allowed once each: {allowed}",
                                 source=source, line=lines[0][0], name=name,
                                 allowed=', '.join(WEIGHT_COLUMNS)))
    col = header.index("weighed_g")
    out = []
    for n, line in lines[1:]:
        where = Msg("{source}: line {line}", source=source, line=n)
        fields = next(csv.reader([line]))
        if len(fields) != len(header):
            # 60,5 under a weighed_g header: a decimal comma split the number in two
            joined = ",".join(fields[col:col + 1 + len(fields) - len(header)])
            if len(fields) > len(header) and _DECIMAL_COMMA.match(joined):
                raise ValueError(Msg("{where}: {text!r} is not a number (use a decimal point)",
                                     where=where, text=joined.strip()))
            raise ValueError(Msg("{where}: {fields} field(s), the header has {columns} "
                                 "({header})",
                                 where=where, fields=len(fields), columns=len(header),
                                 header=','.join(header)))
        row = dict(zip(header, (f.strip() for f in fields), strict=True))
        rep_text = row.get("repetition") or None
        rep: int | None = None
        if rep_text is not None:
            if not (rep_text.isdigit() and 1 <= int(rep_text) <= 100):
                raise ValueError(Msg("{where}: repetition must be a whole number within [1, "
                                     "100], got {rep_text!r}",
                                     where=where, rep_text=rep_text))
            rep = int(rep_text)
        out.append({"point_key": row.get("point_key") or None, "repetition": rep,
                    "weighed_g": _weight(fields[col], where), "line": n})
    return out


def read_weights(path: str) -> list[dict[str, Any]]:
    """Typed weights from the CSV file ``path`` (:func:`parse_weights`)."""
    return parse_weights(config_mod.read_input_file(path, "--weights"), f"--weights {path}")


def run_procedure(args: argparse.Namespace) -> int:
    from app.engine.store import Store
    from app.reports import default_store_path

    cfg = config_mod.load(args.config)
    options = parse_options(args.options)
    if args.repetitions is not None:
        options["repetitions"] = args.repetitions
    weights = read_weights(args.weights) if args.weights else None
    if weights is not None:
        options["use_scale"] = False  # the file's weights, not the scale's
    # Bad options or run id are refused here, before an engine is started for nothing.
    if args.resume:
        _check_resume(args, default_store_path())
    else:
        from app.engine.procedures import options_for

        options_for(args.name, options)
    responder = Responder(args, weights)

    def start(offered: dict[str, Any]) -> dict[str, Any]:
        if args.resume:
            return {"resume_run_id": args.resume}
        # given, else what the engine offers (the last recorded, the config's)
        return {"procedure": args.name, "options": options,
                "operator": args.operator if args.operator is not None
                else offered.get("operator_default", ""),
                "material": args.material if args.material is not None
                else offered.get("material_default", "")}

    run_id = run_headless(cfg, args.config, args.time_scale, start, responder,
                          quiet=args.json)
    if responder.refused:  # the run was aborted before the bad weight was sent
        raise ValueError(Msg("{problem} (run {run_id} aborted)",
                             problem=responder.problem, run_id=run_id))
    store = Store(default_store_path())
    try:
        result = store.result(run_id)
        run = store.run(run_id)
    finally:
        store.close()
    summary = result.summary if result is not None else {}
    out = {"run_id": run_id, "status": run.status, **summary}
    if responder.problem:
        out["problem"] = responder.problem
    if args.json:
        print(json.dumps(out, indent=2, default=str))
    else:
        _print(out)
    return 0 if run.status == "completed" and summary.get("passed", True) else 1


def parse_options(text: str | None) -> dict[str, Any]:
    """``--options``: a JSON object whose numbers are finite."""
    from app.engine.ipc_protocol import non_finite_arg

    if not text:
        return {}
    try:
        options = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(Msg("--options: not valid JSON ({msg} at column {colno})",
                             msg=exc.msg, colno=exc.colno)) \
            from None
    if not isinstance(options, dict):
        raise ValueError(Msg("--options must be a JSON object"))
    found = non_finite_arg(options)
    if found is not None:
        raise ValueError(Msg("--options: {name} must be a finite number, got {value!r}",
                             name=found[0], value=found[1]))
    return options


def _check_resume(args: argparse.Namespace, store_path: Path) -> None:
    """``--resume RUN_ID`` names a run of procedure ``args.name`` in the bench's store."""
    from app.engine.store import NotFound, Store

    with Store(store_path) as store:
        try:
            run = store.run(args.resume)
        except NotFound:
            raise ValueError(Msg("--resume: unknown run id {resume!r} (fertibench history "
                                 "lists the runs)",
                                 resume=args.resume)) from None
    if run.kind != args.name:
        raise ValueError(Msg("--resume: run {resume!r} is a {kind} run, not {name}",
                             resume=args.resume, kind=run.kind, name=args.name))


def _print(out: dict) -> None:
    table = Table(title=f"{out['run_id']} ({out['status']})")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for key, value in out.items():
        if key in ("run_id", "status") or isinstance(value, list | dict):
            continue
        table.add_row(key, f"{value:.4g}" if isinstance(value, float) else render(value))
    Console().print(table)
    points = out.get("points")
    if points:
        pt = Table(title="points")
        for col in points[0]:
            pt.add_column(col, justify="right")
        for p in points:
            pt.add_row(*(f"{v:.4g}" if isinstance(v, float) else str(v) for v in p.values()))
        Console().print(pt)
