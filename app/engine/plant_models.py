"""Identified plant models are versioned like calibrations: saved by ``identify``, shown
as a diff, live only after confirmation.

A plant-model version is a store record of kind ``plant`` (the calibrations table:
version, created_at, coefficients, data = the run, the residuals and intervals, active
flag). Coefficients:

* granular: ``{"rig": "granular", "gain_rpm_per_v", "offset_rpm", "lag_s",
  "dead_zone_v", "start_voltage_v", "delay_s"}`` (n_ss = gain V + offset above the dead
  zone = stop voltage [V]; motor lag [s]; output latency [s]);
* liquid: ``{"rig": "liquid", "gain", "lag_s", "delay_s"}`` (K, T [s], tau [s]).

What "live" means (decision; what is tuned is what runs): on the granular rig the
predictive controller's *model* becomes the identified plant -- its lag as the live
configuration's ``controller.model_lag_s`` and its n(Vc) line and dead zone in place of
the speed calibration's (:func:`model_calibration`) -- and ``fertibench tune --method
robust --plant identified`` tunes the schedule on exactly that model. The rate chain
(q(n, L), G4: which shaft speed a rate needs) stays the calibration's. The diff shows
the identified line beside the calibration's, so a technician sees when
``calibrate-speed`` disagrees with the motor's dynamics fit. On the liquid rig a model
is saved and shown; ``tune --rig liquid --plant identified`` tunes on it.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from app.config import Config
from app.engine.store import NotFound, Store
from control.calibration import Calibration, SpeedFit
from control.text import Msg

PLANT_KIND = "plant"

GRANULAR_KEYS = ("gain_rpm_per_v", "offset_rpm", "lag_s", "dead_zone_v", "start_voltage_v",
                 "delay_s")
LIQUID_KEYS = ("gain", "lag_s", "delay_s")
_UNITS = {"gain_rpm_per_v": "r/min/V", "offset_rpm": "r/min", "lag_s": "s",
          "dead_zone_v": "V", "start_voltage_v": "V", "delay_s": "s", "gain": "1"}


def save_plant_model(store: Store, coefficients: dict[str, Any], data: dict[str, Any], *,
                     r2: float, note: str = "", override_reason: str | None = None,
                     activate: bool = False) -> int:
    """Store an identified model (inactive unless ``activate``); returns its version."""
    rig = coefficients.get("rig")
    keys = GRANULAR_KEYS if rig == "granular" else LIQUID_KEYS if rig == "liquid" else None
    if keys is None:
        raise ValueError(Msg("plant model: rig must be 'granular' or 'liquid', got {rig!r}",
                             rig=rig))
    missing = [k for k in keys if k not in coefficients]
    if missing:
        raise ValueError(Msg("plant model: {rig} coefficients lack {missing}",
                             rig=rig, missing=', '.join(missing)))
    return store.save_calibration(PLANT_KIND, coefficients, data, r2=r2, note=note,
                                  override_reason=override_reason, activate=activate)


def active_plant_model(store: Store, rig: str) -> tuple[int | None, dict[str, Any] | None]:
    """(version, coefficients) of the active plant model when it is of ``rig``."""
    active = store.active_calibration(PLANT_KIND)
    if active is None or active.coefficients.get("rig") != rig:
        return None, None
    return active.version, dict(active.coefficients)


def plant_model(store: Store, version: int) -> dict[str, Any]:
    """Stored plant model ``version``; ValueError naming it when it is not one."""
    record = store.calibration(version)
    if record.kind != PLANT_KIND:
        raise ValueError(Msg("version: {version} is a {kind} calibration, not a plant model",
                             version=version, kind=record.kind))
    return dict(record.coefficients)


def plant_choice(text: str) -> str | int:
    """``--plant``'s value other than ``nominal``: ``"identified"`` or a version number;
    ValueError naming ``--plant`` otherwise."""
    if text == "identified":
        return text
    if not (text.isdigit() and 1 <= int(text) <= 2**31):
        raise ValueError(Msg("--plant must be nominal, identified or a plant-model version (a "
                             "whole number >= 1), got {text!r}",
                             text=text))
    return int(text)


def granular_model_for(store: Store, choice: str | int) -> tuple[int, dict[str, Any]]:
    """(version, coefficients) of the granular plant model ``choice`` names
    (:func:`plant_choice`): the active one or a version; ValueError naming ``--plant``."""
    if choice == "identified":
        version, model = active_plant_model(store, "granular")
        if version is None or model is None:
            raise ValueError(Msg("--plant identified: the bench has no live granular plant "
                                 "model (run fertibench procedure identify --activate, or give "
                                 "--plant VERSION)"))
        return version, model
    version = int(choice)
    try:
        model = plant_model(store, version)
    except (NotFound, ValueError) as exc:
        raise ValueError(Msg("--plant {choice}: {exc}", choice=choice, exc=exc)) from None
    if model.get("rig") != "granular":
        raise ValueError(Msg("--plant {choice}: version {version} is a {model_rig} model, not the "
                             "granular rig's",
                             choice=choice, version=version, model_rig=model.get('rig')))
    return version, model


def with_plant_model(cfg: Config, coefficients: dict[str, Any] | None) -> Config:
    """The live configuration with an active granular model's lag as the predictive
    controller's ``model_lag_s`` (unchanged without one or on the liquid rig)."""
    if not coefficients or coefficients.get("rig") != "granular" or cfg.bench.rig != "granular":
        return cfg
    lag = float(coefficients["lag_s"])
    return dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller,
                                                                   model_lag_s=lag))


def model_calibration(calibration: Calibration,
                      coefficients: dict[str, Any] | None) -> Calibration:
    """The calibration the predictive controller's model uses: ``calibration`` with an
    active granular model's n(Vc) line and dead zone (unchanged without one)."""
    if not coefficients or coefficients.get("rig") != "granular":
        return calibration
    stop = coefficients.get("dead_zone_v")
    return dataclasses.replace(
        calibration,
        speed=SpeedFit(float(coefficients["gain_rpm_per_v"]),
                       float(coefficients["offset_rpm"]), calibration.speed.r2),
        stop_voltage_v=calibration.stop_voltage_v if stop is None else float(stop))


def nominal_model(cfg: Config, slope_rpm_per_v: float, intercept_rpm: float,
                  stop_voltage_v: float) -> dict[str, Any]:
    """What the controller assumes without an identified model (the diff's 'old' side):
    the speed calibration and the configured model lag."""
    if cfg.bench.rig == "liquid":
        return {"rig": "liquid"}
    return {"rig": "granular", "gain_rpm_per_v": slope_rpm_per_v,
            "offset_rpm": intercept_rpm, "lag_s": cfg.controller.model_lag_s,
            "dead_zone_v": stop_voltage_v}


def plant_diff(old: dict[str, Any] | None, new: dict[str, Any],
               ci: dict[str, float] | None = None) -> list[dict[str, Any]]:
    """Rows ``{"name", "unit", "old", "new", "change", "change_pct", "ci"}`` of the model
    against what the controller assumes (the rows of the calibration diff, plus the 95 %
    half-width ``ci``)."""
    keys = GRANULAR_KEYS if new.get("rig") == "granular" else LIQUID_KEYS
    rows = []
    for key in keys:
        before = None if old is None else old.get(key)
        after = new.get(key)
        change = pct = None
        if isinstance(before, int | float) and isinstance(after, int | float):
            change = float(after) - float(before)
            pct = 100.0 * change / abs(before) if before else None
        rows.append({"name": key, "unit": _UNITS[key], "old": before, "new": after,
                     "change": change, "change_pct": pct,
                     "ci": None if ci is None else ci.get(key)})
    return rows
