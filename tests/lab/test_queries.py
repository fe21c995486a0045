"""app.lab.queries against a real PostgreSQL: two benches' runs in one lab read back
equal, row for row, to each bench's SQLite store; the bench filter; a run for its report;
the CSV export."""

from __future__ import annotations

import csv
import json
from datetime import UTC, datetime

import pytest

from app.commands.history import history_rows
from app.engine.store import Store
from app.lab import pg, queries, schema
from app.lab.outbox import Outbox
from app.lab.settings import LabSection
from tests.lab.conftest import make_bench
from tests.lab.two_benches import ship


@pytest.fixture
def conn(two):
    with pg.connect(LabSection(database_url=two.url)) as c:
        yield c


def _local(bench) -> list[dict]:
    """What history --lab must say of ``bench``: its store's history rows and points."""
    with Store(bench.store) as store:
        rows = history_rows(store, 50)
        for row in rows:
            run = store.run(row["id"])
            row.update(bench=bench.name, calibration_version=run.calibration_version,
                       points=[{k: getattr(p, k) for k in (
                           "id", "procedure", "point_key", "repetition", "data", "created_at",
                           "config_hash", "calibration_version", "seed")}
                           for p in store.points(row["id"])])
    return rows


def test_history_lists_every_run_of_both_benches_once_equal_to_their_stores(two, conn):
    rows = queries.lab_history(conn, 50)
    assert [(r["bench"], r["id"]) for r in rows] == [
        ("bench-a", "S-2"), ("bench-b", "B-free"), ("bench-a", "A-free"),
        ("bench-b", "S-1"), ("bench-a", "S-1")]  # newest first across benches
    starts = [r["started_at"] for r in rows]
    assert starts == sorted(starts, reverse=True)
    for name, bench in two.benches.items():
        mine = [dict(r) for r in rows if r["bench"] == name]
        assert len({r["bench_id"] for r in mine}) == 1 and len(mine[0]["bench_id"]) == 32
        schedules = {r["id"]: r.pop("schedule_version") for r in mine}
        for r in mine:
            del r["bench_id"]
        assert mine == _local(bench)  # times as the store's text, JSON decoded, points in order
        assert schedules[f"{name[-1].upper()}-free"] == 2
        assert {v for k, v in schedules.items() if not k.endswith("free")} == {None}
    free = next(r for r in rows if r["id"] == "A-free")
    assert free["calibration_version"] == 3
    assert [p["point_key"] for p in free["points"]] == ["p0", "p1", "p2"]
    assert free["points"][1]["data"] == {"flow_g_min": 701.5, "note": "点"}
    assert free["started_at"] == "2026-12-01T08:00:15.000+00:00"


def test_history_limit_and_bench_filter_by_name_or_id_prefix(two, conn):
    assert [r["id"] for r in queries.lab_history(conn, 2)] == ["S-2", "B-free"]
    only_b = queries.lab_history(conn, 50, "bench-b")
    assert [r["id"] for r in only_b] == ["B-free", "S-1"]
    bench_id = only_b[0]["bench_id"]
    for typed in (bench_id, bench_id[:6], bench_id[:6].upper()):
        assert [r["id"] for r in queries.lab_history(conn, 50, typed)] == ["B-free", "S-1"]
    with pytest.raises(ValueError) as exc:
        queries.lab_history(conn, 50, bench_id[:5])  # too short for a prefix: not a name
    assert "its benches: bench-a, bench-b" in str(exc.value)
    assert "at least 6 hex digits" in str(exc.value)
    with pytest.raises(ValueError, match=r"--bench must be a bench name or id of 1 to 128"):
        queries.lab_history(conn, 50, "x" * 129)


def test_lab_run_is_the_store_s_records_and_refuses_an_ambiguous_id(two, conn):
    found = queries.lab_run(conn, "S-1", "bench-a")
    with Store(two.benches["bench-a"].store) as store:
        assert found.run == store.run("S-1")
        assert found.points == store.points("S-1")
        assert found.result == store.result("S-1")
    assert (found.bench, found.run.kind) == ("bench-a", "constant-speed")
    assert queries.lab_run(conn, "S-1", "bench-b").run.kind == "flowmeter-accuracy"
    assert queries.lab_run(conn, "B-free").result is None
    with pytest.raises(ValueError) as exc:
        queries.lab_run(conn, "S-1")
    text = str(exc.value)
    assert text.startswith("RUN_ID 'S-1' is a run of several benches (bench-b (")
    assert "bench-a (" in text and text.endswith("say which with --bench (its name or bench id)")
    with pytest.raises(ValueError, match=r"RUN_ID 'nope': no such run in the lab .*"
                                         r"\(see fertibench history --lab\)"):
        queries.lab_run(conn, "nope")
    with pytest.raises(ValueError, match=r"bench 'bench-b' has no such run"):
        queries.lab_run(conn, "A-free", "bench-b")


def _read(path):
    with open(path, encoding="utf-8", newline="") as f:
        return list(csv.reader(f))


def test_export_writes_every_table_with_the_lab_s_columns(two, conn, tmp_path):
    out = tmp_path / "all"
    counts = queries.export_csv(conn, out)
    assert counts == {"benches": 2, "runs": 5, "calibrations": 1, "procedure_points": 28,
                      "procedure_results": 3, "alarms": 3, "commissioning": 1}
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{t}.csv" for t in counts)
    for table, n in counts.items():
        rows = _read(out / f"{table}.csv")
        assert len(rows) == n + 1
        if table == "benches":
            assert rows[0] == ["bench_id", "name", "host", "software_version", "store_schema",
                               "first_seen", "last_seen"]
        else:
            assert rows[0] == ["bench_id", "bench_name", *schema.TABLE_COLUMNS[table],
                               "queued_at", "synced_at"]
    runs = {(r[1], r[2]): dict(zip(_read(out / "runs.csv")[0], r, strict=True))
            for r in _read(out / "runs.csv")[1:]}
    free = runs[("bench-a", "A-free")]
    assert free["started_at"] == "2026-12-01T08:00:15.000+00:00"
    assert free["meta"] == '{"controller":{"schedule_version":2},"calibration_versions":{"speed":3}}'
    assert free["calibration_versions"] == '{"speed":3}'
    assert free["ended_at"] and free["operator"] == "" and free["schedule_version"] == "2"
    points = _read(out / "procedure_points.csv")
    header = points[0]
    mine = [dict(zip(header, r, strict=True)) for r in points[1:] if r[1] == "bench-a"
            and r[header.index("run_id")] == "A-free"]
    assert [json.loads(p["data"]) for p in mine] == [
        {"flow_g_min": 700.5, "note": None}, {"flow_g_min": 701.5, "note": "点"},
        {"flow_g_min": 702.5, "note": "点"}]
    results = [dict(zip(_read(out / "procedure_results.csv")[0], r, strict=True))
               for r in _read(out / "procedure_results.csv")[1:]]
    assert {r["passed"] for r in results} == {"true"}
    alarms = [dict(zip(_read(out / "alarms.csv")[0], r, strict=True))
              for r in _read(out / "alarms.csv")[1:]]
    assert sorted((a["bench_name"], int(a["id"]), a["run_id"], a["code"]) for a in alarms) == [
        ("bench-a", 1, "A-free", "flow_low"), ("bench-b", 1, "B-free", "flow_low"),
        ("bench-b", 2, "", "idle")]
    flow = next(a for a in alarms if a["bench_name"] == "bench-a")
    assert flow["message"] == "flow 650.0 g/min below the band"
    assert json.loads(flow["message_code"]) == {
        "t": "flow {flow_g_min:.1f} g/min below the band", "a": {"flow_g_min": 650.0}}
    assert flow["acknowledged"] == "false" and flow["ack_time"] == ""
    assert flow["wall_time"].startswith("2026-12-01T08:00:") and flow["wall_time"].endswith(
        "+00:00") and len(flow["wall_time"]) == 29
    (override,) = [dict(zip(_read(out / "commissioning.csv")[0], r, strict=True))
                   for r in _read(out / "commissioning.csv")[1:]]
    assert (override["bench_name"], override["bench"], override["state"],
            override["summary"]) == ("bench-a", "bench-a", "overridden", '{"checks":7}')


def test_export_of_one_bench_since_a_time(two, conn, tmp_path):
    # bench-b: S-1 started 08:00:08.250, B-free 08:00:19.500
    since = datetime(2026, 12, 1, 8, 0, 15, tzinfo=UTC)
    counts = queries.export_csv(conn, tmp_path / "b", "bench-b", since)
    assert counts == {"benches": 1, "runs": 1, "calibrations": 0, "procedure_points": 3,
                      "procedure_results": 0, "alarms": 2, "commissioning": 0}
    assert [r[2] for r in _read(tmp_path / "b" / "runs.csv")[1:]] == ["B-free"]
    assert queries.export_csv(conn, tmp_path / "b2", "bench-b", "2026-12-01T08:00:08.250")[
        "runs"] == 2  # at or after, the text read as UTC
    counts = queries.export_csv(conn, tmp_path / "a", "bench-a", "2026-12-01")
    assert (counts["calibrations"], counts["commissioning"], counts["alarms"]) == (1, 1, 1)
    late = queries.export_csv(conn, tmp_path / "late", None, "2026-12-02")
    assert late == {"benches": 2, "runs": 0, "calibrations": 0, "procedure_points": 0,
                    "procedure_results": 0, "alarms": 0, "commissioning": 0}


def test_export_refuses_a_non_empty_directory_unless_forced(two, conn, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("keep me", encoding="utf-8")
    with pytest.raises(ValueError, match=r"--out: .* is not empty; give an empty or new "
                                         r"directory, or --force"):
        queries.export_csv(conn, out)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert queries.export_csv(conn, out, force=True)["runs"] == 5
    assert (out / "notes.txt").read_text(encoding="utf-8") == "keep me"
    assert queries.export_csv(conn, out, "bench-a", force=True)["runs"] == 3  # overwritten
    assert len(_read(out / "runs.csv")) == 4
    assert not [p for p in out.iterdir() if p.name.endswith(".partial")]


@pytest.mark.parametrize("text", ["yesterday", "2026-13-01", "", "2026-12-01T25:00",
                                  "9" * 65])
def test_since_must_be_iso(text):
    with pytest.raises(ValueError, match=r"--since must be an ISO 8601 date or time \(UTC\)"):
        queries.parse_since(text)


def test_since_reads_a_time_without_offset_as_utc():
    assert queries.parse_since("2026-12-01T08:00") == datetime(2026, 12, 1, 8, tzinfo=UTC)
    assert queries.parse_since("2026-12-01T10:00+02:00") == datetime(2026, 12, 1, 8, tzinfo=UTC)


def test_two_benches_of_one_name_are_told_apart_by_their_ids(lab_url, tmp_path):
    ids = []
    for i in range(2):
        bench = make_bench(tmp_path / str(i), "twin", lab_url)
        with Store(bench.store) as store:
            store.create_run("R-1", "free", rig="granular", config_hash=f"h{i}")
            store.add_point("R-1", "free", "k", 0, {"i": i})
        ship(bench)
        outbox = Outbox(bench.store)
        ids.append(outbox.bench_id())
        outbox.close()
    with pg.connect(LabSection(database_url=lab_url)) as conn:
        assert sorted(queries.bench_ids(conn, "twin")) == sorted(ids)
        assert len(queries.lab_history(conn, 10, "twin")) == 2
        with pytest.raises(ValueError, match=r"is a run of several benches \(twin \(.{8}\), "
                                             r"twin \(.{8}\)\); say which with --bench \(its "
                                             r"name or bench id\)"):
            queries.lab_run(conn, "R-1", "twin")
        for i, bench_id in enumerate(ids):
            found = queries.lab_run(conn, "R-1", bench_id[:8])
            assert (found.bench_id, found.points[0].data) == (bench_id, {"i": i})


def test_an_empty_lab_says_no_bench_has_shipped(lab_url, tmp_path):
    lab = LabSection(database_url=lab_url)
    with pg.connect(lab) as conn:
        for call in (lambda: queries.lab_history(conn, 5, lab=lab),
                     lambda: queries.lab_run(conn, "R", lab=lab),
                     lambda: queries.export_csv(conn, tmp_path / "x", lab=lab)):
            with pytest.raises(ValueError, match=r"^the lab database .*/lab\d+ holds no "
                                                 r"fertibench records yet: no bench has "
                                                 r"shipped to it"):
                call()
    assert not (tmp_path / "x").exists()
