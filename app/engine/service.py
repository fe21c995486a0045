"""The engine process: builds the bench from the config and serves clients.

:class:`EngineService` wires clock, lock, store, calibration, devices (the simulated
bench when configured), rig, run book, IPC server and :class:`app.engine.core.Engine`.
``run_foreground`` is ``fertibench engine`` (SIGTERM/SIGINT end it cleanly: safe
state, then records closed, then devices); ``start_background`` runs the same loop in
a thread of the calling process (tests, benchmarks).

The calibration the controller uses is the store's active ``speed`` and ``discharge``
versions (see :func:`active_calibration`); a calibration confirmed later in the store
takes precedence over the config file (it is what the technician measured).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import signal
import threading
import tomllib
from pathlib import Path
from typing import Any

from app.config import Config, controller_kind, read_input_file
from app.engine.clock import ScaledClock, SteppedClock, make_clock
from app.engine.core import Engine
from app.engine.device_setup import open_devices
from app.engine.handler import EngineHandler
from app.engine.ipc import IpcServer
from app.engine.paths import EngineLock, data_dir, socket_path
from app.engine.plant_models import active_plant_model, with_plant_model
from app.engine.procedures.calibration_save import (
    DISCHARGE_KIND,
    SPEED_KIND,
    apply_coefficients,
)
from app.engine.records import RunBook
from app.engine.rig_liquid import LiquidRig
from app.engine.rigs import GranularRig
from app.engine.schedules import active_schedule
from app.engine.store import Store
from control.calibration import Calibration, DischargeFit, SpeedFit
from control.hall_control import HALL_DEFAULT
from control.hall_control import warm_up as warm_up_hall
from control.schedule import PAPER_TABLE2, GainSchedule
from control.text import Msg
from devices.errors import DeviceError
from devices.fx3u import ProgramMismatch

log = logging.getLogger(__name__)


def store_path(base: Path | None = None) -> Path:
    return (base or data_dir()) / "fertibench.sqlite"



def active_calibration(cfg: Config, store: Store) -> tuple[Calibration, dict[str, int]]:
    """The live calibration: the config's ``[calibration]`` with the store's active
    ``speed`` (G3 + stop voltage) and ``discharge`` (G4) versions applied. When the store
    has none, the config's coefficients are saved as the first versions, so every record
    names a version. Returns the calibration and the active version of each kind."""
    c = cfg.calibration
    base = Calibration(
        speed=SpeedFit(c.slope_rpm_per_v, c.intercept_rpm, 1.0),
        discharge=DischargeFit(c.c0_g_min, c.cn_g_min_per_rpm, c.cl_g_min_per_mm, 1.0),
        stop_voltage_v=c.stop_voltage_v, max_voltage_v=c.max_voltage_v)
    seeds = {
        SPEED_KIND: {"slope_rpm_per_v": c.slope_rpm_per_v, "intercept_rpm": c.intercept_rpm,
                     "r2": 1.0, "stop_voltage_v": c.stop_voltage_v},
        DISCHARGE_KIND: {"c0_g_min": c.c0_g_min, "cn_g_min_per_rpm": c.cn_g_min_per_rpm,
                         "cl_g_min_per_mm": c.cl_g_min_per_mm, "r2": 1.0},
    }
    versions: dict[str, int] = {}
    cal = base
    for kind, coefficients in seeds.items():
        active = store.active_calibration(kind)
        if active is None:
            version = store.save_calibration(kind, coefficients, {"source": cfg.source},
                                             note="from the bench config", activate=True)
        else:
            version, coefficients = active.version, active.coefficients
        cal = apply_coefficients(cal, kind, coefficients)
        versions[kind] = version
    newest = max(versions.values())
    return dataclasses.replace(cal, version=str(newest)), versions


def mark_interrupted(store: Store, bench: str) -> list[str]:
    """Runs of this bench still ``running`` belong to an engine that died (we hold the
    bench's lock now): mark them ``interrupted``, so a procedure run can be resumed."""
    stale = [r.id for r in store.runs(limit=1000)
             if r.status == "running" and r.meta.get("bench", bench) == bench]
    for run_id in stale:
        store.end_run(run_id, "interrupted")
        log.warning("run %s was left running by a dead engine: marked interrupted", run_id)
    return stale


def load_schedule(path: str) -> GainSchedule:
    """A schedule TOML written by ``fertibench tune --out``."""
    if not path:
        raise ValueError(Msg("controller.schedule_file: no schedule file given"))
    try:
        data = tomllib.loads(read_input_file(path, "controller.schedule_file"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(Msg("controller.schedule_file: {path} is not valid TOML: {exc}",
                             path=path, exc=exc)) from None
    try:
        return GainSchedule.from_dict(data)
    except ValueError as exc:
        raise ValueError(Msg("controller.schedule_file: {path}: {exc}", path=path, exc=exc)) from None


def resolve_schedule(cfg: Config, store: Store) -> tuple[GainSchedule | None, dict[str, Any]]:
    """The schedule the configured controller runs and what to record about it.

    ``predictive``: the store's active schedule version (``tune --save``, confirmed), else
    ``schedule_file``, else the built-in :data:`control.hall_control.HALL_DEFAULT`.
    ``segmented``: ``schedule_file`` or ``schedule_preset`` (G Table 2), never a silent
    default. ``pid``: no schedule. The returned meta (kind, source, version, segments)
    goes into every run's record.
    """
    c = cfg.controller
    kind = controller_kind(cfg)
    meta: dict[str, Any] = {"kind": kind, "side": c.side}
    if kind == "pid":
        meta["gains"] = {"kp": c.kp, "ki_per_s": c.ki_per_s, "kd_s": c.kd_s}
        return None, meta
    if kind not in ("predictive", "segmented"):
        return None, meta
    schedule: GainSchedule | None = None
    if kind == "predictive":
        version, stored = active_schedule(store)
        if version is not None:
            schedule = stored
            meta.update(schedule_source=f"store version {version}", schedule_version=version)
    if schedule is None and c.schedule_file:
        schedule = load_schedule(c.schedule_file)
        meta.update(schedule_source=f"file {c.schedule_file}", schedule_version=None)
    if schedule is None and c.schedule_preset == "paper-table2":
        schedule = PAPER_TABLE2
        meta.update(schedule_source="preset paper-table2", schedule_version=None)
    if schedule is None and kind == "predictive":
        schedule = HALL_DEFAULT
        meta.update(schedule_source="built-in HALL_DEFAULT", schedule_version=None)
    if schedule is None:
        raise ValueError(Msg("controller.schedule_file: kind 'segmented' needs a schedule "
                             "(schedule_file or schedule_preset = 'paper-table2')"))
    if kind == "predictive" and not schedule.predictive:
        raise ValueError(Msg("controller.schedule_file: {source} has segments without a "
                             "correction gain; kind 'predictive' needs a schedule from "
                             "'fertibench tune --method robust'",
                             source=meta['schedule_source']))
    meta["schedule"] = schedule.to_dict()
    return schedule, meta


def _refuse_foreign_program(devices: Any) -> None:
    """At connect: a PLC that answers with another program version stops the engine
    here (``ValueError`` naming both versions). One that does not answer yet is checked
    by the loop when it does (``Engine._verify_program``)."""
    if devices.plc is None:
        return
    try:
        devices.plc.check_program()
    except ProgramMismatch as exc:
        raise ValueError(Msg("connect refused: {exc}", exc=exc)) from None
    except DeviceError:
        pass


class EngineService:
    """Everything one engine process owns (see the module docstring)."""

    def __init__(self, cfg: Config, *, time_scale: float | str | None = None,
                 socket: str | os.PathLike | None = None,
                 data: str | os.PathLike | None = None) -> None:
        self._cfg = cfg
        self.time_scale = time_scale
        self.clock = make_clock(time_scale, cfg.bench.simulated)
        self.socket_path = Path(socket) if socket else socket_path(cfg.bench.name)
        self.data_dir = Path(data) if data else data_dir()
        self.lock = EngineLock(cfg.bench.name, socket=self.socket_path)
        self._thread: threading.Thread | None = None
        self.engine: Engine | None = None
        self.server: IpcServer | None = None
        self._parts: list[Any] = []

    @property
    def cfg(self) -> Config:
        """The live configuration: the engine's once it runs (``set_params`` changes it
        there), else the one this service was built with."""
        return self.engine.cfg if self.engine is not None else self._cfg

    def _build(self) -> Engine:
        cfg = self._cfg
        self.lock.acquire()  # EngineAlreadyRunning names the running engine
        try:
            self.store = Store(store_path(self.data_dir))
            self._parts.append(self.store)
            mark_interrupted(self.store, cfg.bench.name)
            lab = self._start_lab_shipper(cfg)
            calibration, versions = active_calibration(cfg, self.store)
            # An active identified model: the live configuration carries its lag, the
            # predictive controller's model its n(Vc) (app.engine.plant_models).
            plant = active_plant_model(self.store, cfg.bench.rig)[1]
            cfg = self._cfg = with_plant_model(cfg, plant)
            schedule, controller_meta = resolve_schedule(cfg, self.store)
            if controller_kind(cfg) == "predictive":
                warm_up_hall()  # compiled (or loaded) before the first cycle depends on it
            stepped = isinstance(self.clock, SteppedClock)
            self.devices = open_devices(cfg, self.clock.now_s, ticking=not stepped)
            self._parts.append(self.devices)
            if isinstance(self.clock, SteppedClock) and self.devices.sim is not None:
                self.clock.add_listener(self.devices.sim.advance_to)
            if isinstance(self.clock, ScaledClock) and self.clock.scale > 1.0 \
                    and self.devices.sim is not None:
                self.devices.sim.follow_requests()  # exact at 10x too
            _refuse_foreign_program(self.devices)
            latency_scale = self.clock.scale if isinstance(self.clock, ScaledClock) else 1.0
            rig = (GranularRig(cfg, self.devices, calibration, schedule,
                               latency_scale=latency_scale, plant_model=plant)
                   if cfg.bench.rig == "granular"
                   else LiquidRig(cfg, self.devices, plant_model=plant, blocking_compute=stepped))
            if isinstance(rig, LiquidRig):
                self._parts.append(rig)  # its teardown waits for a bat-algorithm tuning
            # Records name the newest active version; the run meta holds both kinds'.
            runbook = RunBook(cfg, self.store, self.data_dir,
                              calibration_version=max(versions.values()),
                              calibration_versions=versions,
                              controller=controller_meta)
            # The engine first (publishing goes nowhere until the server exists), then
            # the handler on the finished engine, then the server.
            engine = Engine(cfg, clock=self.clock, devices=self.devices, rig=rig,
                            runbook=runbook, publish=self._publish)
            self.engine = engine
            if lab is not None:
                engine.lab_status = lab.status
            self.handler = EngineHandler(engine, self.socket_path)
            self.server = IpcServer(self.socket_path, self.handler)
            self.server.start()
            return engine
        except BaseException:
            self._teardown()
            raise

    def _start_lab_shipper(self, cfg: Config) -> Any:
        """With ``[lab]`` configured, the thread that replicates the store (started
        before the first cycle; closed before the store)."""
        if not cfg.lab.configured:
            return None
        from app.lab.shipper import LabShipper  # psycopg only on a bench with a lab

        shipper = LabShipper(cfg.lab, store_path(self.data_dir), cfg.bench.name).start()
        self._parts.append(shipper)
        return shipper

    def _publish(self, kind: str, name: str, data: dict[str, Any]) -> None:
        if self.server is None:
            return
        if kind == "telemetry":
            self.server.publish_telemetry(data)
        else:
            self.server.publish_event(name, data)

    def _teardown(self) -> None:
        if self.server is not None:
            self.server.close()
            self.server = None
        for part in reversed(self._parts):
            try:
                part.close()
            except Exception:  # noqa: BLE001 - every part must get its close
                log.exception("closing %r failed", part)
        self._parts.clear()
        if self.lock.held:
            self.lock.release()

    # foreground / background ----------------------------------------------------
    def run_foreground(self) -> int:
        engine = self._build()
        stop = lambda *_: engine.request_stop()  # noqa: E731
        old = {s: signal.signal(s, stop) for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)}
        try:
            engine.run(own_process=True)  # ends in the safe state, records closed
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            self._teardown()
        return 0

    def start_background(self) -> EngineService:
        engine = self._build()

        def loop() -> None:
            try:
                engine.run()
            except Exception:  # noqa: BLE001 - logged; the service tears down below
                log.exception("engine loop failed")
            finally:
                self._teardown()

        self._thread = threading.Thread(target=loop, name="engine-loop", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 10.0) -> None:
        if self.engine is not None:
            self.engine.request_stop()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None

    def __enter__(self) -> EngineService:
        return self.start_background()

    def __exit__(self, *exc: object) -> None:
        self.stop()
