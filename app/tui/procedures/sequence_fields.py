"""The F5 page's scripted sequence: its file field and its steps in the points table.

No Textual here. The operator types the path of a sequence TOML (relative to where the
TUI runs); the file and its speed traces are read here, on the client, with the same
loader as ``fertibench sequence run`` (:func:`load_sequence_file`), and the steps go to
the engine as the procedure's options. Each finished step is one row of the points
table: its kind, target and main metrics on the measured speed.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from app.engine.procedures.sequence_files import load_sequence_file
from app.i18n import N_, _
from app.tui.state import fmt
from control.text import Msg

__all__ = ["SEQUENCE_COLUMNS", "check_sequence_file", "sequence_options", "sequence_row"]

SEQUENCE_COLUMNS: tuple[tuple[str, str, int | None], ...] = (
    (N_("step"), "point", 8), (N_("rep"), "rep", 3), (N_("kind"), "kind", 11),
    (N_("target"), "target", 12), (N_("metrics (measured)"), "notes", None))
#: A step's kind (its key in the sequence file) as the table shows it.
KINDS = {"rate_kg_h": N_("rate_kg_h"), "speed_rpm": N_("speed_rpm"),
         "voltage_v": N_("voltage_v"), "rate_kg_ha": N_("rate_kg_ha"),
         "flow_m3_h": N_("flow_m3_h"), "wait": N_("wait")}


def sequence_options(path: Any) -> dict[str, Any]:
    """The ``procedure_start`` options of the sequence file ``path``; ``ValueError``
    naming the file, the step and the key."""
    text = str(path).strip()
    if not text:
        raise ValueError(Msg("options.file: give the path of a sequence TOML (e.g. "
                             "docs/sequences/steps.toml)"))
    return load_sequence_file(text)


def check_sequence_file(path: Any) -> str | None:
    """``None`` when ``path`` is a valid sequence file, else why not."""
    try:
        sequence_options(path)
    except ValueError as exc:
        return str(exc)
    return None


def sequence_row(data: Mapping[str, Any]) -> list[str]:
    """A step point's cells after the point key and repetition."""
    m = data.get("metrics") or {}
    target = "" if data.get("target") is None else f"{data['target']:g} {data.get('unit', '')}"
    if "lag_s" in m:
        text = _("lag {lag} s, mean |e| {mean} %, max |e| {largest} %").format(
            lag=fmt(m.get("lag_s"), ".2f"), mean=fmt(m.get("mean_abs_error_pct"), ".2f"),
            largest=fmt(m.get("max_abs_error_pct"), ".2f"))
    elif "speed_mean_rpm" in m:
        text = _("mean {mean} r/min, SD {sd} r/min").format(
            mean=fmt(m.get("speed_mean_rpm"), ".2f"), sd=fmt(m.get("speed_std_rpm"), ".3f"))
    elif m:
        unit = "m^3/h" if data.get("kind") == "flow_m3_h" else "r/min"
        text = _("rise {rise} s, settling {settling} s, overshoot {overshoot} %, error "
                 "{error} {unit}").format(
                     rise=fmt(m.get("rise_time_s"), ".2f"),
                     settling=fmt(m.get("settling_time_s"), ".2f"),
                     overshoot=fmt(m.get("overshoot_pct"), ".2f"),
                     error=fmt(m.get("steady_state_error"), "+.3f"), unit=unit)
    else:
        text = _("confirmed") if data.get("kind") == "wait" else ""
    kind = str(data.get("kind") or "")
    return [_(KINDS[kind]) if kind in KINDS else kind, target, text]
