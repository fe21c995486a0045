"""Runs and their records: the per-cycle CSVs, the store rows and the run summaries.

The engine session is a run of its own (kind ``session``) whose CSV (gzip-compressed,
``session-*.csv.gz``) holds every cycle of the engine's life; each mode run (manual,
auto, a procedure) has its own CSV too, holding its cycles, so a run's log stands alone
(a report re-renders from it). Every record carries the config hash, the calibration
version and the seed.

Summary of a run (returned when it ends, kept for ``run_summary``): the last target,
the mean actual flow over the last half of the run, the error %, the run's lateness
p99 and overruns, and the alarm codes raised during it.
"""

from __future__ import annotations

import time
import uuid
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from app import __version__
from app.config import Config
from app.engine.recorder import Column, CycleRecorder
from app.engine.store import Store

COMMON = [
    Column("t_s", "s", "engine clock at the start of the cycle"),
    Column("cycle", "1", "cycle index since the engine started", "int"),
    Column("mode", "-", "stop | manual | auto | procedure", "str"),
    Column("lateness_ms", "ms", "cycle start minus its deadline"),
    Column("overrun", "-", "cycle started more than one period late", "bool"),
    Column("comms_ok", "-", "every device answered this cycle", "bool"),
    Column("faults", "-", "codes of unacknowledged alarms, ';'-separated", "str"),
    Column("rejected", "-", "why this cycle's read was not used (implausible register; "
           "empty: it was used)", "str"),
    Column("procedure_record", "-", "procedure points/results emitted this cycle (JSON array)",
           "str"),
]
GRANULAR = [
    Column("target_rate_kg_ha", "kg/ha", "auto-mode target rate"),
    Column("target_rate_kg_h", "kg/h", "manual-mode target (total over all motors)"),
    Column("speed_1_kmh", "km/h", "ground speed, wheel sensor 1 (1 s window, G1)"),
    Column("speed_2_kmh", "km/h", "ground speed, wheel sensor 2"),
    Column("speed_kmh", "km/h", "ground speed used (larger, or the fixed bench speed)"),
    Column("target_flow_g_min", "g/min", "target discharge per motor (G2)"),
    Column("target_speed_rpm", "r/min", "target shaft speed (inverse G4)"),
    Column("target_voltage_v", "V", "feed-forward voltage (inverse G3)"),
    Column("shaft_pulses", "1", "shaft pulses since the engine started", "int"),
    Column("shaft_speed_rpm", "r/min", "shaft speed from the Hall edge period (G5)"),
    Column("flow_g_min", "g/min", "actual discharge per motor from the shaft speed (G4)"),
    Column("voltage_v", "V", "control voltage commanded (or applied, PLC-side)"),
    Column("pid_p", "V", "PID proportional term"),
    Column("pid_i", "V", "PID integral term"),
    Column("pid_d", "V", "PID derivative term"),
    Column("pid_ff", "V", "feed-forward term"),
    Column("target_limited", "-", "auto target held at a calibration limit", "bool"),
    Column("predicted_speed_rpm", "r/min", "predictive controller: model speed now"),
    Column("bias_rpm", "r/min", "predictive controller: estimated n(Vc) bias"),
    Column("model_lag_s", "s", "predictive controller: estimated motor lag"),
    Column("model_gain_error_pct", "%", "predictive controller: estimated n(Vc) gain error"),
    Column("segment", "1", "schedule segment in use (closed loop)", "int"),
    Column("control_mode", "1", "controller cycle: 0 off, 1 open loop, 2 closed loop", "int"),
    Column("plc_clock_ms", "ms", "PLC clock register (raw, wraps at 2^32)", "int"),
    Column("shaft_count_raw", "1", "shaft pulse counter register (raw)", "int"),
    Column("shaft_period_raw", "0.1 ms", "last shaft edge period register (0 = none)", "int"),
    Column("shaft_edge_raw", "0.1 ms", "time of the last shaft edge register (raw)", "int"),
    Column("true_shaft_speed_rpm", "r/min", "simulator truth: shaft speed (empty on real "
           "devices)"),
    Column("true_flow_g_min", "g/min", "simulator truth: discharge per motor (empty on "
           "real devices)"),
]
LIQUID = [
    Column("target_flow_m3_h", "m^3/h", "target flow"),
    Column("flow_m3_h", "m^3/h", "flowmeter reading"),
    Column("frequency_hz", "Hz", "VFD frequency commanded"),
    Column("pid_p", "1", "unused on the liquid rig"),
    Column("pid_i", "1", "unused on the liquid rig"),
    Column("pid_d", "1", "unused on the liquid rig"),
    Column("pid_ff", "1", "unused on the liquid rig"),
]


def utc_now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def new_run_id(kind: str) -> str:
    return f"{kind}-{datetime.now(UTC):%Y%m%d-%H%M%S}-{uuid.uuid4().hex[:4]}"


class RunBook:
    """The session run, the current mode run, their recorders, and the store."""

    def __init__(self, cfg: Config, store: Store, data_dir: Path, *,
                 calibration_version: int | None,
                 calibration_versions: dict[str, int] | None = None,
                 controller: dict[str, Any] | None = None) -> None:
        self.cfg = cfg
        self.store = store
        self.runs_dir = Path(data_dir) / "runs"
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        self.calibration_version = calibration_version
        self.calibration_versions = calibration_versions or {}
        #: The controller every run records: kind, schedule source and version, gains.
        self.controller = controller or {}
        self.columns = COMMON + (GRANULAR if cfg.bench.rig == "granular" else LIQUID)
        self.session_id = new_run_id("session")
        self._session = self._open(self.session_id, "session", {})
        self.run_id: str | None = None
        self._run: CycleRecorder | None = None
        self._stats: dict[str, list] = {}
        self._run_start_s = 0.0
        self._alarm_ids_before = 0
        self.summaries: dict[str, dict[str, Any]] = {}
        #: The newest operator and material a run recorded (the store's once; then each
        #: new run's): ``status`` asks for them often and never waits on the database.
        self._last_people = store.last_people()

    @property
    def current_run_id(self) -> str:
        return self.run_id or self.session_id

    def people_defaults(self) -> dict[str, str]:
        """``operator_default``/``material_default``: what a procedure start offers --
        the last ones a run recorded, else the config's ``[bench]`` values."""
        b, last = self.cfg.bench, self._last_people
        return {"operator_default": last.get("operator") or b.operator,
                "material_default": last.get("material") or b.material}

    def _open(self, run_id: str, kind: str, meta: dict[str, Any], *,
              resume: bool = False, operator: str | None = None,
              material: str | None = None) -> CycleRecorder:
        b = self.cfg.bench
        operator = b.operator if operator is None else operator
        material = b.material if material is None else material
        # The session log holds every cycle of the engine's life, the runs' too: gzip
        # keeps a day at the bench (or a 54-catch test at --time-scale max) small.
        path = self.runs_dir / (f"{run_id}.csv.gz" if kind == "session" else f"{run_id}.csv")
        if resume:  # the first segment's log stays as it was; this one gets its own file
            n = 1
            while (self.runs_dir / f"{run_id}.resume{n}.csv").exists():
                n += 1
            path = self.runs_dir / f"{run_id}.resume{n}.csv"
            self.store.reopen_run(run_id)
        else:
            self.store.create_run(run_id, kind, rig=b.rig, config_hash=self.cfg.hash,
                                  calibration_version=self.calibration_version,
                                  seed=self.cfg.simulator.seed if b.simulated else None,
                                  operator=operator or None, material=material or None,
                                  meta={"bench": b.name, "gate_mm": self.cfg.machine.gate_mm,
                                        "software_version": __version__,
                                        "calibration_versions": self.calibration_versions,
                                        "controller": self.controller,
                                        **meta}, log_path=str(path))
        header = {"started_at": utc_now(), "config_hash": self.cfg.hash,
                  "calibration_version": self.calibration_version,
                  "seed": self.cfg.simulator.seed if b.simulated else None,
                  "kind": kind, "rig": b.rig, "bench": b.name, "simulated": b.simulated,
                  "operator": operator, "material": material,
                  "gate_mm": self.cfg.machine.gate_mm, "software_version": __version__,
                  "calibration_versions": self.calibration_versions,
                  "controller": self.controller, **meta}
        # Flush by real time: at --time-scale max a second of engine time is ~10 ms.
        return CycleRecorder(path, self.columns, run_id, header, now_s=time.monotonic)

    def start_run(self, kind: str, t_s: float, meta: dict[str, Any], *,
                  resume_run_id: str | None = None, operator: str | None = None,
                  material: str | None = None) -> str:
        """A new run (or ``resume_run_id`` reopened); returns its id. ``operator`` and
        ``material`` (``None``: the config's; a resumed run keeps its own)."""
        if self.run_id is not None:
            self.end_run("aborted", t_s)
        self.run_id = resume_run_id or new_run_id(kind)
        if resume_run_id is not None:
            run = self.store.run(resume_run_id)
            operator, material = run.operator or "", run.material or ""
        self._run = self._open(self.run_id, kind, meta, resume=resume_run_id is not None,
                               operator=operator, material=material)
        for key, value in (("operator", operator), ("material", material)):
            if value:
                self._last_people[key] = value
        self._stats = {"t": [], "flow": [], "target": [], "lateness": [], "overrun": []}
        self._run_start_s = t_s
        self._alarm_ids_before = max((a.id for a in self.store.alarms()), default=0)
        return self.run_id

    def record(self, row: dict[str, Any], *, measured: bool = True) -> None:
        """Append a cycle's row to the session (and run) log; ``measured=False``: a
        period that had no cycle (the loop overran), logged but not in the statistics."""
        self._session.append(row)
        self._session.flush_if_due()
        if self._run is not None:
            self._run.append(row)
            self._run.flush_if_due()
            if not measured:
                return
            s = self._stats
            s["t"].append(row["t_s"])
            s["flow"].append(row.get("flow_g_min", row.get("flow_m3_h")) or 0.0)
            s["target"].append(row.get("target_flow_g_min", row.get("target_flow_m3_h")) or 0.0)
            s["lateness"].append(row["lateness_ms"])
            s["overrun"].append(bool(row["overrun"]))

    def run_meta(self, run_id: str) -> dict[str, Any]:
        return self.store.run(run_id).meta

    def end_run(self, status: str, t_s: float) -> dict[str, Any]:
        """Close the current run; returns its summary (empty dict if none was open)."""
        if self.run_id is None or self._run is None:
            return {}
        run_id, s = self.run_id, self._stats
        self._run.close()
        self.store.end_run(run_id, status)
        summary = self._summary(run_id, status, t_s, s)
        self.summaries[run_id] = summary
        self.run_id, self._run = None, None
        return summary

    def _summary(self, run_id: str, status: str, t_s: float, s: dict[str, list]) -> dict:
        t = np.asarray(s["t"], dtype=float)
        flow = np.asarray(s["flow"], dtype=float)
        target = np.asarray(s["target"], dtype=float)
        unit = "g_min" if self.cfg.bench.rig == "granular" else "m3_h"
        out: dict[str, Any] = {"run_id": run_id, "status": status,
                               "duration_s": float(t_s - self._run_start_s),
                               "cycles": int(t.size)}
        if t.size:
            half = t >= t[0] + (t[-1] - t[0]) / 2
            tgt, mean = float(target[-1]), float(flow[half].mean())
            out[f"target_flow_{unit}"] = tgt
            out[f"mean_flow_{unit}"] = mean
            out["error_pct"] = (mean - tgt) / tgt * 100 if tgt else None
            out["lateness_p99_ms"] = float(np.percentile(s["lateness"], 99))
            out["overruns"] = int(sum(s["overrun"]))
        alarms = [a for a in self.store.alarms(run_id)]
        out["alarms"] = [a.code for a in alarms]
        return out

    def close(self, t_s: float) -> None:
        self.end_run("aborted", t_s)
        self._session.close()
        self.store.end_run(self.session_id, "completed")
