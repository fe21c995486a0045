"""Two benches shipped into one lab for the read-side tests (``app.lab.queries``):
``bench-a`` and ``bench-b``, each with procedure runs of the report samples (their cycle
logs removed: the local report and the lab's then both render without traces) and a
free run with points and an alarm; run ``S-1`` is on both benches (another procedure on
each); bench-a has a commissioning override, bench-b an alarm outside any run."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from app.engine.store import Store
from app.lab import pg
from app.lab.outbox import Outbox
from app.lab.settings import LabSection
from app.lab.ship import identity, prepare, ship_all
from control.text import Msg
from tests.app.reports.conftest import make_sample
from tests.lab.conftest import Bench, make_bench

#: bench name -> [(run id, procedure)]; "free" runs get hand-made points
RUNS = {
    "bench-a": [("S-1", "constant-speed"), ("A-free", "free"), ("S-2", "calibrate-speed")],
    "bench-b": [("S-1", "flowmeter-accuracy"), ("B-free", "free")],
}


def _clock(start: datetime) -> Any:
    t = [start]

    def now() -> datetime:
        t[0] += timedelta(milliseconds=1250)
        return t[0]

    return now


@dataclass(frozen=True)
class Lab:
    url: str
    benches: dict[str, Bench]


def fill(root: Path, url: str) -> Lab:
    """The two benches under ``root``, their stores written and shipped to ``url``."""
    benches = {}
    for i, (name, runs) in enumerate(RUNS.items()):
        bench = make_bench(root, name, url)
        start = datetime(2026, 12, 1, 8, 0, tzinfo=UTC) + timedelta(seconds=7 * i)
        with Store(bench.store, utc_now=_clock(start)) as store:
            for run_id, kind in runs:
                if kind == "free":
                    store.create_run(run_id, "free", rig="granular", config_hash="h-" + name,
                                     calibration_version=3, seed=11,
                                     meta={"controller": {"schedule_version": 2},
                                           "calibration_versions": {"speed": 3}})
                    for k in range(3):
                        store.add_point(run_id, "free", f"p{k}", 0,
                                        {"flow_g_min": 700.5 + k, "note": "点" if k else None})
                    store.end_run(run_id, "completed")
                else:
                    make_sample(store, bench.data, kind, run_id, bench=name).log_path.unlink()
            # after the runs (their start times stay as the tests state them)
            free = next(run_id for run_id, kind in runs if kind == "free")
            store.add_alarm(free, 1.5, "flow_low",
                            Msg("flow {flow_g_min:.1f} g/min below the band", flow_g_min=650.0))
            if name == "bench-a":
                store.add_commissioning(name, "dev-1", "overridden", reason="spare motor",
                                        operator="ops", summary={"checks": 7})
            else:
                store.add_alarm(None, 9.0, "idle", "no run for an hour")
        ship(bench)
        benches[name] = bench
    return Lab(url, benches)


def ship(bench: Bench) -> None:
    """Ship ``bench``'s outbox to its lab, as ``lab sync`` does."""
    lab = LabSection(database_url=_url_of(bench))
    outbox = Outbox(bench.store)
    try:
        with pg.connect(lab, bench.name) as conn:
            me = identity(outbox, bench.name)
            prepare(conn, lab, me)
            ship_all(conn, lab, me, outbox, 200)
        assert outbox.state().backlog == 0
    finally:
        outbox.close()


def _url_of(bench: Bench) -> str:
    for line in bench.config.read_text(encoding="utf-8").splitlines():
        if line.startswith("database_url"):
            return line.split("=", 1)[1].strip().strip('"')
    raise AssertionError(bench.config)
