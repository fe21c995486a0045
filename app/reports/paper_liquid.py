"""The liquid paper (BA-BP-PID, L) reproduced: its tables and figures beside ours.

Which dead time (the paper disagrees with itself): the identified plant (L1) has
tau = 6 s; the simulation section (L §3) says it simulated with 11 s. We use **6 s**
for everything that stands for the rig -- the simulator's line (control.plants.LiquidLine,
what the engine's simulated bench runs) and Tables 2-4, which were measured on the rig
L1 was identified on -- and 11 s only in the "paper's model" column of Table 1, to
reproduce the paper's own simulation. Each run's BA-BP-PID weights are tuned on the
plant it runs on.

"Ours on the simulated bench" is :mod:`control.liquid_loop` on the tau = 6 s line at
the 0.1 s controller period, with the engine's choices: the incremental PID with the
Cohen-Coon gains *from the formula* (app/engine/rig_liquid.py), BP-PID from seeded
random weights, BA-BP-PID from the bat algorithm's weights. The engine's liquid rig
runs the same controller classes on the same plant class (devices.sim.physics.
LiquidBench integrates the same LiquidLine exactly), so the control law is the same
loop; what the engine adds is the flowmeter's noise (0.002 m^3/h rms), the RS-485
exchange and real cycle timing, and its BA-BP-PID is tuned at 0.6 m^3/h only (this
report, like ``fertibench compare --rig liquid``, tunes on 0.3 + 0.6 + 0.8).
"""

from __future__ import annotations

import numpy as np

from app.i18n import N_
from app.reports.reproduce import Figure, PaperTable, Section
from app.reports.svg import Series
from control.bat import BatResult, tune_ba_bp_pid
from control.bppid import BPPIDController, random_weights, simulate_bp_pid_fast
from control.cohen_coon import PAPER_COHEN_COON, cohen_coon_for, ultimate_gain
from control.liquid_loop import (
    LiquidLoopResult,
    settling_bound_s,
    simulate_pid_fast,
    simulate_positional_pid,
)
from control.metrics import step_metrics
from control.pid import IncrementalPID, PIDGains
from control.plants import LiquidLine
from control.text import Msg
from devices.sim.liquid_replay import engine_cycle as replay

TS = 0.1
SETPOINTS = (0.3, 0.6, 0.8)
SIM_HORIZON_S = 50.0  # the paper's simulation length (L §3)
RIG_HORIZON_S = 150.0  # the paper's rig curves run past 100 s (BP-PID rises in 86-99 s)
TUNE_HORIZON_S = 50.0
BA_POPULATION, BA_ITERATIONS = 50, 1000
BENCH = LiquidLine()  # tau = 6 s (L1)
SIM11 = LiquidLine(delay_s=11.0)  # the simulation section's dead time
#: L Table 1 (simulation): rise, peak, settling [s], overshoot [%].
PAPER_T1 = {"PID": (7.41, 8.58, 20.14, 58.71), "BP-PID": (21.14, 27.83, 14.91, 1.04),
            "BA-BP-PID": (6.65, 7.03, 7.39, 10.11)}
#: L Tables 2-4 (rig) per setpoint [m^3/h].
PAPER_RIG = {
    0.3: {"PID": (17.97, 29.02, 82.85, 41.30), "BP-PID": (86.12, 101.20, 65.87, 3.56),
          "BA-BP-PID": (41.08, 57.04, 36.88, 4.51)},
    0.6: {"PID": (17.67, 30.13, 89.56, 40.18), "BP-PID": (95.93, 99.83, 68.43, 2.83),
          "BA-BP-PID": (40.64, 56.52, 36.34, 3.98)},
    0.8: {"PID": (18.17, 30.68, 85.36, 38.87), "BP-PID": (99.22, 100.10, 67.88, 2.06),
          "BA-BP-PID": (28.63, 44.58, 50.51, 5.87)},
}


def _m(res: LiquidLoopResult) -> tuple[float | None, float, float | None, float]:
    m = step_metrics(res.t_s, res.measured_m3_h, res.target_m3_h, band=0.02, initial=0.0)
    return m.rise_time_s, m.peak_time_s, m.settling_time_s, m.overshoot_pct


def _fmt(m: tuple[float | None, float, float | None, float], horizon_s: float) -> str:
    """Rise, peak, settling time and overshoot of a step (a message)."""
    rise, peak, settle, os_ = m

    def t(x: float | None) -> str:
        return Msg("never") if x is None or x >= horizon_s - 1e-9 else f"{x:.2f} s"
    return Msg("rise {rise}, peak {peak_s:.2f} s, settle {settling}, OS {overshoot_pct:.2f} %",
               rise=t(rise), peak_s=peak, settling=t(settle), overshoot_pct=os_)


def _paper(p: tuple[float, float, float, float]) -> str:
    """The paper's rise, peak, settling time and overshoot (a message)."""
    return Msg("rise {rise}, peak {peak_s:.2f} s, settle {settling}, OS {overshoot_pct:.2f} %",
               rise=format(p[0], ".2f") + " s", peak_s=p[1],
               settling=format(p[2], ".2f") + " s",
               overshoot_pct=p[3])


def _tune(seed: int, plant: LiquidLine, iterations: int) -> BatResult:
    return tune_ba_bp_pid(seed, population=BA_POPULATION, iterations=iterations,
                          horizon_s=TUNE_HORIZON_S, sample_time_s=TS,
                          target_m3_h=SETPOINTS, plant=plant)


def _runs(target: float, plant: LiquidLine, horizon: float, pid_gains: PIDGains,
          bp_w: np.ndarray, ba_w: np.ndarray) -> dict[str, LiquidLoopResult]:
    p, h = plant, horizon
    return {"PID": simulate_pid_fast(pid_gains, target, plant=p, sample_time_s=TS,
                                     horizon_s=h),
            "PID positional": simulate_positional_pid(pid_gains, target, plant=p,
                                                      sample_time_s=TS, horizon_s=h),
            "BP-PID": simulate_bp_pid_fast(bp_w, target, plant=p, sample_time_s=TS,
                                           horizon_s=h),
            "BA-BP-PID": simulate_bp_pid_fast(ba_w, target, plant=p, sample_time_s=TS,
                                              horizon_s=h)}


def _points(res: LiquidLoopResult, limit: int = 301) -> list[tuple[float, float]]:
    """The flow trace, every k-th sample so that at most ``limit`` points are drawn."""
    k = max(1, -(-res.t_s.size // limit))
    return list(zip(res.t_s[::k].tolist(), res.measured_m3_h[::k].tolist(), strict=True))


def _series(runs: dict[str, LiquidLoopResult], names: tuple[str, ...]) -> list[Series]:
    return [Series(Msg("PID positional") if n == "PID positional" else n, _points(runs[n]))
            for n in names]


def engine_cycle(controller, target: float, *, noise_m3_h: float, seed: int,
                 horizon_s: float = 60.0) -> LiquidLoopResult:
    """The engine's liquid cycle on the simulator's physics on the bench's line
    (:func:`devices.sim.liquid_replay.engine_cycle`)."""
    return replay(controller, target, line=BENCH, noise_m3_h=noise_m3_h, seed=seed,
                  sample_time_s=TS, horizon_s=horizon_s)


def _engine_table(seed: int, formula: PIDGains, ba_w: np.ndarray,
                  facts: dict[str, float]) -> PaperTable:
    """control.liquid_loop against the engine's cycle on the simulator (0.6 m^3/h)."""
    rows = []
    limits = (0.0, BENCH.pump_max_m3_h)
    pid_name = Msg("PID (incremental, formula gains)")
    makers = {pid_name:
              lambda: IncrementalPID(*formula.to_per_sample(TS), output_limits=limits),
              "BA-BP-PID": lambda: BPPIDController(ba_w, sample_time_s=TS,
                                                   output_limits=limits)}
    loops = {pid_name:
             simulate_pid_fast(formula, 0.6, plant=BENCH, sample_time_s=TS, horizon_s=60.0),
             "BA-BP-PID": simulate_bp_pid_fast(ba_w, 0.6, plant=BENCH, sample_time_s=TS,
                                               horizon_s=60.0)}
    for i, (name, make) in enumerate(makers.items()):
        quiet = engine_cycle(make(), 0.6, noise_m3_h=0.0, seed=seed)
        noisy = engine_cycle(make(), 0.6, noise_m3_h=0.002, seed=seed)
        diff = float(np.max(np.abs(quiet.measured_m3_h - loops[name].measured_m3_h)))
        facts[f"engine_cycle_max_diff_{i}"] = diff
        rows.append([name, _fmt(_m(loops[name]), 60.0),
                     Msg("{step}; max |flow difference| {diff_m3_h:.1e} m³/h",
                         step=_fmt(_m(quiet), 60.0), diff_m3_h=diff),
                     _fmt(_m(noisy), 60.0)])
    return PaperTable(
        "liquid-engine-loop",
        Msg("Is control.liquid_loop the engine's loop? (0.6 m³/h, 60 s)"),
        rows, columns=(N_("controller"), N_("control.liquid_loop (the bench column)"),
                       N_("engine's cycle on the simulator, meter noise off"),
                       N_("the same with the meter's noise (0.002 m³/h rms)")),
        note=Msg("The engine's cycle: the controller classes LiquidRig builds, on "
                 "devices.sim.physics.LiquidBench (the simulator the engine drives over "
                 "RS-485), the meter read through its float32 register, the VFD commanded "
                 "in 0.01 Hz counts; metrics on the simulator's true flow. The differences "
                 "left are the serial link's timing and, on the default simulator, the "
                 "meter noise."))


def section(seed: int, *, ba_iterations: int = BA_ITERATIONS,
            ) -> tuple[Section, dict[str, float], list[tuple[str, str, str]]]:
    """The liquid section, its facts (for tests) and the search budgets used.

    ``ba_iterations``: the bat algorithm's iterations (the paper's 1000 by default; the
    budget used is printed in the report)."""
    facts: dict[str, float] = {}
    tables: list[PaperTable] = []
    figures: list[Figure] = []
    cc = cohen_coon_for(BENCH)
    formula = cc.gains
    ku, wu = ultimate_gain(BENCH.gain, BENCH.delay_s, BENCH.lag_s)
    facts.update(cc_kp=cc.kp, cc_ti_s=cc.ti_s, cc_td_s=cc.td_s, cc_ki=formula.ki_per_s,
                 cc_kd=formula.kd_s, ultimate_gain=ku, paper_kp=PAPER_COHEN_COON.kp)
    bp_w = random_weights(np.random.default_rng(seed))
    ba6, ba11 = _tune(seed, BENCH, ba_iterations), _tune(seed, SIM11, ba_iterations)

    # ---------------------------------------------------------------- Cohen-Coon (L9)
    printed_run = simulate_pid_fast(PAPER_COHEN_COON, 0.6, plant=BENCH, sample_time_s=TS,
                                    horizon_s=RIG_HORIZON_S)
    formula_run = simulate_pid_fast(formula, 0.6, plant=BENCH, sample_time_s=TS,
                                    horizon_s=RIG_HORIZON_S)
    tail = printed_run.measured_m3_h[-300:]
    facts["printed_tail_pp_m3_h"] = float(tail.max() - tail.min())
    fm = _m(formula_run)
    p = PAPER_COHEN_COON
    rows: list[list[str]] = [
        ["Kp", f"{p.kp:.2f}", f"{cc.kp:.3f}", Msg("{kp:.3f} (the engine's pid)", kp=cc.kp),
         Msg("T/(K tau) (4/3 + tau/(4T)) = 3.63/6 x (1.3333 + 0.2521) = {kp:.3f}; the "
             "printed 1.71 is above the P-only ultimate gain {ku:.3f} of the exact-delay "
             "plant: no PID with it is stable there", kp=cc.kp, ku=ku)],
        ["Ti [s]", f"{p.kp / p.ki_per_s:.2f} (= Kp/Ki)", f"{cc.ti_s:.2f}", f"{cc.ti_s:.2f}",
         Msg("the paper's Ti agrees with the formula (0.18 = 1.71/9.59)")],
        ["Td [s]", f"{p.kd_s / p.kp:.3f} (= Kd/Kp)", f"{cc.td_s:.3f}", f"{cc.td_s:.3f}",
         Msg("the paper's Td agrees with the formula (2.86 = 1.71 x 1.678)")],
        ["Ki [1/s], Kd [s]", f"{p.ki_per_s:.2f}, {p.kd_s:.2f}",
         f"{formula.ki_per_s:.3f}, {formula.kd_s:.3f}", f"{formula.ki_per_s:.3f}, "
         f"{formula.kd_s:.3f}", Msg("Ki = Kp/Ti, Kd = Kp Td with the formula's Kp")],
        [Msg("ultimate gain Ku (P only)"), Msg("not given"),
         Msg("{ku:.3f} at {wu:.3f} rad/s", ku=ku, wu=wu),
         f"{ku:.3f}", Msg("w tau + atan(w T) = pi, Ku = sqrt(1 + (w T)^2)/K")],
        [Msg("closed loop at 0.6 m³/h, 150 s"), Msg("stable (Table 1: OS 58.71 %)"),
         Msg("printed gains: swings over {swing_m3_h:.2f} m³/h peak to peak in the last "
             "30 s", swing_m3_h=facts["printed_tail_pp_m3_h"]),
         Msg("formula gains: {step}", step=_fmt(fm, RIG_HORIZON_S)),
         Msg("the printed gains look stable only with a Pade approximation of the dead "
             "time; on the exact delay the pump clamp turns the growing oscillation into a "
             "limit cycle")],
    ]
    tables.append(PaperTable("liquid-cohen-coon", Msg("L §2.1 Cohen-Coon gains (L9)"), rows,
                             note=Msg("Plant L1: K = 1, tau = 6 s, T = 3.63 s.")))
    figures.append(Figure(
        "liquid-fig-cohen-coon", Msg("Cohen-Coon on the exact delay (tau 6 s), 0.6 m³/h"),
        Msg("time [s]"), Msg("flow [m³/h]"),
        [Series(Msg("printed Kp 1.71"), _points(printed_run)),
         Series(Msg("formula Kp {kp:.3f}", kp=cc.kp), _points(formula_run))],
        Msg("Incremental PID (L7-8) with each gain set."), hlines=[(0.6, Msg("setpoint"))]))

    # ---------------------------------------------------------------- Table 1 (simulation)
    sim = _runs(0.6, SIM11, SIM_HORIZON_S, PAPER_COHEN_COON, bp_w, ba11.weights)
    bench = _runs(0.6, BENCH, SIM_HORIZON_S, formula, bp_w, ba6.weights)
    rows = []
    for name in ("PID", "BP-PID", "BA-BP-PID"):
        expl = {"PID": Msg("the printed gains on tau = 11 s are far past its ultimate "
                           "gain {ku:.3f}: a limit cycle against the pump clamp; the "
                           "paper's peak at 8.58 s comes before its own 11 s dead time, so "
                           "its curve is not that plant's (a Pade delay lets the output "
                           "move at once). On the bench the formula's gains.",
                           ku=ultimate_gain(1.0, 11.0, 3.63)[0]),
                "BP-PID": Msg("random initial weights: the result is one draw (seeded "
                              "here); the paper's settling 14.91 s before its rise 21.14 s "
                              "cannot be measured from the step (different definitions)"),
                "BA-BP-PID": Msg("weights tuned by the bat algorithm on the plant of each "
                                 "column. The paper's peak 7.03 s and settling 7.39 s come "
                                 "before its own dead time of 11 s (the flow cannot move "
                                 "before tau) and below the pump-limited settling bound "
                                 "even for tau = 6 s ({bound_s:.1f} s at 0.6 m³/h; infinite "
                                 "for a unit step)",
                                 bound_s=settling_bound_s(0.6, plant=BENCH))}[name]
        rows.append([name, _paper(PAPER_T1[name]), _fmt(_m(sim[name]), SIM_HORIZON_S),
                     _fmt(_m(bench[name]), SIM_HORIZON_S), expl])
    rows.append([Msg("PID positional (fair baseline)"), Msg("not in the paper"),
                 _fmt(_m(sim["PID positional"]), SIM_HORIZON_S),
                 _fmt(_m(bench["PID positional"]), SIM_HORIZON_S),
                 Msg("positional PID, derivative on measurement, conditional integration "
                     "(control.liquid_loop.simulate_positional_pid)")])
    facts["sim_bound_s"] = settling_bound_s(0.6, plant=SIM11)
    tables.append(PaperTable(
        "liquid-table-1", Msg("L Table 1: simulated step responses"), rows,
        note=Msg("Paper's model: the simulation section's tau = 11 s, printed PID gains, "
                 "50 s; bench: tau = 6 s (L1), the engine's formula gains. Both at the 0.1 s "
                 "controller period (the paper: 1 ms) and a step to 0.6 m³/h: the paper's "
                 "unit step needs the 1 m³/h pump at full output forever (K = 1), which no "
                 "clamped controller can settle on.")))
    figures.append(Figure("liquid-fig-7", Msg("L Fig. 7 setting: tau 11 s, 0.6 m³/h"),
                          Msg("time [s]"), Msg("flow [m³/h]"),
                          _series(sim, ("PID", "PID positional", "BP-PID", "BA-BP-PID")),
                          Msg("The paper's simulation as stated (printed PID gains)."),
                          hlines=[(0.6, Msg("setpoint"))]))

    # ---------------------------------------------------------------- Tables 2-4 (rig)
    lead_rows = []
    inflation = []
    for i, r in enumerate(SETPOINTS):
        paper_runs = _runs(r, BENCH, RIG_HORIZON_S, PAPER_COHEN_COON, bp_w, ba6.weights)
        ours = _runs(r, BENCH, RIG_HORIZON_S, formula, bp_w, ba6.weights)
        rows = []
        for name in ("PID", "BP-PID", "BA-BP-PID"):
            rows.append([name, _paper(PAPER_RIG[r][name]),
                         _fmt(_m(paper_runs[name]), RIG_HORIZON_S),
                         _fmt(_m(ours[name]), RIG_HORIZON_S),
                         {"PID": Msg("paper's model: the printed gains (a limit cycle on "
                                     "the exact delay); bench: the formula's (the "
                                     "incremental form loses its proportional action, see "
                                     "the fair baseline). The rig's 38-41 % overshoot and "
                                     "83-90 s settling fit a PID near its stability limit"),
                          "BP-PID": Msg("one random draw of initial weights (seeded); the "
                                        "paper's settling before its rise again"),
                          "BA-BP-PID": Msg("minimum-time 2 % settling bound {bound_s:.1f} s "
                                           "(full pump from rest). The rig's 36-51 s, about "
                                           "twice ours, include what L1 leaves out (meter "
                                           "noise, the VFD's ramp, the hose pump's "
                                           "pulsation, a tau that drifts with the flow)",
                                           bound_s=settling_bound_s(r, plant=BENCH))}[name]])
        rows.append([Msg("PID positional (fair baseline)"), Msg("not in the paper"),
                     _fmt(_m(paper_runs["PID positional"]), RIG_HORIZON_S),
                     _fmt(_m(ours["PID positional"]), RIG_HORIZON_S),
                     Msg("the baseline BA-BP-PID should be judged against (below)")])
        tables.append(PaperTable(f"liquid-table-{i + 2}",
                                 Msg("L Table {table}: rig step responses at {flow_m3_h:g} "
                                     "m³/h", table=i + 2, flow_m3_h=r), rows,
                                 note=Msg("Paper's model: L1 (tau = 6 s), printed PID gains; "
                                          "bench: L1, formula gains; 150 s from rest.")))
        figures.append(Figure(f"liquid-fig-{i + 9}",
                              Msg("L Fig. {figure} setting: {flow_m3_h:g} m³/h, tau 6 s "
                                  "(bench)", figure=i + 9, flow_m3_h=r),
                              Msg("time [s]"), Msg("flow [m³/h]"),
                              _series(ours, ("PID", "PID positional", "BP-PID", "BA-BP-PID")),
                              Msg("Ours on the simulated bench, formula Cohen-Coon gains."),
                              hlines=[(r, Msg("setpoint"))]))
        # the fair baseline: BA-BP-PID's lead over each PID form (60 s, as compare)
        fair = _runs(r, BENCH, 60.0, formula, bp_w, ba6.weights)
        bc = simulate_positional_pid(formula, r, plant=BENCH, sample_time_s=TS, horizon_s=60.0,
                                     anti_windup="back-calculation")
        j = {k: x.itae for k, x in fair.items()}
        st = {k: _m(x)[2] for k, x in fair.items()}
        lead_inc, lead_pos = j["PID"] / j["BA-BP-PID"], j["PID positional"] / j["BA-BP-PID"]
        lead_bc = bc.itae / j["BA-BP-PID"]
        inflation.append(lead_inc / lead_pos)
        facts[f"lead_itae_incremental_{r:g}"] = lead_inc
        facts[f"lead_itae_positional_{r:g}"] = lead_pos

        def ratio(a: float | None, b: float | None) -> str:
            return Msg("n/a") if a is None or b is None else Msg("{ratio:.2f}x", ratio=a / b)
        lead_rows.append([f"{r:g} m³/h", f"{j['BA-BP-PID']:.2f}", f"{j['PID']:.2f}",
                          Msg("{itae:.2f} ({itae_bc:.2f} back-calc.)",
                              itae=j["PID positional"], itae_bc=bc.itae),
                          Msg("{incremental:.2f}x / {positional:.2f}x ({back_calc:.2f}x)",
                              incremental=lead_inc, positional=lead_pos, back_calc=lead_bc),
                          Msg("{ratio:.2f}x", ratio=lead_inc / lead_pos),
                          Msg("{incremental} / {positional}",
                              incremental=ratio(st["PID"], st["BA-BP-PID"]),
                              positional=ratio(st["PID positional"], st["BA-BP-PID"]))])
    facts["lead_inflation_min"], facts["lead_inflation_max"] = min(inflation), max(inflation)
    tables.append(PaperTable(
        "liquid-fair-baseline", Msg("The fair liquid baseline: BA-BP-PID's lead"), lead_rows,
        columns=(N_("setpoint"), "BA-BP-PID ITAE", N_("incremental PID ITAE"),
                 N_("positional PID ITAE"), N_("ITAE lead: over incremental / over positional"),
                 N_("lead inflated by"), N_("settling lead: incremental / positional")),
        note=Msg("ITAE of L31 over 60 s (as `fertibench compare --rig liquid`), tau = 6 s, "
                 "the formula's gains for both PID forms. The incremental form (L7-8) kicks "
                 "the pump to its limit on the setpoint step (derivative on the error); the "
                 "next increments take Kp (e_k - e_k-1) and the kick's reversal off the "
                 "*clamped* output, which cancels the proportional action for the rest of "
                 "the dead time, leaving only the integral. The positional PID (derivative "
                 "on measurement, conditional integration; back-calculation in brackets) "
                 "keeps it: BA-BP-PID's lead over the paper's baseline is inflated "
                 "{low:.2f}-{high:.2f}x.", low=min(inflation), high=max(inflation))))

    tables.append(_engine_table(seed, formula, ba6.weights, facts))

    # ---------------------------------------------------------------- Fig. 6 (BA)
    conv = ba6.convergence
    last_gain = int(np.flatnonzero(np.diff(conv) < 0)[-1] + 1) if np.any(np.diff(conv) < 0) else 0
    near = int(np.flatnonzero(conv <= conv[-1] * 1.01)[0])
    tables.append(PaperTable("liquid-ba", Msg("L Fig. 6: the bat algorithm's convergence"), [
        [Msg("ITAE stabilises"), Msg("near iteration 360 of 1000"),
         Msg("(tau = 11 s) final ITAE {itae:.2f}", itae=ba11.itae),
         Msg("within 1 % of the final {itae:.2f} at iteration {near}, last improvement at "
             "{last}", itae=ba6.itae, near=near, last=last_gain),
         Msg("one seeded run each; our fitness is the ITAE summed over three setpoints at "
             "0.1 s (the paper's: one unit step at 1 ms), so its scale and its curve "
             "differ; with A = 0.25, alpha = 0.9 the local walk shrinks after each accepted "
             "move (control.bat)")]]))
    figures.append(Figure("liquid-fig-6", Msg("L Fig. 6: best ITAE per iteration (tau 6 s)"),
                          Msg("iteration"), Msg("ITAE (sum over 0.3, 0.6, 0.8 m³/h)"),
                          [Series(Msg("BA best"),
                                  [(float(k), float(x)) for k, x in enumerate(conv)])]))

    section_ = Section(
        "liquid", Msg("Liquid rig: BA-optimised BP-PID (L)"),
        [Msg("Dead time: tau = 6 s (L1, the identified plant) for the bench and Tables 2-4; "
             "tau = 11 s (L §3) only in Table 1's paper's-model column, to reproduce the "
             "paper's simulation."),
         Msg("Simulated bench: control.liquid_loop (exact ZOH of K e^(-tau s)/(T s + 1) at "
             "the 0.1 s controller period, ideal flowmeter). The engine's liquid rig "
             "(app/engine/rig_liquid.py) runs the same controller classes on the same plant "
             "class: the same loop (the table 'Is control.liquid_loop the engine's loop?' "
             "replays the engine's cycle on the simulator's physics), plus the meter's "
             "0.002 m³/h noise, the RS-485 exchange and real cycle timing; its BA-BP-PID "
             "is tuned at 0.6 m³/h only."),
         Msg("The engine does not offer the positional PID yet: it would need a controller "
             "kind (e.g. 'pid-positional') in app.config, control.pid.PID built with "
             "output_limits (0, pump_max) in LiquidRig._make_controller, and dt_s passed to "
             "update (LiquidRig.compute receives it)."),
         Msg("Seed {seed}: BP-PID initial weights uniform [-1, 1]; BA seeded.", seed=seed)],
        tables, figures)
    budgets: list[tuple[str, str, str]] = [(Msg("bat algorithm (L24-29)"), Msg("50 bats x 1000 iterations"),
                Msg("{population} bats x {iterations} iterations, twice (tau 6 s and 11 s), "
                    "fitness over 3 setpoints x {horizon_s:g} s at 0.1 s",
                    population=BA_POPULATION, iterations=ba_iterations,
                    horizon_s=TUNE_HORIZON_S))]
    return section_, facts, budgets
