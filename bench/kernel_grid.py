"""bench/control.py's cases replayed through the compiled kernel, in seconds:
``python bench/kernel_grid.py [--seeds 1-12] [--json]``.

The engine and the kernel run the same compiled control law on the same sensor model
(bench/control.py's ``prediction_itae_err_pct_max`` is ~1e-10 %), so the kernel can
screen schedules before the 54-minute engine run judges one. Each plant of the nominal,
narrow and wide grids runs bench/control.py's session -- every case one after another,
6 s stopped between them, 15 s at the first preset of a between-presets case -- with the
same pass criteria (control.robust_tuning allowances; the wide grid only where the
target is reachable). Judged on the simulator's default magnet ring at shaft phase 0 (what
bench/control.py runs) and, for robustness, at phases 0, 0.25, 0.5, 0.75 with three
rings (the default, a perfect one, another seed's).

``--seeds`` tunes ``tune_robust_segmented(seed)`` for each seed and judges its schedule;
without it the built-in ``HALL_DEFAULT`` is judged. This is how the built-in schedule's
seed was chosen (control.hall_control).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [p for p in sys.path if p and Path(p).resolve() != ROOT / "bench"]
sys.path.insert(0, str(ROOT))

from app.config import Config  # noqa: E402
from control import hall_sim as hs  # noqa: E402
from control.calibration import PAPER_DISCHARGE_FIT, Calibration, SpeedFit  # noqa: E402
from control.hall_control import HALL_DEFAULT, model_vector, segment_params  # noqa: E402
from control.metrics import step_metrics  # noqa: E402
from control.rates import per_motor_flow_from_kg_h  # noqa: E402
from control.robust_tuning import (  # noqa: E402
    overshoot_allowance_pct,
    step_bound_s,
    tune_robust_segmented,
)
from control.schedule import GainSchedule  # noqa: E402

GRIDS = {"nominal": (0.0, 0.0, 0.0), "narrow": (0.05, 0.05, 0.2), "wide": (0.2, 0.2, 0.2)}
PHASES = (0.0, 0.25, 0.5, 0.75)
TS = 0.1


def _calibration(cfg: Config) -> Calibration:
    c = cfg.calibration
    return Calibration(speed=SpeedFit(c.slope_rpm_per_v, c.intercept_rpm, 1.0),
                       discharge=PAPER_DISCHARGE_FIT, stop_voltage_v=c.stop_voltage_v)


def _rings(cfg: Config) -> list[tuple[float, ...]]:
    s = cfg.simulator

    def ring(seed: int) -> tuple[float, ...]:
        jitter = np.random.default_rng([seed, 4]).normal(0.0, s.edge_jitter, 4)
        return tuple(float(x) for x in np.clip(jitter, -0.3, 0.3))
    return [ring(s.seed), (0.0, 0.0, 0.0, 0.0), ring(7)]


def _cases(cal: Calibration, cfg: Config) -> list[tuple[float, float, str]]:
    def rpm(kg_h: float) -> float:
        return cal.speed_for_flow_rpm(per_motor_flow_from_kg_h(kg_h, cfg.machine.motors),
                                      cfg.machine.gate_mm)
    presets = (150.0, 100.0, 50.0)
    out = [(0.0, n, f"rest->{n:g} r/min") for n in (50.0, 35.0, 19.0, 6.5)]
    out += [(0.0, rpm(q), f"rest->{q:g} kg/h") for q in presets]
    out += [(rpm(a), rpm(b), f"{a:g}->{b:g} kg/h") for a in presets for b in presets if a != b]
    return out


def _edge_period_s(n: float) -> float:
    return 60.0 / (4.0 * n)


def _reachable(plant: hs.HallPlant, cal: Calibration, n: float) -> bool:
    """The target is within the plant's speeds over the calibration's voltage range."""
    a, b = cal.speed.slope_rpm_per_v, cal.speed.intercept_rpm

    def true_n(u: float) -> float:
        if u < cal.stop_voltage_v + plant.dead_zone_v:
            return 0.0
        return max(0.0, plant.gain_factor * a * (u + b / a - plant.dead_zone_v))
    return true_n(cal.stop_voltage_v) <= n <= true_n(cal.max_voltage_v)


def judge_grid(schedule: GainSchedule, grid: str, cal: Calibration, cfg: Config,
               phase: float, ring: tuple[float, ...]) -> tuple[int, int, list[dict]]:
    """(passed, judged, misses) of one grid, one phase, one ring."""
    g_, d_, l_ = GRIDS[grid]
    model = model_vector(cal, 1.0)
    corners = [(0, 0, 0)] if grid == "nominal" else itertools.product((-1, 1), repeat=3)

    def seg(n: float) -> tuple[float, float, float, float]:
        volts = (n - cal.speed.intercept_rpm) / cal.speed.slope_rpm_per_v
        return segment_params(schedule.segments[schedule.index_for(volts)])

    passed = judged = 0
    misses = []
    for sg, sd, sl in corners:
        plant = hs.HallPlant(1 + sg * g_, sd * d_, 1 + sl * l_, ring, phase=phase)
        targets: list[float] = []
        gains: list[tuple[float, float, float, float]] = []
        marks = []
        current = segment_params(schedule.segments[-1])
        for n0, n1, name in _cases(cal, cfg):
            window = step_bound_s(n0, n1, cal) + 20 * _edge_period_s(n1)
            if grid == "wide":
                window = max(window, 10 * _edge_period_s(n1) + 7.0)
            window = min(window, 60.0)
            targets += [0.0] * 60
            gains += [current] * 60
            if n0 > 0:
                current = seg(n0)
                targets += [n0] * 150
                gains += [current] * 150
            current = seg(n1)
            k = int(round(window / TS)) + 3
            marks.append((len(targets), window, n0, n1, name))
            targets += [n1] * k
            gains += [current] * k
        n, _ = hs.simulate_sequence(model, plant, np.array(gains), np.array(targets))
        for first, window, n0, n1, name in marks:
            y = n[first:first + int(round(window / TS)) + 1]
            t = np.arange(y.size) * TS
            m = step_metrics(t, y, n1, initial=n0)
            tail = y[int(len(y) * 0.7):]
            steady = float((tail.mean() - n1) / n1 * 100)
            pp = float((tail.max() - tail.min()) / n1 * 100)
            bound, pe, ts = step_bound_s(n0, n1, cal), _edge_period_s(n1), m.settling_time_s
            if grid == "nominal":
                ok = (ts is not None and ts <= bound + 0.3 and m.overshoot_pct <= 2.0
                      and abs(steady) <= 0.5)
            elif grid == "narrow":
                allow = overshoot_allowance_pct(plant, n1, cal, speed0_rpm=n0)
                ok = (ts is not None and ts <= bound + 4 * pe + 1.0
                      and m.overshoot_pct <= allow and pp <= 1.0 and abs(steady) <= 0.5)
            else:
                if not _reachable(plant, cal, n1):
                    continue
                late = y[t >= 10 * pe + 2.0]
                ok = late.size > 0 and abs((late.mean() - n1) / n1 * 100) <= 0.5 and pp <= 1.0
            judged += 1
            passed += bool(ok)
            if not ok:
                misses.append({"plant": f"g{plant.gain_factor:g} dz{plant.dead_zone_v:+g} "
                               f"lag{plant.lag_factor:g}", "case": name,
                               "settling_s": ts, "overshoot_pct": round(m.overshoot_pct, 2),
                               "steady_error_pct": round(steady, 3),
                               "tail_pp_pct": round(pp, 3)})
    return passed, judged, misses


def judge(schedule: GainSchedule) -> dict:
    cfg = Config()
    cal = _calibration(cfg)
    rings = _rings(cfg)
    out: dict = {"bench": {}, "robust": {}}
    for grid in GRIDS:
        p, j, misses = judge_grid(schedule, grid, cal, cfg, 0.0, rings[0])
        out["bench"][grid] = {"passed": p, "judged": j, "misses": misses}
        total = [judge_grid(schedule, grid, cal, cfg, ph, r)[:2]
                 for ph in PHASES for r in rings]
        out["robust"][grid] = {"passed": sum(x[0] for x in total),
                               "judged": sum(x[1] for x in total)}
    return out


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=_seeds, help="tune and judge these seeds, e.g. 1-12")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    rows = []
    for seed in a.seeds or [None]:
        schedule = HALL_DEFAULT if seed is None else tune_robust_segmented(seed).schedule
        r = judge(schedule)
        rows.append({"seed": seed, **r})
        if not a.json:
            cells = "  ".join(f"{g} {r['bench'][g]['passed']}/{r['bench'][g]['judged']} "
                              f"(robust {r['robust'][g]['passed']}/{r['robust'][g]['judged']})"
                              for g in GRIDS)
            print(f"{'built-in' if seed is None else f'seed {seed}':>9}: {cells}", flush=True)
    if a.json:
        print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
