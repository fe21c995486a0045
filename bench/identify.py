"""Identify + tune on the simulated bench, timed: ``python bench/identify.py [--json]
[--repeats N]``.

Each repeat runs, as a technician would, in a fresh data directory:

1. ``fertibench procedure identify --activate`` on the simulated granular bench (noise on,
   the engine at ``--time-scale max``) -- ``identify_wall_s``;
2. ``fertibench tune --method robust --seed 8 --plant identified`` -- ``tune_wall_s``;
3. ``fertibench tune --method robust --seed 8`` (the nominal plant) in the same run, the
   baseline of ``tune_ratio`` (identified / nominal: what tuning on the bench's own model
   costs beyond tuning on the paper's);

and the liquid rig's ``procedure identify`` once per repeat (``liquid_identify_wall_s``).
Accuracy beside the times: the fit's errors against the simulator's true plant (gain and
lag in %, dead zone in V; liquid K and T in %, tau in s). Figures are medians over the
repeats (the machine is shared and noisy: 2 CPUs); targets (issue 15): gain and lag within
3 %, dead zone within 0.05 V.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The repository first: run as a script, sys.path[0] is bench/, whose control.py would
# shadow the control package (and a PYTHONPATH holding the root would come after it).
sys.path[:] = [p for p in sys.path if p and Path(p).resolve() != ROOT / "bench"]
sys.path.insert(0, str(ROOT))

from app import config as config_mod  # noqa: E402
from app.engine.device_setup import make_simulator  # noqa: E402


def _cli(env: dict[str, str], *args: str) -> tuple[float, dict]:
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "app.cli", *args, "--json"], env=env,
                         capture_output=True, text=True, check=False, cwd=ROOT)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"fertibench {' '.join(args)} failed ({out.returncode}): "
                         f"{out.stderr.strip()[-400:]}")
    return wall, json.loads(out.stdout)


def one_repeat(work: Path, index: int) -> dict:
    d = work / f"r{index}"
    (d / "run").mkdir(parents=True)
    env = {**os.environ, "FERTIBENCH_DATA_DIR": str(d / "data"),
           "FERTIBENCH_RUNTIME_DIR": str(d / "run"),
           "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    liquid_cfg = d / "liquid.toml"
    liquid_cfg.write_text('[bench]\nrig = "liquid"\n', encoding="utf-8")
    t_id, fit = _cli(env, "procedure", "identify", "--activate")
    t_tune, _ = _cli(env, "tune", "--method", "robust", "--seed", "8", "--plant",
                     "identified")
    t_nominal, _ = _cli(env, "tune", "--method", "robust", "--seed", "8")
    t_liquid, liquid = _cli(env, "procedure", "identify", "--config", str(liquid_cfg))
    true = make_simulator(config_mod.load(None), lambda: 0.0).physics.settings
    return {"identify_wall_s": t_id, "tune_wall_s": t_tune, "tune_nominal_wall_s": t_nominal,
            "liquid_identify_wall_s": t_liquid,
            "gain_err_pct": 100.0 * (fit["gain"] / true.gain_rpm_per_v - 1.0),
            "lag_err_pct": 100.0 * (fit["lag_s"] / true.lag_s - 1.0),
            "dead_zone_err_v": fit["dead_zone_v"] - true.stop_voltage_v,
            "liquid_gain_err_pct": 100.0 * (liquid["gain"] - 1.0),
            "liquid_lag_err_pct": 100.0 * (liquid["lag_s"] / 3.63 - 1.0),
            "liquid_delay_err_s": liquid["delay_s"] - 6.0}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true")
    p.add_argument("--repeats", type=int, default=3, choices=range(1, 11), metavar="N",
                   help="repeats (1-10, default 3)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="fb-id-", dir="/tmp") as tmp:
        runs = [one_repeat(Path(tmp), i) for i in range(args.repeats)]
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    worst = {f"{k}_max_abs": max(abs(r[k]) for r in runs) for k in runs[0] if "err" in k}
    out = {"repeats": args.repeats, **med,
           "tune_ratio": med["tune_wall_s"] / med["tune_nominal_wall_s"], **worst,
           "passed": worst["gain_err_pct_max_abs"] <= 3.0
           and worst["lag_err_pct_max_abs"] <= 3.0
           and worst["dead_zone_err_v_max_abs"] <= 0.05}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:32} {v:.4g}" if isinstance(v, float) else f"{k:32} {v}")
    return 0 if out["passed"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
