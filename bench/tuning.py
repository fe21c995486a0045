"""Tuning benchmark: ``python bench/tuning.py [--json] [--repeats N]``.

Measures, on one core (the process is pinned to one CPU where the OS allows; no numba
parallelism is used anywhere), medians of ``--repeats`` runs:

(a) ``steps_per_s``: closed-loop individual-steps per second of the population
    simulator's fitness kernel at tuning size (a population of 50, 5 s at 100 ms = 51
    samples, every call as the tuners make it: validation + one numba call), against
    ``baseline_steps_per_s``: the same closed loop and the same fitness terms written as
    a plain per-individual Python loop in this file (checked to give the same J);
    ``ratio`` = steps_per_s / baseline_steps_per_s (target >= 100).
(b) ``segmented_tuning_s``: wall time of ``control.tuning.tune_segmented`` with the
    paper's settings -- 4 segments x 5 runs x (GA 50 x 200 + PSO 10 x 50) -- target <= 1 s.
(c) ``ba_bp_pid_s``: ``control.bat.tune_ba_bp_pid`` at paper scale (50 bats x 1000
    iterations, 50 s at 0.1 s, 0.6 m3/h) -- target <= 5 s; null if the function is missing.

Compile time is kept out of the timings and reported separately: ``compile_s`` is the
cold numba compile of the population kernels (a fresh interpreter with an empty cache
directory), ``first_call_s`` the first call here (loads the on-disk cache), and
``ba_first_call_s`` the first small call of the bat tuner.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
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

import numpy as np  # noqa: E402

from control.popsim import ClosedLoop, PopulationObjective, population_fitness  # noqa: E402
from control.tuning import tune_segmented  # noqa: E402

POPULATION = 50
BASELINE_INDIVIDUALS = 20


def pin_one_core() -> int | None:
    """Pin this process to one CPU (Linux); returns the CPU or None."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return cpu


def python_closed_loop(kp: float, ki: float, kd: float, loop: ClosedLoop) -> float:
    """Baseline: one individual's closed loop + the paper's J, plain Python floats.

    The same conventions as control.popsim (PID with conditional integration, derivative
    on measurement, 0-5 V clamp, dead zone, exact ZOH; trapezoid ITSE/ITAE, 2 % settling).
    """
    target, ff, steps, ts = loop.target_rpm, loop.feedforward_v, loop.steps, loop.sample_time_s
    m = loop.motor
    gain, offset, stop_v = m.gain_rpm_per_v, m.offset_rpm, m.stop_voltage_v
    u_hi = loop.calibration.max_voltage_v
    decay = math.exp(-ts / m.lag_s)
    tol = loop.band * abs(target - loop.speed0_rpm)
    y = y_prev = loop.speed0_rpm
    integral = itse = itae = f_se = f_ae = t_prev = 0.0
    last_out = -1
    for k in range(steps + 1):
        t = k * ts
        e = target - y
        g_se, g_ae = t * e * e, t * abs(e)
        if k:
            itse += (t - t_prev) * (g_se + f_se) / 2.0
            itae += (t - t_prev) * (g_ae + f_ae) / 2.0
        f_se, f_ae, t_prev = g_se, g_ae, t
        if abs(e) > tol:
            last_out = k
        rate = 0.0 if k == 0 else -(y - y_prev) / ts
        candidate = integral + ki * e * ts
        raw = ff + kp * e + candidate + kd * rate
        u = min(max(raw, 0.0), u_hi)
        if not ((raw > u_hi and e > 0) or (raw < 0.0 and e < 0)):
            integral = candidate
        n_ss = max(0.0, gain * u + offset) if u >= stop_v else 0.0
        y_prev, y = y, n_ss + (y - n_ss) * decay
    settle = 2.0 * steps * ts if last_out == steps else (last_out + 1) * ts
    return 0.001 * itse + 0.999 * itae + 2.0 * settle


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def cold_compile_s() -> float | None:
    """Import + compile of the population kernels in a fresh interpreter, empty cache."""
    code = ("import time; t0 = time.perf_counter(); from control.popsim import warm_up; "
            "warm_up(); print(time.perf_counter() - t0)")
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env,
                             capture_output=True, text=True, check=False)
    try:
        return float(out.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return None


def bench_kernel(repeats: int) -> dict:
    rng = np.random.default_rng(0)
    x = np.column_stack([rng.uniform(0, 2, POPULATION), rng.uniform(0, 1, POPULATION),
                         rng.uniform(0, 1, POPULATION)])
    loop = ClosedLoop(35.0, horizon_s=5.0, feedforward=True)
    t0 = time.perf_counter()
    objective = PopulationObjective(loop, "j")
    objective(x)
    first_call = time.perf_counter() - t0
    calls = 2000
    per_call = _median_time(lambda: [objective(x) for _ in range(calls)], repeats) / calls
    steps_per_s = POPULATION * (loop.steps + 1) / per_call
    # Baseline: the same loops in plain Python, checked against the kernel's J.
    j_kernel, _ = population_fitness(loop, x[:, 0], x[:, 1], x[:, 2], "j")
    sub = x[:BASELINE_INDIVIDUALS]
    j_python = [python_closed_loop(*row, loop) for row in sub]
    if not np.allclose(j_python, j_kernel[:BASELINE_INDIVIDUALS], rtol=1e-12, atol=1e-12):
        raise SystemExit("baseline and kernel disagree: the comparison is not like for like")
    base_t = _median_time(lambda: [python_closed_loop(*row, loop) for row in sub], repeats)
    baseline = BASELINE_INDIVIDUALS * (loop.steps + 1) / base_t
    return {"steps_per_s": steps_per_s, "baseline_steps_per_s": baseline,
            "ratio": steps_per_s / baseline, "first_call_s": first_call}


def bench_ba(repeats: int) -> tuple[float | None, float | None, str | None]:
    try:
        from control.bat import tune_ba_bp_pid
    except ImportError as exc:
        return None, None, f"control.bat.tune_ba_bp_pid not available ({exc})"
    t0 = time.perf_counter()
    tune_ba_bp_pid(0, population=2, iterations=1, horizon_s=1.0, sample_time_s=0.1,
                   target_m3_h=0.6)
    first = time.perf_counter() - t0
    seeds = iter(range(1, 1000))
    t = _median_time(lambda: tune_ba_bp_pid(next(seeds), population=50, iterations=1000,
                                            horizon_s=50.0, sample_time_s=0.1,
                                            target_m3_h=0.6), repeats)
    return t, first, None


def machine(pinned: int | None) -> dict:
    import numba

    return {"platform": platform.platform(), "processor": platform.processor() or None,
            "cpu_count": os.cpu_count(), "pinned_cpu": pinned,
            "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--repeats", type=int, default=5, help="runs per figure (median)")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error("--repeats must be >= 1")
    pinned = pin_one_core()
    compile_s = cold_compile_s()
    result = bench_kernel(args.repeats)
    tune_segmented(0)  # warm: any remaining first-call cost stays out of the timing
    result["segmented_tuning_s"] = _median_time(lambda: tune_segmented(1), args.repeats)
    ba_s, ba_first, ba_note = bench_ba(min(args.repeats, 3))
    result["ba_bp_pid_s"] = ba_s
    result.update({"compile_s": compile_s, "ba_first_call_s": ba_first,
                   "repeats": args.repeats, "machine": machine(pinned)})
    if ba_note:
        result["ba_bp_pid_note"] = ba_note
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    m = result["machine"]
    print(f"machine: {m['platform']}, {m['cpu_count']} CPUs (pinned to {m['pinned_cpu']}), "
          f"Python {m['python']}, numpy {m['numpy']}, numba {m['numba']}")
    print(f"compile (cold, kernels): {compile_s if compile_s is None else f'{compile_s:.2f} s'}"
          f"; first call (cache): {result['first_call_s']:.3f} s")
    print(f"(a) population simulator: {result['steps_per_s'] / 1e6:.1f} M steps/s vs Python "
          f"loop {result['baseline_steps_per_s'] / 1e6:.3f} M steps/s: ratio "
          f"{result['ratio']:.0f} (target >= 100)")
    print(f"(b) segmented tuning (4 x 5 x (GA 50x200 + PSO 10x50)): "
          f"{result['segmented_tuning_s']:.3f} s (target <= 1 s)")
    if ba_s is None:
        print(f"(c) BA-BP-PID: not measured: {ba_note}")
    else:
        print(f"(c) BA-BP-PID (50 bats x 1000 iterations, 50 s at 0.1 s): {ba_s:.2f} s "
              f"(target <= 5 s; first small call {ba_first:.2f} s)")
    print(f"medians of {args.repeats} runs ({min(args.repeats, 3)} for BA-BP-PID)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
