"""Reading a sequence file from disk: the TOML with its ``[[step]]`` tables and the speed
traces (CSV) its steps name, into the procedure options the engine runs
(:mod:`app.engine.procedures.sequence_steps` parses and checks the steps themselves).
The files are read on the client side (``fertibench sequence``, F5), so the options sent
to the engine carry the traces and a resumed run replays exactly what it started with.
"""

from __future__ import annotations

import csv
import math
import tomllib
from pathlib import Path
from typing import Any

from app.config import read_input_file
from app.engine.procedures.sequence_steps import MAX_TRACE_ROWS, parse_steps
from control.text import Msg

__all__ = ["load_sequence_file", "parse_trace_csv"]


def parse_trace_csv(text: str, source: str) -> dict[str, Any]:
    """A speed trace from CSV text: a header ``t_s,speed_kmh`` (that order or the other,
    nothing else), then one row per sample, decimal points; blank lines skipped. Returns
    the ``speed_trace`` table (bounds are checked by :func:`parse_steps`); ``ValueError``
    naming ``source`` and the line."""
    lines = [(n, line) for n, line in enumerate(text.removeprefix("\ufeff").splitlines(), 1)
             if line.strip()]
    if not lines:
        raise ValueError(Msg("{source}: empty; it needs a header t_s,speed_kmh", source=source))
    header = [h.strip() for h in next(csv.reader([lines[0][1]]))]
    if sorted(header) != ["speed_kmh", "t_s"]:
        raise ValueError(Msg("{source}: line {line}: the header must be t_s,speed_kmh, got "
                             "{header!r}",
                             source=source, line=lines[0][0], header=lines[0][1].strip()))
    cols: dict[str, list[float]] = {"t_s": [], "speed_kmh": []}
    if len(lines) - 1 > MAX_TRACE_ROWS:
        raise ValueError(Msg("{source}: {rows} rows, at most {max_rows}",
                             source=source, rows=len(lines) - 1, max_rows=MAX_TRACE_ROWS))
    for n, line in lines[1:]:
        fields = [f.strip() for f in next(csv.reader([line]))]
        if len(fields) != 2:
            raise ValueError(Msg("{source}: line {n}: {fields_len} field(s), the header has 2 "
                                 "(a decimal comma? use a decimal point)",
                                 source=source, n=n, fields_len=len(fields)))
        for name, text_value in zip(header, fields, strict=True):
            try:
                x = float(text_value)
            except ValueError:
                raise ValueError(Msg("{source}: line {n}: {name} must be a number, got "
                                     "{text_value!r}",
                                     source=source, n=n, name=name, text_value=text_value)) from None
            if not math.isfinite(x):
                raise ValueError(Msg("{source}: line {n}: {name} must be finite, got "
                                     "{text_value!r}",
                                     source=source, n=n, name=name, text_value=text_value))
            cols[name].append(x)
    if len(cols["t_s"]) < 2:
        raise ValueError(Msg("{source}: needs at least 2 rows after the header", source=source))
    return {"source": source, **cols}


def load_sequence_file(path: str | Path) -> dict[str, Any]:
    """The procedure options ``{source, steps}`` of the sequence file ``path`` (module
    doc): TOML with ``[[step]]`` tables only, speed traces read relative to the file.
    ``ValueError`` naming the file, the step and the key."""
    p = Path(path)
    text = read_input_file(p, "sequence")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(Msg("sequence: {p} is not valid TOML: {exc}", p=p, exc=exc)) from None
    unknown = sorted(set(data) - {"step"})
    if unknown:
        raise ValueError(Msg("sequence {p}: {key} is not allowed at the top level (only "
                             "[[step]] tables)",
                             p=p, key=unknown[0]))
    raw = data.get("step")
    if not isinstance(raw, list):
        raise ValueError(Msg("sequence {p}: needs [[step]] tables", p=p))
    steps = []
    for i, s in enumerate(raw, start=1):
        if isinstance(s, dict) and isinstance(s.get("speed_trace"), str):
            csv_path = p.parent / s["speed_trace"]
            what = Msg("sequence {p}: step {index}: speed_trace", p=str(p), index=i)
            s = {**s, "speed_trace": parse_trace_csv(read_input_file(csv_path, what),
                                                     s["speed_trace"])}
        steps.append(s)
    options = {"source": p.name, "steps": steps}
    try:
        parse_steps(steps)
    except ValueError as exc:
        raise ValueError(Msg("sequence {p}: {exc}", p=p, exc=exc)) from None
    return options
