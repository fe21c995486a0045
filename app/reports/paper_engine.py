"""The granular paper's controllers through the engine on the simulated bench: the table
``fertibench reproduce --engine`` adds to the granular section, from the rows of
``compare-bench --json`` (metrics on the simulator's truth). The Hall kernel of
:mod:`app.reports.paper_granular` cannot run the runtime-gain PID or the paper's Table 2
as the engine does; this table shows them as the bench does.
"""

from __future__ import annotations

from app.i18n import N_
from app.reports.paper_granular import value_text
from app.reports.reproduce import PaperTable
from app.reports.words import text_field
from control.text import Msg

ENGINE_COLUMNS = (N_("controller"), N_("target [r/min]"), N_("settling [s]"),
                  N_("overshoot [%]"), N_("steady error [r/min]"), "ITAE", N_("explanation"))
_ENGINE_WHY = {
    "pid": N_("the engine's single PID with the configured runtime gains ([controller] kp, "
           "ki_per_s, kd_s; not the paper's start gains) on the edge-period speed, which "
           "is up to 2.3 s old at 6.5 r/min: the overshoot grows as the speed falls"),
    "paper-table2": N_("G Table 2 as printed: above the P-only limit at the 100 ms sample "
                    "on this rig's gain (see the Table 2 row above); it never settles in "
                    "the 2 % band within the hold at most speeds"),
    "predictive": N_("the engine's controller (the kernel's column above, here through the "
                     "engine itself)"),
}


def engine_table(rows: list[dict]) -> PaperTable:
    """The granular controllers through the engine on the simulated bench (rows of
    ``compare-bench --json``: metrics on the simulator's truth)."""
    body = []
    for r in rows:
        m = r.get("truth_metrics") or r.get("metrics") or {}
        if r.get("unreachable"):
            body.append([r["controller"], f"{r['target']:g}", Msg("unreachable"), "–", "–",
                         "–", text_field(r, "unreachable")])
            continue
        settle = m.get("settling_time_s")
        body.append([r["controller"], f"{r['target']:g}",
                     Msg("not within the hold") if settle is None else f"{settle:.1f} s",
                     value_text(m.get("overshoot_pct")), value_text(m.get("steady_state_error"), ".3f"),
                     value_text(m.get("itae"), ".1f"), _why(r["controller"])])
    return PaperTable("granular-engine",
                      Msg("The paper's controllers through the engine on the simulated "
                          "bench (compare-bench, truth, 2 % band)"), body,
                      columns=ENGINE_COLUMNS,
                      note=Msg("fertibench compare-bench on the default simulated bench "
                               "(noise on): each controller in turn, the motor at rest "
                               "between them; metrics on the simulator's true shaft speed."))


def _why(controller: str) -> str:
    """The engine table's explanation of ``controller`` (a message; "" when none)."""
    why = _ENGINE_WHY.get(controller)
    return Msg(why) if why else ""
