"""``fertibench procedure identify`` end to end on the simulated bench (noise on): the fit
recovers the simulator's own plant -- gain and lag within 3 %, dead zone within 0.05 V
(issue 15) -- also for a plant well off the calibration, and a plant model made live
gives the predictive controller its lag."""

from __future__ import annotations

import json

import pytest

from app import config as config_mod
from app.cli import main
from app.engine.device_setup import make_simulator
from app.engine.ipc import IpcClient
from app.engine.launcher import ensure_engine
from app.engine.plant_models import PLANT_KIND, active_plant_model
from app.engine.store import Store


def identify(capsys, *args: str) -> tuple[int, dict]:
    code = main(["procedure", "identify", *args, "--json"])
    return code, json.loads(capsys.readouterr().out)


def truth(config_path: str | None) -> dict:
    """The simulated bench's true motor, from the same config the engine reads."""
    g = make_simulator(config_mod.load(config_path), lambda: 0.0).physics.settings
    return {"gain": g.gain_rpm_per_v, "lag_s": g.lag_s, "dead_zone_v": g.stop_voltage_v}


def check(out: dict, true: dict) -> None:
    assert set(out) >= {"rig", "gain", "lag_s", "dead_zone_v", "r2", "ci"}
    assert out["rig"] == "granular"
    assert out["gain"] == pytest.approx(true["gain"], rel=0.03)
    assert out["lag_s"] == pytest.approx(true["lag_s"], rel=0.03)
    assert out["dead_zone_v"] == pytest.approx(true["dead_zone_v"], abs=0.05)
    assert out["r2"] > 0.999
    # The intervals are honest: the truth lies inside (within 2x their half-width).
    for key in ("gain", "lag_s", "dead_zone_v"):
        assert abs(out[key] - true[key]) <= 2.0 * out["ci"][key] + 1e-9, key


def test_identify_recovers_the_default_simulator(env, capsys):
    code, out = identify(capsys)
    assert code == 0 and out["status"] == "completed"
    check(out, truth(None))
    assert out["activated"] is False  # saved, not live without --activate
    store = Store(env / "data" / "fertibench.sqlite")
    try:
        saved = store.calibrations(PLANT_KIND)
        assert len(saved) == 1 and not saved[0].active
        assert saved[0].coefficients["gain_rpm_per_v"] == out["gain"]
        assert saved[0].data["run_id"] == out["run_id"]
        # With its residuals (one per edge interval, measured - model [r/min]) and CIs.
        residuals = saved[0].data["residuals_rpm"]
        assert len(residuals) == out["intervals"] and "residuals_rpm" not in out
        rms = (sum(r * r for r in residuals) / len(residuals)) ** 0.5
        assert rms == pytest.approx(out["residual_rms_rpm"], rel=1e-3)
        assert saved[0].data["ci"] == out["ci"]
    finally:
        store.close()


def test_identify_recovers_a_plant_off_its_calibration_and_makes_it_live(env, capsys):
    cfg = env / "bench.toml"
    cfg.write_text("[simulator]\nspeed_gain_factor = 0.92\ndead_zone_v = 0.2\n"
                   "lag_s = 1.4\nseed = 7\n")
    code, out = identify(capsys, "--config", str(cfg), "--activate")
    assert code == 0
    check(out, truth(str(cfg)))
    assert out["activated"] is True
    store = Store(env / "data" / "fertibench.sqlite")
    try:
        version, model = active_plant_model(store, "granular")
        assert version == out["plant_model_version"] and model["lag_s"] == out["lag_s"]
    finally:
        store.close()
    # The next engine's predictive controller runs on the identified lag.
    sock, started = ensure_engine(config_mod.load(str(cfg)), str(cfg), "max")
    assert started
    with IpcClient(sock, timeout_s=30.0) as client:
        params = client.call("get_params")
    assert params["controller"]["model_lag_s"] == pytest.approx(out["lag_s"])


def test_identify_options_are_checked_before_an_engine_starts(env, capsys):
    code = main(["procedure", "identify", "--options", '{"ramp_rate_v_s": 0}'])
    assert code == 2
    assert "options.ramp_rate_v_s: must be within [0.001, 0.1] V/s, got 0" in \
        capsys.readouterr().err


def test_identify_the_liquid_line(env, capsys):
    cfg = env / "liquid.toml"
    cfg.write_text('[bench]\nrig = "liquid"\n')
    code, out = identify(capsys, "--config", str(cfg), "--options",
                         '{"flow_fractions": [0.6], "flow_hold_s": 20}')
    assert code == 0 and out["rig"] == "liquid"
    assert set(out) >= {"rig", "gain", "lag_s", "delay_s", "r2", "ci"}
    # The simulator's line is control.plants.LiquidLine(): K 1, T 3.63 s, tau 6 s.
    assert out["gain"] == pytest.approx(1.0, rel=0.03)
    assert out["lag_s"] == pytest.approx(3.63, rel=0.03)
    assert out["delay_s"] == pytest.approx(6.0, abs=0.1)
    assert out["r2"] > 0.999
