"""The granular paper (PSO-GA-PID, G) reproduced: its tables and figures beside ours.

"Ours on the paper's model": the paper's plant (G3 static map with the 1.5 V stop, G6
first-order lag, T = 1 s) under the paper's controllers, at the PLC's real 100 ms sample
with the 0-5 V clamp, on an *ideal* sensor (the exact speed every sample) --
:func:`control.granular.simulate_granular`, the loop ``fertibench compare`` runs.
"Ours on the simulated bench": the sensor-faithful loop (:mod:`control.hall_sim`, the
compiled kernel of :mod:`control.hall_kernel`: Hall edges of 4 magnets, the PLC's edge
stamps, the DA's whole counts, 20 ms scans) running what the engine runs, the
Hall-predictive segmented PID with the built-in schedule ``HALL_DEFAULT``; that kernel
replays an engine session on the simulated bench to 7e-11 % of ITAE (docs/control.md,
bench/kernel_grid.py). The paper's own gain sets are not run there (the engine runs them
only as ``controller.kind = pid/segmented`` on the edge period; docs/control.md's engine
grid: paper-table2 0/13 nominal cases pass).
"""

from __future__ import annotations

import math

import numpy as np

from app.reports.reproduce import Figure, PaperTable, Section
from app.reports.svg import Series
from control import hall_sim as hs
from control.accuracy import error_pct, precision_theta_pct
from control.calibration import PAPER_CALIBRATION, OutOfRange
from control.granular import GranularController, minimum_time_bound_s, simulate_granular
from control.hall_control import HALL_DEFAULT, model_vector, segment_params
from control.metrics import step_metrics
from control.pid import PAPER_START_GAINS, PIDGains
from control.plants import GranularMotor
from control.rates import per_motor_flow_from_kg_h
from control.schedule import PAPER_TABLE2, SEGMENT_REFERENCE_RPM, GainSchedule
from control.tuning import rastrigin_check, tune_pid, tune_segmented

TS = 0.1
HORIZON_S = 10.0
GATE_MM = 10.0
MOTORS = 2
TABLE1_V = (5.0, 4.5, 4.0, 3.5, 3.0, 2.5, 2.0, 1.5)
TABLE1_RPM = (58, 50, 43, 35, 27, 19, 11, 3)
TABLE3 = ((3, 60.56, 59.67, 1.46), (11, 251.34, 249.50, 0.73), (19, 475.23, 480.01, 1.01),
          (27, 699.88, 705.42, 0.79), (35, 884.24, 885.08, 0.08),
          (43, 1088.65, 1081.45, 0.67), (50, 1293.05, 1276.50, 1.30),
          (58, 1476.02, 1451.90, 1.57))
#: Response times of the paper's simulation [s] (G §3, Fig. 9).
PAPER_RESPONSE_S = {"pid": 5.30, "ga-pid": 2.33, "pso-pid": 4.98, "pso-ga-pid": 0.36}
PAPER_SEGMENTED_MEAN_S = 0.51
#: G §5.2 constant-speed test: target flows [g/min] and the speeds the paper names.
CONSTANT_SPEED_TARGETS = ((251.0, 11.0), (719.0, 27.0), (1110.0, 43.0))
CATCH_S, WARM_S = 60.0, 20.0


def _s(x: float | None, spec: str = ".2f", none: str = "never") -> str:
    return none if x is None else format(x, spec)


def _settle(x: float | None) -> str:
    """A settling time of a 10 s window: the last sample outside the band + Ts, so a
    value at the window's end means the response never stayed in the band."""
    if x is None or x >= HORIZON_S - 1e-9:
        return f"not within {HORIZON_S:g} s"
    return f"{x:.1f} s"


def p_only_limit(sample_time_s: float = TS, gain: float = 15.71, lag_s: float = 1.0) -> float:
    """Largest P-only gain [V per r/min] that keeps the sampled loop stable.

    ZOH discretisation of ``K/(T s + 1)``: ``y+ = a y + K (1 - a) u``, ``a = exp(-Ts/T)``;
    with ``u = Kp (r - y)`` applied at once the pole is ``a - K (1 - a) Kp``, inside the
    unit circle for ``Kp < (1 + a) / (K (1 - a))`` (1.274 at 100 ms).
    """
    a = math.exp(-sample_time_s / lag_s)
    return (1.0 + a) / (gain * (1.0 - a))


def _ideal(gains: PIDGains | GainSchedule, target: float, ff: bool):
    res = simulate_granular(GranularController(gains, feedforward=ff), target,
                            sample_time_s=TS, horizon_s=HORIZON_S)
    m = step_metrics(res.t_s, res.speed_rpm, target)
    tail = res.speed_rpm[int(len(res.speed_rpm) * 0.7):]
    pp = float((tail.max() - tail.min()) / target * 100.0)
    return res.t_s, res.speed_rpm, m, pp


def _bench(target: float):
    """The engine's controller on the sensor-faithful loop (nominal plant)."""
    cal = PAPER_CALIBRATION
    reach = cal.check_reachable_speed(target)
    seg = HALL_DEFAULT.segments[HALL_DEFAULT.index_for(reach.voltage_v)]
    t, n, _, _ = hs.simulate_hall(model_vector(cal), hs.HallPlant(),
                                  np.array(segment_params(seg)),
                                  hs.HallCase(reach.speed_rpm, horizon_s=HORIZON_S))
    return t, n, step_metrics(t, n, target)


def _pct(t, y, target) -> list[tuple[float, float]]:
    return [(float(a), float(b) / target * 100.0) for a, b in zip(t, y, strict=True)]


def section(seed: int) -> tuple[Section, dict[str, float], list[tuple[str, str, str]]]:
    """The granular section, its facts (for tests) and the search budgets used."""
    cal = PAPER_CALIBRATION
    motor = GranularMotor()
    facts: dict[str, float] = {}
    tables: list[PaperTable] = []
    figures: list[Figure] = []

    # ---------------------------------------------------------------- Table 1 (G3)
    rows = []
    for vc, n_paper in zip(TABLE1_V, TABLE1_RPM, strict=True):
        n_model = 15.71 * vc - 20.32
        n_true = float(motor.static_speed_rpm(vc))
        hall = math.floor(n_true * 4.0 * 60.0 / 60.0) * 15.0 / 60.0  # G5, t2 = 60 s
        expl = f"residual {n_paper - n_model:+.2f} r/min of the regression (R² 0.9998)"
        if vc == 1.5:
            v3 = cal.voltage_for_speed_v(3.0)
            facts["voltage_for_3rpm_v"] = v3
            expl = (f"the regression puts 1.5 V at {n_model:.2f} r/min, not 3: a steady "
                    f"3 r/min needs {v3:.2f} V, below the 1.5 V stop, so the 3 r/min "
                    "segment reference (Table 2) is out of range; ours tunes the lowest "
                    "segment at 6.5 r/min")
        rows.append([f"n at {vc:g} V [r/min]", f"{n_paper:g}", f"{n_model:.2f}",
                     f"{hall:.2f} (Hall count over 60 s)", expl])
    facts["speed_at_stop_rpm"] = 15.71 * 1.5 - 20.32
    tables.append(PaperTable("granular-table-1", "G Table 1: control voltage and shaft speed",
                             rows, note="Model: G3 n = 15.71 Vc - 20.32 with the stop below "
                             "1.5 V; bench: the simulator's motor counted by the shaft Hall "
                             "sensor (4 magnets, G5) over 60 s, one pulse = 0.25 r/min."))
    figures.append(Figure(
        "granular-fig-table1", "Shaft speed against control voltage (G Table 1, G3)",
        "control voltage Vc [V]", "shaft speed [r/min]",
        [Series("paper, measured", list(zip(TABLE1_V, TABLE1_RPM, strict=True)), "scatter"),
         Series("G3 n = 15.71 Vc - 20.32", [(1.5, 15.71 * 1.5 - 20.32), (5.0, 15.71 * 5 - 20.32)],
                dashed=True)],
        "The regression and the measured points; below 1.5 V the motor stops."))

    # ---------------------------------------------------------------- targets out of range
    need = cal.speed_for_flow_rpm(per_motor_flow_from_kg_h(200.0, MOTORS), GATE_MM)
    facts["preset_200_needs_rpm"] = need
    facts["max_speed_rpm"] = cal.max_speed_rpm
    try:
        cal.check_reachable_speed(need, what="200 kg/h preset")
        msg200 = "accepted"
    except OutOfRange as exc:
        msg200 = f"refused: {exc}"
    try:
        cal.check_reachable_speed(3.0, what="3 r/min")
        msg3 = "accepted"
    except OutOfRange as exc:
        msg3 = f"refused: {exc}"
    tables.append(PaperTable("granular-presets", "G §4 manual presets and the lowest segment",
                             [["200 kg/h manual preset (N = 2, L = 10 mm)", "offered",
                               f"needs {need:.1f} r/min > {cal.max_speed_rpm:.1f} r/min at 5 V",
                               msg200, "G4 inverted: 200 kg/h = 1667 g/min per motor needs "
                               f"{need:.1f} r/min; two motors at a 10 mm gate top out at "
                               f"{cal.max_speed_rpm:.1f} r/min (5 V): the preset needs a "
                               "wider gate or a third motor"],
                              ["3 r/min (lowest segment's reference)", "3 r/min at 1.5 V",
                               f"{facts['voltage_for_3rpm_v']:.3f} V needed", msg3,
                               "below the stop voltage; the engine refuses it instead of "
                               "clipping"]]))

    # ---------------------------------------------------------------- Table 2 (segments)
    limit = p_only_limit()
    facts["p_only_limit"] = limit
    rows = []
    t2_traces, bench_traces = [], []
    bench_settle = []
    for n in SEGMENT_REFERENCE_RPM:
        seg = PAPER_TABLE2.segments[PAPER_TABLE2.index_for(cal.voltage_for_speed_v(n))]
        t, y, m, pp = _ideal(PAPER_TABLE2, n, False)
        tb, yb, mb = _bench(n)
        bench_settle.append(mb.settling_time_s)
        bound = minimum_time_bound_s(n, sample_time_s=TS)
        g = seg.gains
        t2_traces.append(Series(f"Table 2 at {n:g} r/min", _pct(t, y, n)))
        bench_traces.append(Series(f"bench at {n:g} r/min", _pct(tb, yb, n)))
        rows.append([f"[{seg.low:g}, {seg.high:g}) V at {n:g} r/min",
                     f"Kp {g.kp:.2f} Ki {g.ki_per_s:.2f} Kd {g.kd_s:.2f}; no overshoot",
                     f"settling {_settle(m.settling_time_s)}, overshoot "
                     f"{m.overshoot_pct:.1f} %, last 3 s peak to peak {pp:.1f} %",
                     f"predictive: settling {_settle(mb.settling_time_s)} (bound "
                     f"{bound:.1f} s), overshoot {mb.overshoot_pct:.2f} %",
                     f"Kp = {g.kp:g} > {limit:.2f}, the P-only stability limit of the "
                     "100 ms sampled loop: it limit-cycles against the 0-5 V clamp. "
                     "Tuned in continuous time without the clamp."])
    tables.append(PaperTable("granular-table-2", "G Table 2: the segmented gains", rows,
                             note="Paper's model: Table 2 as printed (per-second gains, no "
                             "feed-forward), ideal sensor, 10 s from rest; 2 % band. Bench: "
                             "the engine's predictive controller (HALL_DEFAULT) on the "
                             "sensor-faithful kernel."))
    figures.append(Figure("granular-fig-table2", "Table 2 gains at 100 ms, paper's model",
                          "time [s]", "speed [% of target]", t2_traces,
                          "The printed gains at their segments' speeds: they never settle "
                          "at the PLC's sample time.", hlines=[(100.0, "target")]))
    figures.append(Figure("granular-fig-bench", "Ours on the simulated bench (Hall kernel)",
                          "time [s]", "true speed [% of target]", bench_traces,
                          "The engine's controller on simulated Hall edges, from rest.",
                          hlines=[(100.0, "target")]))

    # ---------------------------------------------------------------- response times
    tuned = {"pid": PAPER_START_GAINS}
    for name, method in (("ga-pid", "ga"), ("pso-pid", "pso"), ("pso-ga-pid", "pso-ga")):
        tuned[name] = tune_pid(50.0, seed=seed, method=method, fitness="j",
                               feedforward=False, sample_time_s=TS).gains
    seg_tuned = tune_segmented(seed, fitness="j", feedforward=True, sample_time_s=TS)
    bound50 = minimum_time_bound_s(50.0, sample_time_s=TS)
    facts["bound_50_s"] = bound50
    tb50, yb50, mb50 = _bench(50.0)
    rows = []
    steps = []
    for name, paper_s in PAPER_RESPONSE_S.items():
        t, y, m, _ = _ideal(tuned[name], 50.0, False)
        steps.append(Series(name, list(zip(t.tolist(), y.tolist(), strict=True))))
        g = tuned[name]
        facts[f"settle_{name}_s"] = -1.0 if m.settling_time_s is None else m.settling_time_s
        rows.append([f"{name} response time at 50 r/min", f"{paper_s:.2f} s",
                     f"settling {_settle(m.settling_time_s)}, rise "
                     f"{_s(m.rise_time_s, '.2f')} s, overshoot {m.overshoot_pct:.1f} % "
                     f"(kp {g.kp:.3f}, ki {g.ki_per_s:.3f}/s, kd {g.kd_s:.3f} s)",
                     f"predictive: settling {_settle(mb50.settling_time_s)}",
                     f"no controller within 0-5 V reaches the 2 % band of 50 r/min before "
                     f"{bound50:.1f} s (full voltage from rest, T = 1 s)"
                     + ("; the paper's 0.36 s is below it: it was simulated without the "
                        "clamp" if paper_s < bound50 else "")
                     + (f"; the start gains without feed-forward leave a proportional droop "
                        f"that Ki = 0.1 /s removes over tens of seconds ({y[-1]:.1f} r/min "
                        f"at {HORIZON_S:g} s)" if name == "pid" else "")])
    ideal_seg = [_ideal(seg_tuned.schedule, n, True)[2].settling_time_s
                 for n in SEGMENT_REFERENCE_RPM]
    bounds = [minimum_time_bound_s(n, sample_time_s=TS) for n in SEGMENT_REFERENCE_RPM]

    def mean(xs: list[float | None]) -> float | None:
        return None if any(x is None for x in xs) else float(np.mean([float(x) for x in xs if x is not None]))

    facts["bound_mean_s"] = float(np.mean(bounds))
    rows.append(["segmented PSO-GA-PID, mean response time over the segments",
                 f"{PAPER_SEGMENTED_MEAN_S:.2f} s", f"settling {_s(mean(ideal_seg), '.2f')} s "
                 "(ours tuned per segment, feed-forward)",
                 f"predictive: settling {_s(mean(bench_settle), '.2f')} s",
                 f"mean minimum-time bound over 50/35/19/6.5 r/min: {np.mean(bounds):.2f} s "
                 "(control.granular.minimum_time_bound_s); 0.51 s is below it"])
    tables.append(PaperTable(
        "granular-response", "G §3 simulation: response times (Fig. 9-10)", rows,
        note="Paper's model: one gain set each tuned at 50 r/min with the paper's settings "
             "and fitness J at Ts = 100 ms, no feed-forward (as `fertibench compare`); "
             "'response time' read as the 2 % settling time (the paper does not define it)."))
    full = motor.step_response_rpm(5.0, np.arange(0, 101) * TS)
    steps.append(Series("full 5 V from rest (bound)", list(zip((np.arange(0, 101) * TS).tolist(),
                                                               np.asarray(full).tolist(),
                                                               strict=True)), dashed=True))
    figures.append(Figure("granular-fig-steps", "Step to 50 r/min, paper's model (Ts 100 ms)",
                          "time [s]", "shaft speed [r/min]", steps,
                          "The paper's four controllers re-tuned at the real sample time; "
                          "the dashed curve is the fastest any 0-5 V controller can rise.",
                          hlines=[(50.0, "50 r/min")]))

    # ---------------------------------------------------------------- Rastrigin (G16)
    curves = rastrigin_check(seed)
    paper_r = {"ga": ("1.8", ""), "pso": ("0", ""), "pso-ga": ("0", "in 13 iterations")}
    rows = []
    for name, c in curves.items():
        it = c.iterations_to_threshold
        rows.append([f"{name} on G16 (100 iterations, 50 individuals)",
                     " ".join(x for x in paper_r[name] if x),
                     f"{c.final_error:.3g}" + (f", below 1e-6 after {it} iterations"
                                               if it is not None else ", never below 1e-6"),
                     "n/a (no plant)",
                     "a single seeded run; the GA's end value depends on the seed (the "
                     "paper reports one run); PSO-GA counts iterations after the GA stage"])
    tables.append(PaperTable("granular-rastrigin", "G §3.2 Rastrigin check", rows))
    figures.append(Figure("granular-fig-rastrigin", "Rastrigin: best value per iteration",
                          "iteration", "log10(best f + 1e-16)",
                          [Series(k, [(float(i), math.log10(float(f) + 1e-16))
                                      for i, f in enumerate(c.history)])
                           for k, c in curves.items()]))

    # ---------------------------------------------------------------- Table 3 (accuracy)
    rows = []
    for n, measured, weighed, printed in TABLE3:
        err = float(error_pct(measured, weighed))
        facts[f"table3_error_{n}"] = err
        model_g = cal.flow_for_speed_g_min(float(n), GATE_MM)
        expl = (f"printed error off by {printed - err:+.3f} points: more than rounding "
                "(0.005), it disagrees with the row's own data" if abs(err - printed) > 0.01
                else "printed error agrees (within rounding)")
        rows.append([f"{n} r/min, 1 min", f"measured {measured:.2f} g, weighed {weighed:.2f} "
                     f"g, error {printed:.2f} %", f"error {err:.2f} % from the paper's "
                     f"columns; G4 gives {model_g:.2f} g", f"G4 at the Hall count "
                     f"{math.floor(n * 4) * 15 / 60:.2f} r/min (60 s): "
                     f"{cal.flow_for_speed_g_min(math.floor(n * 4) * 15 / 60, GATE_MM):.2f} g",
                     expl])
    tables.append(PaperTable("granular-table-3", "G Table 3: flow measurement accuracy", rows,
                             note="Error % = |measured - weighed| / weighed x 100 "
                             "(control.accuracy.error_pct)."))

    tables.append(_constant_speed(facts))

    section_ = Section(
        "granular", "Granular rig: segmented PSO-GA-PID (G)",
        ["Paper's model: G3 + G6 (K1 = 15.71, T = 1 s, stop below 1.5 V), ZOH at the "
         "PLC's 100 ms, 0-5 V clamp, ideal speed sensor (control.granular).",
         "Simulated bench: the sensor-faithful loop of control.hall_sim / the compiled "
         "kernel (4-magnet Hall edges, PLC edge stamps, DA counts, 20 ms scans) with the "
         "engine's Hall-predictive segmented PID (HALL_DEFAULT), nominal plant, perfect "
         "magnet ring at phase 0.5; the kernel replays the engine on the simulated bench "
         "to 7e-11 % (docs/control.md, bench/kernel_grid.py).",
         "The paper's own gain sets are not in the bench column: the engine runs them "
         "only as controller.kind pid/segmented on the Hall edge period, outside the "
         "kernel; through the engine, paper-table2 passes 0 of 13 nominal cases "
         "(docs/control.md).",
         f"Seed {seed} for every search; 2 % settling band, 10-90 % rise time."],
        tables, figures)
    budgets = [("GA (G §2.3)", "50 x 200 generations", "50 x 200 generations "
                "(control.tuning defaults)"),
               ("PSO refinement (G13-15)", "10 particles x 50 iterations",
                "10 particles x 50 iterations"),
               ("Rastrigin check (G16)", "50 x 100 iterations", "50 x 100 iterations")]
    return section_, facts, budgets


def _constant_speed(facts: dict[str, float]) -> PaperTable:
    """G §5.2: the 1-min catch at a constant speed, theta (G17) of the control alone."""
    cal = PAPER_CALIBRATION
    rows, thetas = [], []
    for q, n_paper in CONSTANT_SPEED_TARGETS:
        n = cal.speed_for_flow_rpm(q, GATE_MM)
        reach = cal.check_reachable_speed(n)
        seg = HALL_DEFAULT.segments[HALL_DEFAULT.index_for(reach.voltage_v)]
        _, y, _, _ = hs.simulate_hall(model_vector(cal), hs.HallPlant(),
                                      np.array(segment_params(seg)),
                                      hs.HallCase(n, horizon_s=WARM_S + CATCH_S))
        catch = y[int(round(WARM_S / TS)):-1]  # the 600 samples of the 1-min catch
        # G4 is linear in n, so the mass of the catch is q(mean speed) x 1 min
        mass = cal.flow_for_speed_g_min(float(catch.mean()), GATE_MM) * CATCH_S / 60.0
        theta = float(precision_theta_pct(mass, q * CATCH_S / 60.0))
        thetas.append(theta)
        facts[f"constant_speed_rpm_{q:g}"] = n
        rows.append([f"target {q:g} g/min", f"{q:g} g in 1 min at {n_paper:g} r/min",
                     f"G4 inverted: {n:.2f} r/min (G4 at {n_paper:g} r/min gives "
                     f"{cal.flow_for_speed_g_min(n_paper, GATE_MM):.1f} g/min)",
                     f"theta {theta:.3f} % (1-min catch after {WARM_S:g} s at speed)",
                     "the paper's targets do not follow its own G4 at the speeds it names"])
    facts["constant_speed_theta_mean"] = float(np.mean(thetas))
    rows.append(["precision theta (G17)", "best 98.89 %, worst 96.86 %, mean 98.01 % "
                 "(abstract 98.07 %); soil bin mean 97.69 %",
                 "n/a (a catch needs the discharge)",
                 f"mean {np.mean(thetas):.3f} % (control alone)",
                 "the speed control holds the mean speed within a few 0.01 %; what limits "
                 "theta on a rig is the discharge's own scatter around G4 (G Table 3: "
                 "0.09-1.66 % between Hall-derived and weighed mass). The kernel's "
                 "discharge is G4 exactly; the simulated bench adds 1 % discharge noise "
                 "(devices.sim.physics), run by `fertibench procedure constant-speed`"])
    return PaperTable("granular-constant-speed", "G §5.2 constant-speed bench test "
                      "(Table 4)", rows,
                      note="Bench: the engine's predictive controller on the Hall kernel, "
                           "nominal plant, mass from the true speed through G4 "
                           "(gate 10 mm).")


ENGINE_COLUMNS = ("controller", "target [r/min]", "settling [s]", "overshoot [%]",
                  "steady error [r/min]", "ITAE", "explanation")
_ENGINE_WHY = {
    "pid": "the engine's single PID with the configured runtime gains ([controller] kp, "
           "ki_per_s, kd_s; not the paper's start gains) on the edge-period speed, which "
           "is up to 2.3 s old at 6.5 r/min: the overshoot grows as the speed falls",
    "paper-table2": "G Table 2 as printed: above the P-only limit at the 100 ms sample "
                    "on this rig's gain (see the Table 2 row above); it never settles in "
                    "the 2 % band within the hold at most speeds",
    "predictive": "the engine's controller (the kernel's column above, here through the "
                  "engine itself)",
}


def engine_table(rows: list[dict]) -> PaperTable:
    """The granular controllers through the engine on the simulated bench (rows of
    ``compare-bench --json``: metrics on the simulator's truth)."""
    body = []
    for r in rows:
        m = r.get("truth_metrics") or r.get("metrics") or {}
        if r.get("unreachable"):
            body.append([r["controller"], f"{r['target']:g}", "unreachable", "–", "–", "–",
                         str(r["unreachable"])])
            continue
        settle = m.get("settling_time_s")
        body.append([r["controller"], f"{r['target']:g}",
                     "not within the hold" if settle is None else f"{settle:.1f} s",
                     _s(m.get("overshoot_pct")), _s(m.get("steady_state_error"), ".3f"),
                     _s(m.get("itae"), ".1f"), _ENGINE_WHY.get(r["controller"], "")])
    return PaperTable("granular-engine", "The paper's controllers through the engine on "
                      "the simulated bench (compare-bench, truth, 2 % band)", body,
                      columns=ENGINE_COLUMNS,
                      note="fertibench compare-bench on the default simulated bench "
                           "(noise on): each controller in turn, the motor at rest between "
                           "them; metrics on the simulator's true shaft speed.")
