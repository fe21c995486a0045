"""Sample runs for the report tests: small procedures on the fake bench, stored with fixed
timestamps (so reports are byte-for-byte reproducible) and logged like the engine logs."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest

from app.engine.procedures import create, options_for, run_meta
from app.engine.recorder import Column, CycleRecorder
from app.engine.store import Store
from devices.sim import noise
from devices.sim.physics import GranularBenchSettings
from tests.app.procedures.fake_ctx import FakeContext, run

MATERIAL = "<script>alert(1)</script> & \"urea\" | 46 %"
OPERATOR = "A. Tester *lead*"

SAMPLES: dict[str, dict[str, Any]] = {
    "calibrate-speed": {"voltages_v": [5.0, 4.0, 3.0, 2.0], "stop_search_start_v": 1.6},
    "calibrate-discharge": {"speeds_rpm": [19, 43], "gates_mm": [10, 30], "catch_s": 10},
    "flowmeter-accuracy": {"speeds_rpm": [3, 27, 58], "catch_s": 10},
    "constant-speed": {"speeds_kmh": [2, 5], "targets_g_min": [719], "repetitions": 2,
                       "catch_s": 10},
}

LOG_COLUMNS = [
    Column("t_s", "s", "engine clock (ctx.now_s)"),
    Column("flow_g_min", "g/min", "actual flow per motor, G4 from the Hall speed"),
    Column("target_flow_g_min", "g/min", "target flow per motor"),
    Column("voltage_v", "V", "commanded control voltage"),
    Column("shaft_speed_rpm", "r/min", "shaft speed from the edge period"),
    Column("procedure_record", "1", "ProcedureEvent.log_record() JSON", "str"),
]


@dataclass
class Sample:
    run_id: str
    kind: str
    store: Store
    log_path: Path

    def inputs(self) -> tuple[Any, Any, Any]:
        return (self.store.run(self.run_id), self.store.points(self.run_id),
                self.store.result(self.run_id))


def make_sample(store: Store, directory: Path, kind: str, run_id: str,
                bench: str | None = "bench-1") -> Sample:
    """Run ``kind`` with the SAMPLES options and write its cycle log; the run's meta
    names ``bench`` as the engine does (``None``: no bench in the meta)."""
    opts = options_for(kind, SAMPLES[kind])
    meta = {**run_meta(kind, opts), "gate_mm": 10.0, "software_version": "0.1.0",
            **({} if bench is None else {"bench": bench})}
    store.create_run(run_id, kind, rig="granular", config_hash="cfg-sample",
                     calibration_version=None, seed=1, operator=OPERATOR, material=MATERIAL,
                     meta=meta, log_path=directory / f"{run_id}.csv")
    proc = create(kind, store, run_id)
    # Noise-free bench (devices.sim.noise.OFF): the samples test the rendering, byte for
    # byte; they need not change whenever the simulator's noise does.
    ctx = FakeContext(store, record=True,
                      settings=GranularBenchSettings(hopper_kg=5000.0, **noise.OFF))
    run(proc, ctx)
    assert proc.state == "done", proc.message
    store.end_run(run_id, proc.run_status)
    run_rec = store.run(run_id)
    log_meta = {"started_at": run_rec.started_at, "config_hash": run_rec.config_hash,
                "calibration_version": None, "seed": 1, "kind": kind, "rig": "granular",
                "operator": OPERATOR, "material": MATERIAL, **meta}
    path = directory / f"{run_id}.csv"
    with CycleRecorder(path, LOG_COLUMNS, run_id, log_meta, now_s=lambda: 0.0) as rec:
        for row in ctx.rows:
            rec.append(row)
    return Sample(run_id, kind, store, path)


def fixed_clock() -> Any:
    t = [datetime(2025, 3, 1, 8, 0, tzinfo=UTC)]

    def now() -> datetime:
        t[0] += timedelta(seconds=1)
        return t[0]

    return now


@pytest.fixture(scope="session")
def samples(tmp_path_factory) -> dict[str, Sample]:
    directory = tmp_path_factory.mktemp("samples")
    store = Store(directory / "fertibench.sqlite", utc_now=fixed_clock())
    out = {kind: make_sample(store, directory, kind, f"S-{i + 1}")
           for i, kind in enumerate(SAMPLES)}
    yield out
    store.close()
