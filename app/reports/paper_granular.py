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
from control.text import Msg, text_of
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


def value_text(x: float | None, spec: str = ".2f", none: str = "never") -> str:
    """``x`` formatted with ``spec``; ``none`` (a message: "never") for no value."""
    return (Msg("never") if none == "never" else none) if x is None else format(x, spec)


def _settle(x: float | None) -> str:
    """A settling time of a 10 s window: the last sample outside the band + Ts, so a
    value at the window's end means the response never stayed in the band."""
    if x is None or x >= HORIZON_S - 1e-9:
        return Msg("not within {horizon_s:g} s", horizon_s=HORIZON_S)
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


def _refused(exc: OutOfRange, what: str) -> Msg:
    """``refused: <the calibration's refusal>`` as a whole sentence in the report's
    language, from the refusal's own numbers. Its English is the calibration's text
    (checked here: should that text change, the English is shown as the engine words it)."""
    if exc.limit_name == "max":
        msg = Msg("refused: {what} needs {speed_rpm:.1f} r/min ({voltage_v:.2f} V) > "
                  "{limit_rpm:.1f} r/min reachable at {limit_v:g} V (short by "
                  "{short_rpm:.1f} r/min)", what=what, speed_rpm=exc.needed_rpm,
                  voltage_v=exc.needed_voltage_v, limit_rpm=exc.limit_rpm,
                  limit_v=exc.limit_voltage_v, short_rpm=exc.needed_rpm - exc.limit_rpm)
    else:
        msg = Msg("refused: {what} needs {speed_rpm:.2f} r/min ({voltage_v:.2f} V) < "
                  "{limit_rpm:.2f} r/min at the {limit_v:g} V stop voltage (below by "
                  "{below_rpm:.2f} r/min)", what=what, speed_rpm=exc.needed_rpm,
                  voltage_v=exc.needed_voltage_v, limit_rpm=exc.limit_rpm,
                  limit_v=exc.limit_voltage_v, below_rpm=exc.limit_rpm - exc.needed_rpm)
    if msg != f"refused: {exc}":
        return Msg("refused: {reason}", reason=text_of(exc))
    return msg


def _bound_text(bound_s: float, *, below: bool, droop_rpm: float | None) -> str:
    """The response-time row's explanation: the minimum-time bound, whether the paper's
    value is below it, and the start gains' droop (``droop_rpm``: the speed at the
    window's end, for the start gains only). One whole sentence per variant."""
    if below and droop_rpm is not None:
        return Msg("no controller within 0-5 V reaches the 2 % band of 50 r/min before "
                   "{bound_s:.1f} s (full voltage from rest, T = 1 s); the paper's 0.36 s is "
                   "below it: it was simulated without the clamp; the start gains without "
                   "feed-forward leave a proportional droop that Ki = 0.1 /s removes over "
                   "tens of seconds ({speed_rpm:.1f} r/min at {horizon_s:g} s)",
                   bound_s=bound_s, speed_rpm=droop_rpm, horizon_s=HORIZON_S)
    if below:
        return Msg("no controller within 0-5 V reaches the 2 % band of 50 r/min before "
                   "{bound_s:.1f} s (full voltage from rest, T = 1 s); the paper's 0.36 s is "
                   "below it: it was simulated without the clamp", bound_s=bound_s)
    if droop_rpm is not None:
        return Msg("no controller within 0-5 V reaches the 2 % band of 50 r/min before "
                   "{bound_s:.1f} s (full voltage from rest, T = 1 s); the start gains "
                   "without feed-forward leave a proportional droop that Ki = 0.1 /s removes "
                   "over tens of seconds ({speed_rpm:.1f} r/min at {horizon_s:g} s)",
                   bound_s=bound_s, speed_rpm=droop_rpm, horizon_s=HORIZON_S)
    return Msg("no controller within 0-5 V reaches the 2 % band of 50 r/min before "
               "{bound_s:.1f} s (full voltage from rest, T = 1 s)", bound_s=bound_s)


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
        expl = Msg("residual {residual_rpm:+.2f} r/min of the regression (R² 0.9998)",
                   residual_rpm=n_paper - n_model)
        if vc == 1.5:
            v3 = cal.voltage_for_speed_v(3.0)
            facts["voltage_for_3rpm_v"] = v3
            expl = Msg("the regression puts 1.5 V at {speed_rpm:.2f} r/min, not 3: a "
                       "steady 3 r/min needs {voltage_v:.2f} V, below the 1.5 V stop, so "
                       "the 3 r/min segment reference (Table 2) is out of range; ours "
                       "tunes the lowest segment at 6.5 r/min",
                       speed_rpm=n_model, voltage_v=v3)
        rows.append([Msg("n at {voltage_v:g} V [r/min]", voltage_v=vc), f"{n_paper:g}",
                     f"{n_model:.2f}",
                     Msg("{speed_rpm:.2f} (Hall count over 60 s)", speed_rpm=hall), expl])
    facts["speed_at_stop_rpm"] = 15.71 * 1.5 - 20.32
    tables.append(PaperTable("granular-table-1",
                             Msg("G Table 1: control voltage and shaft speed"), rows,
                             note=Msg("Model: G3 n = 15.71 Vc - 20.32 with the stop below "
                                      "1.5 V; bench: the simulator's motor counted by the "
                                      "shaft Hall sensor (4 magnets, G5) over 60 s, one "
                                      "pulse = 0.25 r/min.")))
    figures.append(Figure(
        "granular-fig-table1", Msg("Shaft speed against control voltage (G Table 1, G3)"),
        Msg("control voltage Vc [V]"), Msg("shaft speed [r/min]"),
        [Series(Msg("paper, measured"), list(zip(TABLE1_V, TABLE1_RPM, strict=True)),
                "scatter"),
         Series("G3 n = 15.71 Vc - 20.32", [(1.5, 15.71 * 1.5 - 20.32), (5.0, 15.71 * 5 - 20.32)],
                dashed=True)],
        Msg("The regression and the measured points; below 1.5 V the motor stops.")))

    # ---------------------------------------------------------------- targets out of range
    need = cal.speed_for_flow_rpm(per_motor_flow_from_kg_h(200.0, MOTORS), GATE_MM)
    facts["preset_200_needs_rpm"] = need
    facts["max_speed_rpm"] = cal.max_speed_rpm
    what200 = Msg("200 kg/h preset")
    try:
        cal.check_reachable_speed(need, what=what200)
        msg200: str = Msg("accepted")
    except OutOfRange as exc:
        msg200 = _refused(exc, what200)
    try:
        cal.check_reachable_speed(3.0, what="3 r/min")
        msg3: str = Msg("accepted")
    except OutOfRange as exc:
        msg3 = _refused(exc, "3 r/min")
    tables.append(PaperTable(
        "granular-presets", Msg("G §4 manual presets and the lowest segment"),
        [[Msg("200 kg/h manual preset (N = 2, L = 10 mm)"), Msg("offered"),
          Msg("needs {need_rpm:.1f} r/min > {max_rpm:.1f} r/min at 5 V", need_rpm=need,
              max_rpm=cal.max_speed_rpm),
          msg200, Msg("G4 inverted: 200 kg/h = 1667 g/min per motor needs {need_rpm:.1f} "
                      "r/min; two motors at a 10 mm gate top out at {max_rpm:.1f} r/min "
                      "(5 V): the preset needs a wider gate or a third motor",
                      need_rpm=need, max_rpm=cal.max_speed_rpm)],
         [Msg("3 r/min (lowest segment's reference)"), Msg("3 r/min at 1.5 V"),
          Msg("{voltage_v:.3f} V needed", voltage_v=facts["voltage_for_3rpm_v"]), msg3,
          Msg("below the stop voltage; the engine refuses it instead of clipping")]]))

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
        t2_traces.append(Series(Msg("Table 2 at {speed_rpm:g} r/min", speed_rpm=n),
                                _pct(t, y, n)))
        bench_traces.append(Series(Msg("bench at {speed_rpm:g} r/min", speed_rpm=n),
                                   _pct(tb, yb, n)))
        rows.append([Msg("[{low_v:g}, {high_v:g}) V at {speed_rpm:g} r/min", low_v=seg.low,
                         high_v=seg.high, speed_rpm=n),
                     Msg("Kp {kp:.2f} Ki {ki:.2f} Kd {kd:.2f}; no overshoot", kp=g.kp,
                         ki=g.ki_per_s, kd=g.kd_s),
                     Msg("settling {settling}, overshoot {overshoot_pct:.1f} %, last 3 s "
                         "peak to peak {peak_to_peak_pct:.1f} %",
                         settling=_settle(m.settling_time_s), overshoot_pct=m.overshoot_pct,
                         peak_to_peak_pct=pp),
                     Msg("predictive: settling {settling} (bound {bound_s:.1f} s), "
                         "overshoot {overshoot_pct:.2f} %",
                         settling=_settle(mb.settling_time_s), bound_s=bound,
                         overshoot_pct=mb.overshoot_pct),
                     Msg("Kp = {kp:g} > {limit:.2f}, the P-only stability limit of the "
                         "100 ms sampled loop: it limit-cycles against the 0-5 V clamp. "
                         "Tuned in continuous time without the clamp.", kp=g.kp,
                         limit=limit)])
    tables.append(PaperTable("granular-table-2", Msg("G Table 2: the segmented gains"), rows,
                             note=Msg("Paper's model: Table 2 as printed (per-second gains, "
                                      "no feed-forward), ideal sensor, 10 s from rest; 2 % "
                                      "band. Bench: the engine's predictive controller "
                                      "(HALL_DEFAULT) on the sensor-faithful kernel.")))
    figures.append(Figure("granular-fig-table2",
                          Msg("Table 2 gains at 100 ms, paper's model"),
                          Msg("time [s]"), Msg("speed [% of target]"), t2_traces,
                          Msg("The printed gains at their segments' speeds: they never "
                              "settle at the PLC's sample time."),
                          hlines=[(100.0, Msg("target"))]))
    figures.append(Figure("granular-fig-bench",
                          Msg("Ours on the simulated bench (Hall kernel)"),
                          Msg("time [s]"), Msg("true speed [% of target]"), bench_traces,
                          Msg("The engine's controller on simulated Hall edges, from rest."),
                          hlines=[(100.0, Msg("target"))]))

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
        rows.append([Msg("{controller} response time at 50 r/min", controller=name),
                     f"{paper_s:.2f} s",
                     Msg("settling {settling}, rise {rise} s, overshoot {overshoot_pct:.1f} "
                         "% (kp {kp:.3f}, ki {ki:.3f}/s, kd {kd:.3f} s)",
                         settling=_settle(m.settling_time_s), rise=value_text(m.rise_time_s, ".2f"),
                         overshoot_pct=m.overshoot_pct, kp=g.kp, ki=g.ki_per_s, kd=g.kd_s),
                     Msg("predictive: settling {settling}",
                         settling=_settle(mb50.settling_time_s)),
                     _bound_text(bound50, below=paper_s < bound50,
                                 droop_rpm=float(y[-1]) if name == "pid" else None)])
    ideal_seg = [_ideal(seg_tuned.schedule, n, True)[2].settling_time_s
                 for n in SEGMENT_REFERENCE_RPM]
    bounds = [minimum_time_bound_s(n, sample_time_s=TS) for n in SEGMENT_REFERENCE_RPM]

    def mean(xs: list[float | None]) -> float | None:
        return None if any(x is None for x in xs) else float(np.mean([float(x) for x in xs if x is not None]))

    facts["bound_mean_s"] = float(np.mean(bounds))
    rows.append([Msg("segmented PSO-GA-PID, mean response time over the segments"),
                 f"{PAPER_SEGMENTED_MEAN_S:.2f} s",
                 Msg("settling {settling} s (ours tuned per segment, feed-forward)",
                     settling=value_text(mean(ideal_seg), ".2f")),
                 Msg("predictive: settling {settling} s", settling=value_text(mean(bench_settle), ".2f")),
                 Msg("mean minimum-time bound over 50/35/19/6.5 r/min: {bound_s:.2f} s "
                     "(control.granular.minimum_time_bound_s); 0.51 s is below it",
                     bound_s=float(np.mean(bounds)))])
    tables.append(PaperTable(
        "granular-response", Msg("G §3 simulation: response times (Fig. 9-10)"), rows,
        note=Msg("Paper's model: one gain set each tuned at 50 r/min with the paper's "
                 "settings and fitness J at Ts = 100 ms, no feed-forward (as `fertibench "
                 "compare`); 'response time' read as the 2 % settling time (the paper does "
                 "not define it).")))
    full = motor.step_response_rpm(5.0, np.arange(0, 101) * TS)
    steps.append(Series(Msg("full 5 V from rest (bound)"),
                        list(zip((np.arange(0, 101) * TS).tolist(), np.asarray(full).tolist(),
                                 strict=True)), dashed=True))
    figures.append(Figure("granular-fig-steps",
                          Msg("Step to 50 r/min, paper's model (Ts 100 ms)"),
                          Msg("time [s]"), Msg("shaft speed [r/min]"), steps,
                          Msg("The paper's four controllers re-tuned at the real sample "
                              "time; the dashed curve is the fastest any 0-5 V controller "
                              "can rise."),
                          hlines=[(50.0, "50 r/min")]))

    # ---------------------------------------------------------------- Rastrigin (G16)
    curves = rastrigin_check(seed)
    paper_r: dict[str, str] = {"ga": "1.8", "pso": "0",
                               "pso-ga": Msg("0 in 13 iterations")}
    rows = []
    for name, c in curves.items():
        it = c.iterations_to_threshold
        rows.append([Msg("{method} on G16 (100 iterations, 50 individuals)", method=name),
                     paper_r[name],
                     Msg("{error:.3g}, below 1e-6 after {iterations} iterations",
                         error=c.final_error, iterations=it) if it is not None
                     else Msg("{error:.3g}, never below 1e-6", error=c.final_error),
                     Msg("n/a (no plant)"),
                     Msg("a single seeded run; the GA's end value depends on the seed (the "
                         "paper reports one run); PSO-GA counts iterations after the GA "
                         "stage")])
    tables.append(PaperTable("granular-rastrigin", Msg("G §3.2 Rastrigin check"), rows))
    figures.append(Figure("granular-fig-rastrigin",
                          Msg("Rastrigin: best value per iteration"),
                          Msg("iteration"), Msg("log10(best f + 1e-16)"),
                          [Series(k, [(float(i), math.log10(float(f) + 1e-16))
                                      for i, f in enumerate(c.history)])
                           for k, c in curves.items()]))

    # ---------------------------------------------------------------- Table 3 (accuracy)
    rows = []
    for n, measured, weighed, printed in TABLE3:
        err = float(error_pct(measured, weighed))
        facts[f"table3_error_{n}"] = err
        model_g = cal.flow_for_speed_g_min(float(n), GATE_MM)
        expl = (Msg("printed error off by {off:+.3f} points: more than rounding (0.005), "
                    "it disagrees with the row's own data", off=printed - err)
                if abs(err - printed) > 0.01
                else Msg("printed error agrees (within rounding)"))
        hall_rpm = math.floor(n * 4) * 15 / 60
        rows.append([Msg("{speed_rpm} r/min, 1 min", speed_rpm=n),
                     Msg("measured {measured_g:.2f} g, weighed {weighed_g:.2f} g, error "
                         "{error_pct:.2f} %", measured_g=measured, weighed_g=weighed,
                         error_pct=printed),
                     Msg("error {error_pct:.2f} % from the paper's columns; G4 gives "
                         "{model_g:.2f} g", error_pct=err, model_g=model_g),
                     Msg("G4 at the Hall count {hall_rpm:.2f} r/min (60 s): {mass_g:.2f} g",
                         hall_rpm=hall_rpm,
                         mass_g=cal.flow_for_speed_g_min(hall_rpm, GATE_MM)),
                     expl])
    tables.append(PaperTable("granular-table-3", Msg("G Table 3: flow measurement accuracy"),
                             rows, note=Msg("Error % = |measured - weighed| / weighed x 100 "
                                            "(control.accuracy.error_pct).")))

    tables.append(_constant_speed(facts))

    section_ = Section(
        "granular", Msg("Granular rig: segmented PSO-GA-PID (G)"),
        [Msg("Paper's model: G3 + G6 (K1 = 15.71, T = 1 s, stop below 1.5 V), ZOH at the "
             "PLC's 100 ms, 0-5 V clamp, ideal speed sensor (control.granular)."),
         Msg("Simulated bench: the sensor-faithful loop of control.hall_sim / the compiled "
             "kernel (4-magnet Hall edges, PLC edge stamps, DA counts, 20 ms scans) with the "
             "engine's Hall-predictive segmented PID (HALL_DEFAULT), nominal plant, perfect "
             "magnet ring at phase 0.5; the kernel replays the engine on the simulated "
             "bench to 7e-11 % (docs/control.md, bench/kernel_grid.py)."),
         Msg("The paper's own gain sets are not in the bench column: the engine runs them "
             "only as controller.kind pid/segmented on the Hall edge period, outside the "
             "kernel; through the engine, paper-table2 passes 0 of 13 nominal cases "
             "(docs/control.md)."),
         Msg("Seed {seed} for every search; 2 % settling band, 10-90 % rise time.",
             seed=seed)],
        tables, figures)
    budgets: list[tuple[str, str, str]] = [("GA (G §2.3)", Msg("50 x 200 generations"),
                Msg("50 x 200 generations (control.tuning defaults)")),
               (Msg("PSO refinement (G13-15)"), Msg("10 particles x 50 iterations"),
                Msg("10 particles x 50 iterations")),
               (Msg("Rastrigin check (G16)"), Msg("50 x 100 iterations"),
                Msg("50 x 100 iterations"))]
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
        rows.append([Msg("target {flow_g_min:g} g/min", flow_g_min=q),
                     Msg("{mass_g:g} g in 1 min at {speed_rpm:g} r/min", mass_g=q,
                         speed_rpm=n_paper),
                     Msg("G4 inverted: {speed_rpm:.2f} r/min (G4 at {paper_rpm:g} r/min "
                         "gives {flow_g_min:.1f} g/min)", speed_rpm=n, paper_rpm=n_paper,
                         flow_g_min=cal.flow_for_speed_g_min(n_paper, GATE_MM)),
                     Msg("theta {theta_pct:.3f} % (1-min catch after {warm_s:g} s at speed)",
                         theta_pct=theta, warm_s=WARM_S),
                     Msg("the paper's targets do not follow its own G4 at the speeds it "
                         "names")])
    facts["constant_speed_theta_mean"] = float(np.mean(thetas))
    rows.append([Msg("precision theta (G17)"),
                 Msg("best 98.89 %, worst 96.86 %, mean 98.01 % (abstract 98.07 %); soil "
                     "bin mean 97.69 %"),
                 Msg("n/a (a catch needs the discharge)"),
                 Msg("mean {theta_pct:.3f} % (control alone)", theta_pct=float(np.mean(thetas))),
                 Msg("the speed control holds the mean speed within a few 0.01 %; what "
                     "limits theta on a rig is the discharge's own scatter around G4 (G "
                     "Table 3: 0.09-1.66 % between Hall-derived and weighed mass). The "
                     "kernel's discharge is G4 exactly; the simulated bench adds 1 % "
                     "discharge noise (devices.sim.physics), run by `fertibench procedure "
                     "constant-speed`")])
    return PaperTable("granular-constant-speed",
                      Msg("G §5.2 constant-speed bench test (Table 4)"), rows,
                      note=Msg("Bench: the engine's predictive controller on the Hall "
                               "kernel, nominal plant, mass from the true speed through G4 "
                               "(gate 10 mm)."))
