"""Per-run CSV log of every control cycle, and its reader.

File layout (UTF-8, ``\\n`` line ends)::

    # fertibench cycle log v1 (floats: shortest round-trip repr; booleans 0/1; empty = none)
    # run_id: "R-0001"                      <- one line per meta key, value as JSON
    # started_at: "2025-03-01T08:00:00+00:00"
    # config_hash: "9f2c..."
    # calibration_version: 4
    # seed: 7
    # column: t_s | s | float | cycle start since run start
    # column: speed_rpm | rpm | float | measured meter shaft speed
    t_s,speed_rpm
    0.0,12.5

Value formatting (decision): floats are written with ``repr`` of the Python float, the
shortest text that parses back to the identical double, so a report re-rendered from the
log shows exactly what the live run computed (``nan``/``inf``/``-inf`` allowed); ints in
decimal; booleans ``1``/``0``; ``None`` as an empty field (an empty string in a ``str``
column therefore reads back as ``None``). Text is quoted by the ``csv`` module, so commas,
quotes, line breaks and any Unicode survive.

Durability: rows are buffered in memory and written out as whole lines, then the file is
flushed (``os.fsync`` too when ``fsync=True``) once ``flush_interval_s`` of the injected
clock has passed since the last flush, and on ``close``. A crash therefore loses at most
the rows of the last unflushed interval; ``read_cycle_log`` drops a torn final line.

Compression: a path ending in ``.gz`` is written gzip-compressed (the engine's session
log, which holds every cycle of the engine's life, is; a 54-catch test's rows shrink
about tenfold). Each flush is a zlib sync flush, so everything flushed is readable even
if the process dies before the gzip trailer is written; ``read_cycle_log`` reads such a
file up to its last complete line.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import os
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any, Literal

from app.engine._checks import identifier, positive, text
from control.text import Msg

__all__ = ["REQUIRED_META", "Column", "CycleRecorder", "read_cycle_log"]

MAGIC = "# fertibench cycle log v1"
_MAGIC_LINE = f"{MAGIC} (floats: shortest round-trip repr; booleans 0/1; empty = none)"
REQUIRED_META = ("started_at", "config_hash", "calibration_version", "seed")
"""Meta keys every log documents (``run_id`` is a constructor argument)."""
ColumnKind = Literal["float", "int", "bool", "str"]
_KINDS = ("float", "int", "bool", "str")


@dataclass(frozen=True, slots=True)
class Column:
    """One logged quantity: ``name`` (CSV header, unit in the name, e.g. ``speed_rpm``),
    ``unit`` (``"1"`` for dimensionless), ``description`` (meaning, one line) and ``kind``
    (how values are formatted and parsed back)."""

    name: str
    unit: str
    description: str
    kind: ColumnKind = "float"

    def __post_init__(self) -> None:
        identifier("Column.name", self.name)
        text(f"Column {self.name!r} unit", self.unit)
        text(f"Column {self.name!r} description", self.description)
        if "|" in self.unit:
            raise ValueError(Msg("Column {name!r} unit must not contain '|', got {unit!r}",
                                 name=self.name, unit=self.unit))
        if self.kind not in _KINDS:
            raise ValueError(Msg("Column {name!r} kind must be one of {_KINDS}, got {kind!r}",
                                 name=self.name, _KINDS=_KINDS, kind=self.kind))


def _format(column: Column, value: Any) -> str:
    if value is None:
        return ""
    kind = column.kind
    # numpy scalars: .item() gives the Python value (repr(np.float64) is "np.float64(..)").
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(Msg("column {name!r} expects a number, got {value!r}",
                                 name=column.name, value=value))
        return repr(float(value))
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return str(int(value))
            raise ValueError(Msg("column {name!r} expects a whole number, got {value!r}",
                                 name=column.name, value=value))
        return str(value)
    if kind == "bool":
        if value is True or value is False or (isinstance(value, int) and value in (0, 1)):
            return "1" if value else "0"
        raise ValueError(Msg("column {name!r} expects a boolean, got {value!r}",
                             name=column.name, value=value))
    if not isinstance(value, str):
        raise ValueError(Msg("column {name!r} expects a string, got {value!r}",
                             name=column.name, value=value))
    return value


def _parse(column: Column, field: str, line_no: int) -> Any:
    if field == "":
        return None
    try:
        if column.kind == "float":
            return float(field)
        if column.kind == "int":
            return int(field)
        if column.kind == "bool":
            if field not in ("0", "1"):
                raise ValueError(Msg("not 0 or 1"))
            return field == "1"
    except ValueError:
        raise ValueError(Msg("line {line_no}: column {name!r} ({kind}) cannot parse {field!r}",
                             line_no=line_no, name=column.name, kind=column.kind, field=field)) from None
    return field


def _check_started_at(value: Any) -> None:
    try:
        stamp = datetime.fromisoformat(value) if isinstance(value, str) else None
    except ValueError:
        stamp = None
    if stamp is None or stamp.utcoffset() != timedelta(0):
        raise ValueError(Msg("meta started_at must be an ISO 8601 UTC time such as "
                             "'2025-03-01T08:00:00+00:00', got {value!r}",
                             value=value))


class CycleRecorder:
    """Writes one CSV row per control cycle to a new file at ``path``.

    ``columns``: the ``Column`` list (order = CSV order). ``run_id``: the run's id.
    ``meta``: must hold ``started_at`` (ISO UTC string), ``config_hash``,
    ``calibration_version`` and ``seed``; extra keys are documented too (JSON values).
    ``now_s``: the clock consulted for the flush interval, in seconds (the only time read).
    ``flush_interval_s``: maximum seconds of ``now_s`` time between flushes.
    ``fsync``: also ``os.fsync`` on every flush (survives power loss, costs a disk sync).
    The file must not exist yet (a run log is never overwritten). Not thread-safe.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        columns: Sequence[Column],
        run_id: str,
        meta: Mapping[str, Any],
        *,
        now_s: Callable[[], float] = time.monotonic,
        flush_interval_s: float = 1.0,
        fsync: bool = False,
    ) -> None:
        self.path = Path(path)
        self.columns = list(columns)
        if not self.columns:
            raise ValueError(Msg("columns must list at least one Column"))
        for i, col in enumerate(self.columns):
            if not isinstance(col, Column):
                raise ValueError(Msg("columns[{i}] must be a Column, got {col!r}", i=i, col=col))
        names = [c.name for c in self.columns]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(Msg("columns has duplicate names: {names}",
                                 names=', '.join(duplicates)))
        self.run_id = text("run_id", run_id)
        self.meta = self._check_meta(meta)
        if not callable(now_s):
            raise ValueError(Msg("now_s must be a callable returning seconds, got {now_s!r}",
                                 now_s=now_s))
        self._now_s = now_s
        self.flush_interval_s = positive("flush_interval_s", flush_interval_s)
        self.fsync = bool(fsync)
        self._index = {name: i for i, name in enumerate(names)}
        self._pending: list[str] = []
        self._line = io.StringIO()
        # "\r\n" as the writer's terminator makes it quote any field holding "\r" or "\n"
        # (with "\n" alone, Python 3.11 leaves a bare "\r" unquoted and the reader then
        # splits the row there); _take_line turns the terminator back into "\n".
        self._writer = csv.writer(self._line, lineterminator="\r\n")
        self.rows_written = 0

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: io.TextIOWrapper | None
        if self.path.suffix == ".gz":
            self._file = io.TextIOWrapper(gzip.GzipFile(self.path, "xb"), encoding="utf-8",
                                          newline="")
        else:
            self._file = open(self.path, "x", encoding="utf-8", newline="")
        self._file.write(self._header())
        # The header goes to disk at once: even a crash in the first second leaves a log
        # whose provenance is readable.
        self._sync()
        self._last_flush_s = float(self._now_s())

    def _check_meta(self, meta: Mapping[str, Any]) -> dict[str, Any]:
        if not isinstance(meta, Mapping):
            raise ValueError(Msg("meta must be a dict, got {meta!r}", meta=meta))
        missing = [k for k in REQUIRED_META if k not in meta]
        if missing:
            raise ValueError(Msg("meta is missing {keys}", keys=', '.join(missing)))
        _check_started_at(meta["started_at"])
        out: dict[str, Any] = {}
        for key, value in meta.items():
            identifier("meta key", key)
            if key in ("run_id", "column"):
                raise ValueError(Msg("meta key {key!r} is reserved", key=key))
            try:
                json.dumps(value, allow_nan=False)
            except (TypeError, ValueError) as exc:
                raise ValueError(Msg("meta {key!r} must be a JSON value: {exc}", key=key, exc=exc)) from None
            out[key] = value
        return out

    def _header(self) -> str:
        lines = [_MAGIC_LINE, f"# run_id: {json.dumps(self.run_id, ensure_ascii=False)}"]
        ordered = list(REQUIRED_META) + [k for k in self.meta if k not in REQUIRED_META]
        for key in ordered:
            lines.append(f"# {key}: {json.dumps(self.meta[key], ensure_ascii=False)}")
        for c in self.columns:
            lines.append(f"# column: {c.name} | {c.unit} | {c.kind} | {c.description}")
        self._writer.writerow([c.name for c in self.columns])
        lines.append(self._take_line().rstrip("\n"))
        return "\n".join(lines) + "\n"

    def _take_line(self) -> str:
        line = self._line.getvalue()
        self._line.seek(0)
        self._line.truncate()
        return line[:-2] + "\n"

    def append(self, row: Mapping[str, Any] | Sequence[Any]) -> None:
        """Buffer one row: a dict by column name (missing names -> empty) or a sequence in
        column order. Flushes if ``flush_interval_s`` has passed since the last flush."""
        if self._file is None:
            raise ValueError(Msg("cycle log {path} is closed", path=self.path))
        fields = [""] * len(self.columns)
        if isinstance(row, Mapping):
            for name, value in row.items():
                i = self._index.get(name)
                if i is None:
                    raise ValueError(Msg("row has unknown column {name!r}", name=name))
                fields[i] = _format(self.columns[i], value)
        elif isinstance(row, Sequence) and not isinstance(row, (str, bytes)):
            if len(row) != len(self.columns):
                raise ValueError(Msg("row has {row_len} values, expected {columns_len}",
                                     row_len=len(row), columns_len=len(self.columns)))
            fields = [_format(c, v) for c, v in zip(self.columns, row, strict=True)]
        else:
            raise ValueError(Msg("row must be a dict or a sequence, got {type_name}",
                                 type_name=type(row).__name__))
        self._writer.writerow(fields)
        self._pending.append(self._take_line())
        self.rows_written += 1
        self.flush_if_due()

    def flush_if_due(self) -> bool:
        """Flush if ``flush_interval_s`` has passed since the last flush; True if it did."""
        if self._file is None:
            return False
        now_s = float(self._now_s())
        if now_s - self._last_flush_s < self.flush_interval_s:
            return False
        self.flush()
        return True

    def flush(self) -> None:
        """Write buffered rows and flush them to the OS (and ``fsync`` if enabled)."""
        if self._file is None:
            return
        if self._pending:
            # One write of whole lines: a crash leaves at worst one torn final line.
            self._file.write("".join(self._pending))
            self._pending.clear()
        self._sync()
        self._last_flush_s = float(self._now_s())

    def _sync(self) -> None:
        assert self._file is not None
        self._file.flush()  # on a .gz log: a zlib sync flush through to the file
        if self.fsync:
            os.fsync(self._file.fileno())

    def close(self) -> None:
        """Flush everything and close the file (idempotent)."""
        if self._file is None:
            return
        try:
            self.flush()
        finally:
            self._file.close()
            self._file = None

    @property
    def closed(self) -> bool:
        """True after ``close``."""
        return self._file is None

    def __enter__(self) -> CycleRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _parse_column(value: str, line_no: int) -> Column:
    parts = [p.strip() for p in value.split("|", 3)]
    if len(parts) != 4:
        raise ValueError(Msg("line {line_no}: column needs 'name | unit | kind | description'",
                             line_no=line_no))
    try:
        return Column(parts[0], parts[1], parts[3], parts[2])  # type: ignore[arg-type]
    except ValueError as exc:
        raise ValueError(Msg("line {line_no}: {exc}", line_no=line_no, exc=exc)) from None


def _read_text(path: Path) -> str:
    """The log's text; of a ``.gz`` log whose writer died before the gzip trailer, what
    its last sync flush holds, cut after the last complete line."""
    if path.suffix != ".gz":
        with open(path, encoding="utf-8", newline="") as f:
            return f.read()
    # zlib, not gzip.open: that reader drops the data of the read that meets a missing
    # trailer (it raises EOFError for the whole buffered read).
    with open(path, "rb") as f:
        raw = f.read()
    inflate = zlib.decompressobj(16 + zlib.MAX_WBITS)  # 16: the gzip container
    try:
        data = inflate.decompress(raw)
    except zlib.error as exc:
        raise ValueError(Msg("{path} is not a readable gzip file ({exc})", path=path, exc=exc)) from None
    if not inflate.eof:  # no end-of-stream marker: the writer did not close it
        data = data[:data.rfind(b"\n") + 1]
    return data.decode("utf-8")


def read_cycle_log(
    path: str | os.PathLike[str],
) -> tuple[dict[str, Any], list[Column], list[dict[str, Any]]]:
    """Read a log written by ``CycleRecorder``.

    Returns ``(meta, columns, rows)``: ``meta`` holds ``run_id`` and every documented key
    with its JSON value; ``rows`` are dicts by column name with values typed by column
    kind (float, int, bool, str; ``None`` for empty fields). A final line without its line
    end (torn by a crash mid-write) is dropped; any other malformed line is a
    ``ValueError`` naming the line.
    """
    path = Path(path)
    content = _read_text(path)
    lines = content.split("\n")
    if not lines[0].startswith(MAGIC):
        raise ValueError(Msg("{path} is not a fertibench cycle log (first line {first_line!r})",
                             path=path, first_line=lines[0]))
    meta: dict[str, Any] = {}
    columns: list[Column] = []
    n = 1
    while n < len(lines) and lines[n].startswith("# "):
        key, sep, value = lines[n][2:].partition(": ")
        if not sep:
            raise ValueError(Msg("{path} line {line_no}: expected '# key: value'",
                                 path=path, line_no=n + 1))
        if key == "column":
            columns.append(_parse_column(value, n + 1))
        else:
            try:
                meta[key] = json.loads(value)
            except json.JSONDecodeError:
                raise ValueError(Msg("{path} line {line_no}: {key} is not JSON: {value!r}",
                                     path=path, line_no=n + 1, key=key, value=value)) from None
        n += 1
    if not columns:
        raise ValueError(Msg("{path}: header documents no columns", path=path))
    body = "\n".join(lines[n:])
    records = list(csv.reader(io.StringIO(body, newline=""), strict=False))
    if not body.endswith("\n") and records:
        records.pop()  # torn final line from a crash mid-write
    if not records:
        raise ValueError(Msg("{path}: CSV header row is missing", path=path))
    names = [c.name for c in columns]
    if records[0] != names:
        raise ValueError(Msg("{path}: CSV header {header} does not match the documented columns "
                             "{names}",
                             path=path, header=records[0], names=names))
    rows: list[dict[str, Any]] = []
    for i, record in enumerate(records[1:]):
        line_no = n + 2 + i  # approximate when text fields span lines
        if len(record) != len(columns):
            raise ValueError(Msg("{path} row {row_no} (line ~{line_no}): {record_len} fields, "
                                 "expected {columns_len}",
                                 path=path, row_no=i + 1, line_no=line_no, record_len=len(record),
                                 columns_len=len(columns)))
        rows.append({c.name: _parse(c, fld, line_no) for c, fld in
                     zip(columns, record, strict=True)})
    return meta, columns, rows
