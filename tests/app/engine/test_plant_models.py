"""Plant-model versions in the engine: ``plant_model_activate`` makes a stored
identified model the controller's model (its lag in the live configuration, its n(Vc)
in the predictive controller's model), only in stop, only for this rig's models."""

from __future__ import annotations

import pytest

from app.config import Config
from app.engine.ipc import EngineError, IpcClient
from app.engine.plant_models import plant_diff, save_plant_model
from app.engine.service import EngineService
from app.engine.store import Store

MODEL = {"rig": "granular", "gain_rpm_per_v": 14.45, "offset_rpm": -18.7, "lag_s": 1.4,
         "dead_zone_v": 1.7, "start_voltage_v": 1.72, "delay_s": 0.01}


@pytest.fixture
def env(short_dir, monkeypatch):
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    (short_dir / "data").mkdir()
    return short_dir


def test_plant_model_activate_makes_the_model_the_controllers(env):
    with Store(env / "data" / "fertibench.sqlite") as store:
        granular = save_plant_model(store, MODEL, {"run_id": "x"}, r2=0.9999)
        liquid = save_plant_model(store, {"rig": "liquid", "gain": 1.0, "lag_s": 3.6,
                                          "delay_s": 6.0}, {"run_id": "y"}, r2=0.999)
    svc = EngineService(Config(), time_scale="max", socket=env / "e.sock",
                        data=env / "data").start_background()
    try:
        with IpcClient(svc.socket_path) as c:
            c.call("take_control")
            with pytest.raises(EngineError, match="version: no calibration with version 99"):
                c.call("plant_model_activate", version=99)
            with pytest.raises(EngineError, match="a model of the liquid rig"):
                c.call("plant_model_activate", version=liquid)
            c.call("set_mode", mode="manual", rate_kg_h=100.0)
            with pytest.raises(EngineError, match="stop the manual run first"):
                c.call("plant_model_activate", version=granular)
            c.call("set_mode", mode="stop")
            reply = c.call("plant_model_activate", version=granular)
            assert reply["model"]["lag_s"] == 1.4
            assert c.call("get_params")["controller"]["model_lag_s"] == 1.4
            model = svc.engine.rig.controller.calibration  # the predictive model's n(Vc)
            assert model.speed.slope_rpm_per_v == 14.45 and model.stop_voltage_v == 1.7
            assert svc.engine.rig.calibration.speed.slope_rpm_per_v == 15.71  # G3 kept
    finally:
        svc.stop()


def test_the_diff_rows_name_the_change():
    rows = plant_diff({"rig": "granular", "gain_rpm_per_v": 15.71, "lag_s": 1.0},
                      MODEL, {"lag_s": 0.01})
    lag = next(r for r in rows if r["name"] == "lag_s")
    assert lag["change"] == pytest.approx(0.4) and lag["change_pct"] == pytest.approx(40.0)
    assert lag["ci"] == 0.01 and lag["unit"] == "s"
    assert next(r for r in rows if r["name"] == "offset_rpm")["change"] is None
