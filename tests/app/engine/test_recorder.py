import math
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.engine.clock import FakeClock
from app.engine.recorder import Column, CycleRecorder, read_cycle_log

ROOT = Path(__file__).resolve().parents[3]
META = {"started_at": "2025-03-01T08:00:00+00:00", "config_hash": "9f2c1e",
        "calibration_version": 4, "seed": 7}
COLUMNS = [
    Column("t_s", "s", "cycle start since run start"),
    Column("cycle", "1", "cycle index", "int"),
    Column("speed_rpm", "rpm", "measured meter shaft speed"),
    Column("motor_on", "bool", "metering motor enabled", "bool"),
    Column("note", "text", "operator note, may contain anything", "str"),
]


def _recorder(path, clock=None, **kw):
    clock = clock or FakeClock()
    return CycleRecorder(path, COLUMNS, "R-0001", META, now_s=clock.now_s, **kw)


def test_header_and_rows_round_trip(tmp_path):
    path = tmp_path / "logs" / "run.csv"
    extra = dict(META, operator="Zoë", material={"name": "urea", "density_kg_m3": 750.0})
    floats = [0.1, 1 / 3, 1e-300, -2.5e17, 12.345678901234567]
    with CycleRecorder(path, COLUMNS, "R-0001", extra, now_s=FakeClock().now_s) as rec:
        for i, x in enumerate(floats):
            rec.append({"t_s": i * 0.1, "cycle": i, "speed_rpm": x, "motor_on": i % 2 == 0,
                        "note": None})
        rec.append([np.float64(0.7), np.int64(5), math.nan, np.bool_(True), ""])
        rec.append({"t_s": 0.8, "speed_rpm": math.inf})  # missing names -> empty
    text = path.read_text(encoding="utf-8")
    assert text.startswith("# fertibench cycle log v1")
    assert '# run_id: "R-0001"' in text and '# started_at: "2025-03-01T08:00:00+00:00"' in text
    assert "# column: speed_rpm | rpm | float | measured meter shaft speed" in text
    assert "\nt_s,cycle,speed_rpm,motor_on,note\n" in text

    meta, columns, rows = read_cycle_log(path)
    assert meta["run_id"] == "R-0001" and meta["operator"] == "Zoë"
    assert meta["material"] == {"name": "urea", "density_kg_m3": 750.0}
    assert {k: meta[k] for k in META} == META
    assert columns == COLUMNS
    assert [r["speed_rpm"] for r in rows[:5]] == floats  # exact: repr round trip
    assert rows[0] == {"t_s": 0.0, "cycle": 0, "speed_rpm": 0.1, "motor_on": True,
                       "note": None}
    assert rows[1]["motor_on"] is False and isinstance(rows[1]["cycle"], int)
    assert rows[5]["t_s"] == 0.7 and rows[5]["cycle"] == 5 and math.isnan(rows[5]["speed_rpm"])
    assert rows[5]["motor_on"] is True and rows[5]["note"] is None
    assert rows[6] == {"t_s": 0.8, "cycle": None, "speed_rpm": math.inf, "motor_on": None,
                       "note": None}


@pytest.mark.parametrize("name", ["run.csv", "run.csv.gz"])
def test_text_with_commas_quotes_newlines_and_unicode(tmp_path, name):
    notes = ["a,b,c", 'he said "stop"', "line one\nline two", "ünïcødé 🌱 µm/s",
             "# not a comment", " padded ", "\r", "cr\rinside", "nul\x00byte", "\u2028"]
    path = tmp_path / name
    with _recorder(path) as rec:
        for i, note in enumerate(notes):
            rec.append({"t_s": float(i), "note": note})
    _, _, rows = read_cycle_log(path)
    assert [r["note"] for r in rows] == notes


@pytest.mark.parametrize("name", ["run.csv", "run.csv.gz"])
def test_flush_interval_is_honoured_without_close(tmp_path, name):
    clock = FakeClock()
    path = tmp_path / name
    rec = _recorder(path, clock)
    rec.append({"t_s": 0.0})
    assert read_cycle_log(path)[2] == []  # header on disk at once, rows buffered
    clock.advance(0.5)
    rec.append({"t_s": 0.5})
    assert rec.flush_if_due() is False
    assert read_cycle_log(path)[2] == []
    clock.advance(0.5)  # 1 s since the last flush
    assert rec.flush_if_due() is True
    assert [r["t_s"] for r in read_cycle_log(path)[2]] == [0.0, 0.5]
    clock.advance(1.0)
    rec.append({"t_s": 2.0})  # append itself flushes once the interval has passed
    assert [r["t_s"] for r in read_cycle_log(path)[2]] == [0.0, 0.5, 2.0]
    rec.close()
    rec.close()  # idempotent
    assert rec.closed and rec.rows_written == 3


@pytest.mark.parametrize("name", ["run.csv", "run.csv.gz"])
def test_crash_loses_at_most_the_unflushed_second(tmp_path, name):
    path = tmp_path / name
    script = textwrap.dedent(f"""
        import os, signal
        from app.engine.clock import SteppedClock
        from app.engine.recorder import Column, CycleRecorder
        clock = SteppedClock()
        rec = CycleRecorder({str(path)!r}, [Column("t_s", "s", "time"),
                            Column("i", "1", "index", "int")], "R-crash",
                            {META!r}, now_s=clock.now_s, fsync=True)
        for i in range(57):           # 5.7 s at 10 Hz
            rec.append({{"t_s": clock.now_s(), "i": i}})
            clock.advance(0.1)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                          timeout=20)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    meta, _, rows = read_cycle_log(path)
    assert meta["run_id"] == "R-crash"
    assert [r["i"] for r in rows] == list(range(len(rows)))  # a clean prefix
    assert 57 - len(rows) <= 10  # at most one second (10 cycles) lost


def test_a_compressed_log_is_small_and_reads_back_exactly(tmp_path):
    rows = [{"t_s": i * 0.1, "cycle": i, "speed_rpm": 19.0 + 0.01 * (i % 7),
             "motor_on": True, "note": ""} for i in range(5000)]
    for name in ("run.csv", "run.csv.gz"):
        with _recorder(tmp_path / name) as rec:
            for row in rows:
                rec.append(row)
    plain, packed = (tmp_path / "run.csv").stat().st_size, (tmp_path / "run.csv.gz").stat().st_size
    assert packed * 3 < plain  # a real session log: 12.7 MB -> 2.7 MB
    assert read_cycle_log(tmp_path / "run.csv.gz")[2] == read_cycle_log(tmp_path / "run.csv")[2]


def test_torn_final_line_is_dropped(tmp_path):
    path = tmp_path / "run.csv"
    with _recorder(path) as rec:
        rec.append({"t_s": 1.0, "cycle": 1})
    with open(path, "a", encoding="utf-8") as f:
        f.write("2.0,2,3.")  # a crash in the middle of a write
    _, _, rows = read_cycle_log(path)
    assert [r["t_s"] for r in rows] == [1.0]


def test_fsync_flag_and_sequence_rows(tmp_path):
    path = tmp_path / "run.csv"
    with _recorder(path, fsync=True, flush_interval_s=0.1) as rec:
        rec.append([0.0, 0, 1.5, False, "x"])
    assert read_cycle_log(path)[2][0]["speed_rpm"] == 1.5


def test_bad_rows_name_the_field(tmp_path):
    rec = _recorder(tmp_path / "run.csv")
    with pytest.raises(ValueError, match="unknown column 'speed'"):
        rec.append({"speed": 1.0})
    with pytest.raises(ValueError, match="'speed_rpm' expects a number"):
        rec.append({"speed_rpm": "fast"})
    with pytest.raises(ValueError, match="'speed_rpm' expects a number"):
        rec.append({"speed_rpm": True})
    with pytest.raises(ValueError, match="'cycle' expects a whole number"):
        rec.append({"cycle": 1.5})
    with pytest.raises(ValueError, match="'motor_on' expects a boolean"):
        rec.append({"motor_on": 2})
    with pytest.raises(ValueError, match="'note' expects a string"):
        rec.append({"note": 3})
    with pytest.raises(ValueError, match="row has 2 values, expected 5"):
        rec.append([1.0, 2])
    with pytest.raises(ValueError, match="row must be a dict or a sequence"):
        rec.append("1,2,3")
    rec.close()
    with pytest.raises(ValueError, match="closed"):
        rec.append({"t_s": 0.0})


def test_bad_construction_names_the_field(tmp_path):
    path = tmp_path / "run.csv"
    with pytest.raises(ValueError, match="meta is missing seed"):
        CycleRecorder(path, COLUMNS, "R", {k: v for k, v in META.items() if k != "seed"})
    with pytest.raises(ValueError, match="started_at"):
        CycleRecorder(path, COLUMNS, "R", dict(META, started_at="2025-03-01T08:00:00+02:00"))
    with pytest.raises(ValueError, match="started_at"):
        CycleRecorder(path, COLUMNS, "R", dict(META, started_at="yesterday"))
    with pytest.raises(ValueError, match="duplicate names: t_s"):
        CycleRecorder(path, COLUMNS + [COLUMNS[0]], "R", META)
    with pytest.raises(ValueError, match="columns must list"):
        CycleRecorder(path, [], "R", META)
    with pytest.raises(ValueError, match="flush_interval_s"):
        CycleRecorder(path, COLUMNS, "R", META, flush_interval_s=0)
    with pytest.raises(ValueError, match="meta 'extra' must be a JSON value"):
        CycleRecorder(path, COLUMNS, "R", dict(META, extra=object()))
    with pytest.raises(ValueError, match="run_id"):
        CycleRecorder(path, COLUMNS, "", META)
    assert not path.exists()
    with pytest.raises(ValueError, match="Column.name"):
        Column("bad name", "s", "x")
    with pytest.raises(ValueError, match="kind"):
        Column("x_s", "s", "x", "double")
    with pytest.raises(ValueError, match="unit"):
        Column("x_s", "s|ms", "x")
    with pytest.raises(ValueError, match="description"):
        Column("x_s", "s", "two\nlines")
    _recorder(path).close()
    with pytest.raises(FileExistsError):
        _recorder(path)  # a run log is never overwritten


def test_reader_rejects_foreign_files(tmp_path):
    path = tmp_path / "other.csv"
    path.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a fertibench cycle log"):
        read_cycle_log(path)
    good = tmp_path / "run.csv"
    _recorder(good).close()
    assert read_cycle_log(good)[2] == []
    text = good.read_text(encoding="utf-8")
    good.write_text(text.replace("t_s,cycle,", "time_s,cycle,"), encoding="utf-8")
    with pytest.raises(ValueError, match="does not match the documented columns"):
        read_cycle_log(good)


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rows=st.lists(st.tuples(st.floats(allow_nan=False), st.integers(-2**70, 2**70),
                               st.booleans(), st.text(max_size=20)), max_size=8))
def test_any_values_round_trip_exactly(tmp_path_factory, rows):
    path = tmp_path_factory.mktemp("prop") / "run.csv"
    cols = [Column("x", "1", "float"), Column("n", "1", "int", "int"),
            Column("b", "1", "bool", "bool"), Column("s", "1", "text", "str")]
    with CycleRecorder(path, cols, "R", META, now_s=FakeClock().now_s) as rec:
        for row in rows:
            rec.append(row)
    _, _, back = read_cycle_log(path)
    assert [(r["x"], r["n"], r["b"], r["s"]) for r in back] == [
        (x, n, b, s if s else None) for x, n, b, s in rows]
