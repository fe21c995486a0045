"""``tune --method robust --plant``: the schedule is tuned on a stored identified plant
model (identify -> tune), and bad --plant values name the flag."""

from __future__ import annotations

import json

import pytest

from app.cli import main
from app.engine.plant_models import save_plant_model
from app.engine.store import Store

SMALL = ["--population", "4", "--generations", "1", "--particles", "2", "--iterations", "1"]
MODEL = {"rig": "granular", "gain_rpm_per_v": 14.45, "offset_rpm": -18.7, "lag_s": 1.4,
         "dead_zone_v": 1.7, "start_voltage_v": 1.72, "delay_s": 0.01}


@pytest.fixture
def store_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(tmp_path))
    return tmp_path


def test_tune_on_the_identified_model(store_dir, capsys):
    with Store(store_dir / "fertibench.sqlite") as store:
        version = save_plant_model(store, MODEL, {"run_id": "x"}, r2=0.9999, activate=True)
    code = main(["tune", "--method", "robust", "--seed", "3", "--plant", "identified",
                 "--json", *SMALL])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["plant"]["version"] == version and out["plant"]["lag_s"] == 1.4
    # The segments' speeds are the identified line's: 14.45 * 5 - 18.7 at 5 V.
    assert out["segments"][0]["speed_high_rpm"] == pytest.approx(14.45 * 5 - 18.7)
    nominal = main(["tune", "--method", "robust", "--seed", "3", "--json", *SMALL])
    base = json.loads(capsys.readouterr().out)
    assert nominal == 0 and base["plant"] == {"source": "nominal"}
    assert base["segments"][0]["speed_high_rpm"] == pytest.approx(15.71 * 5 - 20.32)


@pytest.mark.parametrize("value, message", [
    ("identified", "--plant identified: the bench has no live granular plant model"),
    ("abc", "--plant must be nominal, identified or a plant-model version"),
    ("7", "--plant 7: no calibration with version 7"),
])
def test_bad_plant_is_refused(store_dir, capsys, value, message):
    code = main(["tune", "--method", "robust", "--seed", "3", "--plant", value, *SMALL])
    assert code == 2 and message in capsys.readouterr().err


def test_plant_needs_the_robust_method(store_dir, capsys):
    code = main(["tune", "--method", "pso", "--seed", "1", "--plant", "identified"])
    assert code == 2 and "--plant applies to --method robust" in capsys.readouterr().err
