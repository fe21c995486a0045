"""A fake link whose frozen telemetry shows a procedure awaiting an input.

``ProcedureFakeLink(awaiting=...)``: the frozen manual-run frames of ``FakeLink`` turned
into a ``constant-speed`` procedure run (mode ``procedure``, the telemetry's
``procedure`` entry as ``EngineProcedureContext.describe`` gives it) waiting for
``awaiting``; ``procedure_input`` answers like the engine's command handler (a weight
outside ±50 % without ``confirm`` -> ``confirm_required``; an accepted weight -> the
point, with θ from ``validate_weight``).
"""

from __future__ import annotations

from typing import Any

from app.engine import history
from app.engine.ipc import EngineError
from app.engine.paths import data_dir
from app.engine.procedures.weighing import parse_weight_input
from app.engine.store import Store
from app.reports import default_store_path
from control.text import Msg
from tests.app.tui.fakes import CLIENT_ID, FakeLink, frozen_telemetry

RUN_ID = "constant-speed-20250101-101500-ab12"
POINT_KEY = "cs:v3:q719"
EXPECTED_G = 119.83333333333333  # 719 g/min for a 10 s catch


def run_what(run: int = 1, total: int = 1, repetition: int = 1) -> Msg:
    """The constant-speed point's name as the engine words it (constant_speed.py)."""
    return Msg("run {run}/{total} ({speed_kmh:g} km/h, {target_g_min:g} g/min, "
               "#{repetition})", run=run, total=total, speed_kmh=3, target_g_min=719,
               repetition=repetition)


#: The texts below are the engine's own (app/engine/procedures/weighing.py, catch.py),
#: with their codes: the client renders them in its language.
WEIGHT_AWAITED = {
    "accepts": ["weight"],
    "prompt": Msg("{what}: {why}. Type the catch mass", what=run_what(),
                  why=Msg("typed weights ('Use the scale' is off)")),
    "required": True, "point_key": POINT_KEY,
    "repetition": 1, "expected_g": EXPECTED_G, "proposed": None}

SCALE_POLLING = {
    "accepts": ["weight"],
    "prompt": Msg("{what}: weighing on the scale; or type the mass", what=run_what()),
    "required": False, "point_key": POINT_KEY, "repetition": 1,
    "expected_g": EXPECTED_G, "proposed": {"mass_g": 87.4, "stable": False}}


def procedure_info(awaiting: dict[str, Any] | None, **over: Any) -> dict[str, Any]:
    info = {"name": "constant-speed", "run_id": RUN_ID,
            "state": "waiting_input" if awaiting and awaiting.get("required") else "running",
            "step": Msg("{what}: type the catch mass ({why})", what=run_what(),
                        why=Msg("typed weights ('Use the scale' is off)")),
            "fraction": 0.5, "countdown_s": None, "points_done": 0, "points_total": 1,
            "awaiting": awaiting}
    info.update(over)
    return info


class ProcedureFakeLink(FakeLink):
    """``FakeLink`` with a procedure in its telemetry (see module doc)."""

    def __init__(self, awaiting: dict[str, Any] | None = None, *,
                 info: dict[str, Any] | None = None, **kwargs: Any) -> None:
        frames = frozen_telemetry()
        proc = info if info is not None else procedure_info(awaiting)
        for frame in frames:
            frame["run_id"] = RUN_ID
            frame["procedure"] = proc
        kwargs.setdefault("controller", CLIENT_ID)
        super().__init__(frames, mode="procedure", **kwargs)
        self.awaiting = awaiting
        self.started: list[dict[str, Any]] = []

    def _procedure_start(self, **args: Any) -> dict[str, Any]:
        self.started.append(args)
        return {"run_id": RUN_ID}

    def _procedure_abort(self, run_id: str) -> dict[str, Any]:
        return {}

    # The records, as the engine answers them from its store (app.engine.history) --
    # here the bench database in the test's data directory.
    def _store(self) -> Store:
        return Store(default_store_path())

    def _write_report(self, run_id: str | None = None, lang: str = "en") -> dict[str, Any]:
        with self._store() as store:
            run_id = run_id or history.latest_procedure_run(store)
            if run_id is None:
                raise EngineError("no procedure run yet: start one first")
            path = history.write_report(store, run_id, data_dir() / "reports", lang)
        return {"run_id": run_id, "path": str(path)}

    def _procedure_runs(self, limit: int = 30, resumable: bool = True) -> dict[str, Any]:
        with self._store() as store:
            return {"runs": history.procedure_runs(store, limit, resumable)}

    def _run_points(self, run_id: str) -> dict[str, Any]:
        with self._store() as store:
            return {"points": history.run_points(store, run_id)}

    def _procedure_input(self, run_id: str, kind: str, data: dict[str, Any]) -> dict[str, Any]:
        if run_id != RUN_ID:
            raise EngineError(f"run_id: no procedure {run_id!r} is running")
        if kind != "weight":
            return {"accepted": True, "point": None}
        body = {k: v for k, v in data.items() if k not in ("point_key", "repetition")}
        try:
            check = parse_weight_input(body, EXPECTED_G, 6200.0)
        except ValueError as exc:
            if type(exc).__name__ == "ConfirmRequired":
                return {"accepted": False, "confirm_required": str(exc)}
            raise EngineError(str(exc)) from None
        return {"accepted": True, "point": {
            "type": "constant_speed", "speed_kmh": 3.0, "target_g_min": 719.0,
            "weighed_g": check.mass_g, "expected_g": EXPECTED_G, "theta_pct": check.theta_pct,
            "weight_source": "typed"}}
