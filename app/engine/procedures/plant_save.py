"""Saving an identified plant model and making it live only after a confirmed diff
(as :func:`app.engine.procedures.calibration_save.save_and_activate` does for a
calibration): an override with a reason when the fit failed a check, a new
plant-model version (:mod:`app.engine.plant_models`), the diff against what the
controller assumes now, and activation on an ``activate`` input with
``{"activate": true}``. Re-entered after a restart it finds the version already saved
for the run and does not save it twice.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from app.engine.plant_models import PLANT_KIND, plant_diff, save_plant_model
from app.engine.procedures._text import joined
from app.engine.procedures.base import InputRequest, Steps
from app.engine.procedures.calibration_save import check_activate, check_reason
from control.text import Msg

if TYPE_CHECKING:
    from app.engine.procedures.procedure import Procedure


def save_and_activate_plant(proc: Procedure, coefficients: dict[str, Any],
                            data: dict[str, Any], r2: float, problems: list[str],
                            ci: dict[str, float]) -> Steps:
    """Override (if ``problems``), save, confirm the diff, activate; returns
    ``{"plant_model_version", "activated", "override_reason"}``."""
    store, run_id = proc.store, proc.run_id
    saved = [c for c in store.calibrations(PLANT_KIND)
             if isinstance(c.data, dict) and c.data.get("run_id") == run_id]
    reason = saved[0].override_reason if saved else None
    if problems and not saved:
        text = joined(problems)
        proc._set_step(Msg("fit needs an override to be saved"))
        proc._emit("warning", text)
        _, body = yield from proc._ask(
            InputRequest(("override",), Msg("{problems}. Saving needs an override with a "
                                            "reason (or abort to discard)", problems=text),
                         proposed={"problems": problems}),
            lambda k, d: (check_reason(d), None)[1])
        reason = check_reason(body)
    if saved:
        version = saved[0].version
    else:
        version = save_plant_model(store, coefficients, {**data, "run_id": run_id}, r2=r2,
                                   note=Msg("{procedure} run {run_id}", procedure=proc.name,
                                            run_id=run_id), override_reason=reason)
    activated = bool(store.calibration(version).active)
    if not activated:
        diff = {"version": version, "kind": PLANT_KIND, "r2": r2,
                "coefficients": plant_diff(proc.ctx.plant_model, coefficients, ci)}
        proc._set_step(Msg("plant model version {version} saved: make it live?",
                           version=version))
        _, body = yield from proc._ask(
            InputRequest(("activate",), Msg("Plant model saved as version {version} (not "
                                            "live). Compare it with what the controller "
                                            "assumes, then make it live or keep the current "
                                            "one", version=version), proposed=diff),
            lambda k, d: (check_activate(d), None)[1])
        if check_activate(body):
            proc.ctx.activate_plant_model(version)
            activated = True
    return {"plant_model_version": version, "activated": activated,
            "override_reason": reason}
