"""Bench procedures run by the engine (UI-free, cooperative, resumable).

* ``calibrate-speed`` -- :class:`CalibrateSpeed`: n(Vc) regression (G3) + stop threshold;
* ``calibrate-discharge`` -- :class:`CalibrateDischarge`: q(n, L) regression (G4);
* ``flowmeter-accuracy`` -- :class:`FlowmeterAccuracy`: Hall-derived vs weighed (G Table 3);
* ``constant-speed`` -- :class:`ConstantSpeed`: θ at fixed ground speeds (G §5.2, G17);
* ``commission`` -- :class:`Commission`: the guided I/O check of a bench (PLC program,
  watchdog, DA, sensors, motor thresholds, scale) that real benches need before a run;
* ``identify`` -- :class:`Identify`: the plant (motor gain, lag, dead zone; the liquid
  line's K, T, tau) from the rig's own records, saved as a plant-model version;
* ``sequence`` -- :class:`Sequence`: a scripted sequence of targets, holds, ground-speed
  traces and operator waits with per-step metrics (``fertibench sequence run FILE``);
* ``compare-bench`` -- :class:`CompareBench`: controllers compared by steps from rest on
  the bench (granular or liquid), measured and true metrics, a verdict.

Engine use::

    meta = run_meta(name, options_for(name, options_dict))     # + the engine's own meta
    store.create_run(run_id, name, rig=..., config_hash=..., meta=meta, ...)
    proc = create(name, store, run_id)        # or resume(store, run_id) after a restart
    proc.startup(ctx); ...; proc.step(ctx) every cycle; proc.shutdown(ctx, reason)

The contract (:class:`ProcedureContext`, lifecycle, events) is in :mod:`.base`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from app.engine.procedures._options import ProcedureOptions
from app.engine.procedures.base import (
    ConfirmRequired,
    InputRequest,
    ProcedureContext,
    ProcedureEvent,
    Progress,
    WeightRequest,
    join_log_records,
    run_meta,
)
from app.engine.procedures.calibration_save import apply_coefficients, calibration_diff
from app.engine.procedures.commission import Commission, CommissionOptions
from app.engine.procedures.compare_bench import CompareBench, CompareBenchOptions
from app.engine.procedures.constant_speed import ConstantSpeed, ConstantSpeedOptions
from app.engine.procedures.discharge_calibration import (
    CalibrateDischarge,
    CalibrateDischargeOptions,
)
from app.engine.procedures.flowmeter import FlowmeterAccuracy, FlowmeterAccuracyOptions
from app.engine.procedures.identify import Identify, IdentifyOptions
from app.engine.procedures.procedure import Procedure
from app.engine.procedures.sequence import Sequence, SequenceOptions
from app.engine.procedures.speed_calibration import CalibrateSpeed, CalibrateSpeedOptions
from app.engine.procedures.weighing import WeightCheck, validate_weight
from app.engine.store import NotFound, Store
from control.text import Msg

__all__ = ["PROCEDURES", "create", "resume", "options_for", "run_meta", "join_log_records",
           "Procedure",
           "ProcedureContext", "ProcedureEvent", "Progress", "InputRequest", "WeightRequest",
           "ConfirmRequired", "WeightCheck", "validate_weight", "calibration_diff",
           "apply_coefficients", "CalibrateSpeed", "CalibrateSpeedOptions",
           "CalibrateDischarge", "CalibrateDischargeOptions", "FlowmeterAccuracy",
           "FlowmeterAccuracyOptions", "ConstantSpeed", "ConstantSpeedOptions", "Commission",
           "CommissionOptions", "Identify", "IdentifyOptions", "Sequence",
           "SequenceOptions", "CompareBench", "CompareBenchOptions"]

PROCEDURES: dict[str, type[Procedure]] = {
    cls.name: cls for cls in (CalibrateSpeed, CalibrateDischarge, FlowmeterAccuracy,
                              ConstantSpeed, Commission, Identify, Sequence,
                              CompareBench)}
"""Procedure name (the run's ``kind``) -> class."""


def _cls(name: str) -> type[Procedure]:
    cls = PROCEDURES.get(name)
    if cls is None:
        raise ValueError(Msg("procedure must be one of {choices}, got {name!r}",
                             choices=', '.join(PROCEDURES), name=name))
    return cls


def options_for(name: str, data: Mapping[str, Any] | None = None) -> ProcedureOptions:
    """Validated options of procedure ``name`` from a dict (``None``: the defaults)."""
    return _cls(name).options_type.from_dict(data)


def create(name: str, store: Store, run_id: str,
           options: ProcedureOptions | Mapping[str, Any] | None = None) -> Procedure:
    """A procedure for an existing run ``run_id`` (created with :func:`run_meta`)."""
    cls = _cls(name)
    if options is not None and not isinstance(options, ProcedureOptions):
        options = cls.options_type.from_dict(options)
    return cls(store, run_id, options)


def resume(store: Store, run_id: str) -> Procedure:
    """The procedure of run ``run_id`` with its stored options, continuing at the first
    missing point."""
    try:
        kind = store.run(run_id).kind
    except NotFound:
        raise ValueError(Msg("run_id {run_id!r}: no such run in the store", run_id=run_id)) from None
    return create(kind, store, run_id, None)
