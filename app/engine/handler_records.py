"""The engine handler's commands on the bench's records: finished runs, stored
procedure runs and their points and reports, schedule versions (docs/engine-protocol.md).

Read on the IPC command thread (the store has its own lock), except what changes the
running controller, which runs on the loop thread. A mixin of
:class:`app.engine.handler.EngineHandler`; the TUI reaches the records only through
these (it never opens the store).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from app.engine import history
from app.engine.ipc import CommandError
from app.engine.plant_models import plant_model
from app.engine.rigs import GranularRig
from app.engine.schedules import describe_versions, schedule_diff, schedule_version
from app.engine.store import NotFound
from app.i18n import DEFAULT, LANGUAGES, normalize
from control.text import Msg

if TYPE_CHECKING:
    from app.engine.core import Engine

T = TypeVar("T")


def _run_id(args: dict[str, Any]) -> str:
    run_id = args.get("run_id")
    if not isinstance(run_id, str) or not run_id:
        raise CommandError(Msg("run_id must be a run id (text), got {run_id!r}", run_id=run_id))
    return run_id


class RecordCommands:
    """``cmd_*`` methods on the records (mixed into EngineHandler)."""

    engine: Engine

    def _on_loop(self, fn: Callable[[], T]) -> T:
        return self.engine.submit(fn)

    def cmd_procedure_runs(self, args: dict) -> dict:
        """Recent procedure runs (only resumable ones unless ``resumable`` is false)."""
        limit = args.get("limit", 30)
        if isinstance(limit, bool) or not isinstance(limit, int) or not (
                1 <= limit <= history.MAX_RUNS):
            raise CommandError(Msg("limit must be a whole number within [1, {MAX_RUNS}], got "
                                   "{limit!r}",
                                   MAX_RUNS=history.MAX_RUNS, limit=limit))
        resumable = args.get("resumable", True)
        if not isinstance(resumable, bool):
            raise CommandError(Msg("resumable must be true or false, got {resumable!r}",
                                   resumable=resumable))
        return {"runs": history.procedure_runs(self.engine.runbook.store, limit, resumable)}

    def cmd_run_points(self, args: dict) -> dict:
        """The points stored for a run (a client that attached to a procedure mid-way)."""
        run_id = _run_id(args)
        try:
            return {"points": history.run_points(self.engine.runbook.store, run_id)}
        except NotFound:
            raise CommandError(Msg("run_id: no run {run_id!r} in this bench's store",
                                   run_id=run_id)) from None

    def cmd_write_report(self, args: dict) -> dict:
        """Render a procedure run's HTML report into ``<data dir>/reports`` (the newest
        procedure run without ``run_id``) in ``lang`` (the client's; default English);
        the path is the engine machine's."""
        store = self.engine.runbook.store
        if "run_id" in args:
            run_id = _run_id(args)
        else:
            latest = history.latest_procedure_run(store)
            if latest is None:
                raise CommandError(Msg("no procedure run yet: start one first"))
            run_id = latest
        lang = args.get("lang", DEFAULT)
        if not isinstance(lang, str) or normalize(lang) is None:
            raise CommandError(Msg("lang must be one of {choices}, got {lang!r}",
                                   choices=", ".join(LANGUAGES), lang=lang))
        path = history.write_report(store, run_id, Path(store.path).parent / "reports",
                                    normalize(lang) or DEFAULT)
        return {"run_id": run_id, "path": str(path)}

    def cmd_run_summary(self, args: dict) -> dict:
        run_id = args.get("run_id")
        summary = (self.engine.runbook.summaries.get(run_id) if isinstance(run_id, str)
                   else None)  # not a run id (an unhashable one would raise TypeError)
        if summary is None:
            raise CommandError(Msg("run_id: no finished run {run_id!r} in this engine session",
                                   run_id=run_id))
        return summary

    def cmd_schedule_versions(self, args: dict) -> dict:
        """Stored schedule versions, newest first, each with its diff against the one
        that runs (the parameters page lists them; the TUI never opens the store)."""
        e = self.engine
        store = e.runbook.store
        running = getattr(e.rig, "schedule", None)
        out = []
        for row in describe_versions(store):
            try:
                schedule = schedule_version(store, row["version"])
            except ValueError:
                continue
            diff = schedule_diff(running, schedule) if running is not None else []
            out.append({**{k: row[k] for k in ("version", "created_at", "note", "active")},
                        "diff": diff})
        return {"live": e.runbook.controller.get("schedule_version"), "versions": out,
                "kind": e.runbook.controller.get("kind")}

    def cmd_plant_model_activate(self, args: dict) -> dict:
        """Make a stored identified plant model live (store + the running controller's
        model; app.engine.plant_models), with the motor stopped."""
        version = args.get("version")
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            raise CommandError(Msg("version must be a plant-model version (integer >= 1), got "
                                   "{version!r}",
                                   version=version))
        e = self.engine
        try:
            model = plant_model(e.runbook.store, version)
        except (NotFound, ValueError) as exc:
            raise CommandError(Msg("version: {exc}", exc=exc)) from None
        if model.get("rig") != e.cfg.bench.rig:
            raise CommandError(Msg("version: {version} is a model of the {model_rig} rig; this "
                                   "bench is {rig}",
                                   version=version, model_rig=model.get('rig'), rig=e.cfg.bench.rig))
        if e.mode != "stop":
            raise CommandError(Msg("plant_model_activate: stop the {mode} run first (the "
                                   "controller's model changes)",
                                   mode=e.mode))
        self._on_loop(lambda: e.procedure_context.activate_plant_model(version))
        return {"version": version, "model": model}

    def cmd_schedule_activate(self, args: dict) -> dict:
        """Make a stored schedule version live (store + the running predictive controller)."""
        version = args.get("version")
        if isinstance(version, bool) or not isinstance(version, int) or version < 1:
            raise CommandError(Msg("version must be a schedule version (integer >= 1), got "
                                   "{version!r}",
                                   version=version))
        e = self.engine
        store = e.runbook.store
        try:
            schedule = schedule_version(store, version)
        except (NotFound, ValueError) as exc:
            raise CommandError(Msg("version: {exc}", exc=exc)) from None
        if not schedule.predictive:
            raise CommandError(Msg("version: {version} has segments without a correction gain",
                                   version=version))
        rig = e.rig
        if not (isinstance(rig, GranularRig) and rig.predictive):
            raise CommandError(Msg("schedule_activate: the running controller is not the "
                                   "predictive one (controller.kind)"))

        def apply() -> dict:
            store.activate_calibration(version)
            rig.reconfigure(e.cfg, rig.calibration, schedule)
            meta = dict(e.runbook.controller)
            meta.update(schedule_source=f"store version {version}", schedule_version=version,
                        schedule=schedule.to_dict())
            e.runbook.controller = meta
            return meta
        meta = self._on_loop(apply)
        e.publish("event", "params_changed", {"changed": {"schedule_version": [
            None, version]}})
        return {"controller_running": meta}

