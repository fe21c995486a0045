"""Weighing a catch: the shared validation (also for the TUI form) and the scale poller.

:func:`validate_weight` is pure: the TUI's weight form calls it to show the same messages
the procedure gives. Rules (decisions):

* a positive, finite number in ``g`` or ``kg`` (text such as ``"251.3"`` is accepted; a
  decimal comma is refused rather than guessed, ``"1,234"`` being ambiguous);
* at most the scale's capacity when a scale is configured;
* more than ±``tolerance_pct`` (50 %) away from the expected mass is plausible only as a
  slip (g vs kg, a spilled catch): it passes with a ``warning`` and the procedure accepts
  it only when confirmed (``"confirm": true`` on a typed weight, a ``confirm`` input for a
  scale reading).

:func:`weigh` is the polling step used by every catch procedure: it never takes an
unstable scale reading as final -- it keeps requesting until one is stable or
``timeout_s`` passes, then asks for a typed weight.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from app.engine.procedures.base import ConfirmRequired, InputRequest, Steps
from control.text import Msg, text_of

if TYPE_CHECKING:
    from app.engine.procedures.procedure import Procedure

__all__ = ["WeightCheck", "validate_weight", "parse_weight_input", "weigh",
           "UNIT_G", "DEFAULT_TOLERANCE_PCT", "EMPTY_FRACTION"]

#: Grams per accepted unit of a typed weight.
UNIT_G = {"g": 1.0, "kg": 1000.0}
#: Deviation from the expected mass [%] beyond which a weight needs a confirmation.
DEFAULT_TOLERANCE_PCT = 50.0


@dataclass(frozen=True)
class WeightCheck:
    """A validated catch mass ``mass_g`` [g]. Against ``expected_g`` (when known):
    ``theta_pct`` = G17 precision ``(1 - |m - e| / e) * 100`` [%] and ``error_pct`` =
    ``|e - m| / m * 100`` [%] (G Table 3, expected = Hall-derived); ``warning`` is set
    when the mass is outside the tolerance and needs a confirmation."""

    mass_g: float
    expected_g: float | None
    theta_pct: float | None
    error_pct: float | None
    warning: str | None


def validate_weight(value: Any, unit: str = "g", expected_g: float | None = None,
                    capacity_g: float | None = None, *, field: str = "weighed_g",
                    tolerance_pct: float = DEFAULT_TOLERANCE_PCT) -> WeightCheck:
    """Check a weight ``value`` in ``unit`` (``g`` | ``kg``); ``ValueError`` naming
    ``field`` if it is not a positive number within ``capacity_g`` [g]."""
    if unit not in UNIT_G:
        raise ValueError(Msg("unit must be 'g' or 'kg', got {unit!r}", unit=unit))
    if isinstance(value, str):
        text = value.strip()
        if "," in text:
            raise ValueError(Msg("{field} must be a number such as 251.3 (decimal point, no "
                                 "thousands separator), got {value!r}",
                                 field=field, value=value))
        try:
            number = float(text)
        except ValueError:
            raise ValueError(Msg("{field} must be a number of {unit}, got {value!r}",
                                 field=field, unit=unit, value=value)) from None
    elif isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(Msg("{field} must be a number of {unit}, got {value!r}",
                             field=field, unit=unit, value=value))
    else:
        number = float(value)
    if not math.isfinite(number):
        raise ValueError(Msg("{field} must be a finite number of {unit}, got {value!r}",
                             field=field, unit=unit, value=value))
    if number <= 0.0:
        raise ValueError(Msg("{field} must be > 0 {unit}, got {number:g} {unit}",
                             field=field, unit=unit, number=number))
    mass_g = number * UNIT_G[unit]
    if capacity_g is not None and mass_g > capacity_g:
        raise ValueError(Msg("{field} must be within (0, {capacity_g:g}] g (the scale's "
                             "capacity), got {mass_g:g} g",
                             field=field, capacity_g=capacity_g, mass_g=mass_g))
    if expected_g is None or not expected_g > 0.0:
        return WeightCheck(mass_g, None, None, None, None)
    deviation_pct = (mass_g - expected_g) / expected_g * 100.0
    theta = (1.0 - abs(mass_g - expected_g) / expected_g) * 100.0
    error = abs(expected_g - mass_g) / mass_g * 100.0
    warning = None
    if abs(deviation_pct) > tolerance_pct:
        warning = Msg("{field} {mass_g:.6g} g is {deviation_pct:+.0f} % off the expected "
                      "{expected_g:.1f} g (beyond ±{tolerance_pct:g} %): check the unit "
                      "(g or kg) and the catch, then confirm",
                      field=field, mass_g=mass_g, deviation_pct=deviation_pct,
                      expected_g=expected_g, tolerance_pct=tolerance_pct)
    return WeightCheck(mass_g, expected_g, theta, error, warning)


def parse_weight_input(data: Mapping[str, Any], expected_g: float | None,
                       capacity_g: float | None) -> WeightCheck:
    """A ``weight`` input ``{value, unit?, confirm?}`` -> WeightCheck.

    Raises ``ValueError`` for a bad field and ``ConfirmRequired`` for a weight with a
    warning sent without ``"confirm": true``.
    """
    unknown = sorted(set(data) - {"value", "unit", "confirm"})
    if unknown:
        raise ValueError(Msg("weight input has unknown field {name!r}; allowed: value, unit, "
                             "confirm",
                             name=unknown[0]))
    if "value" not in data:
        raise ValueError(Msg("weight input needs 'value' (the catch mass)"))
    confirm = data.get("confirm", False)
    if not isinstance(confirm, bool):
        raise ValueError(Msg("confirm must be true or false, got {confirm!r}", confirm=confirm))
    check = validate_weight(data["value"], data.get("unit", "g"), expected_g, capacity_g)
    if check.warning and not confirm:
        raise ConfirmRequired(Msg("{warning} (send again with confirm)",
                                  warning=check.warning), check)
    return check


Finish = Callable[[WeightCheck, str], dict[str, Any]]
"""Builds and commits the point from the accepted weight and its source
(``scale`` | ``typed``); returns the stored point data."""


#: On re-weighing a catch taken before an interruption, a stable reading below this
#: fraction of the expected mass means the catch is no longer on the scale (an emptied
#: container, a restarted simulator): the catch is repeated instead.
EMPTY_FRACTION = 0.05


def weigh(proc: Procedure, *, key: str, repetition: int, expected_g: float | None,
          finish: Finish, timeout_s: float, what: str, reweigh: bool = False,
          use_scale: bool = True) -> Steps:
    """Get the catch mass and commit the point; returns the point data.

    Polls ``ctx.request_weight()`` (a new request as soon as the previous one is done)
    until a stable, valid reading arrives or ``timeout_s`` [s] passes; a typed weight is
    accepted at any time meanwhile and wins. Without a scale, or after a timeout, a
    failed read or an invalid reading, it waits for a typed weight.

    ``reweigh``: the catch was taken before an interruption. A reading below
    ``EMPTY_FRACTION`` of the expected mass returns ``None`` at once (repeat the catch),
    and the typed-weight request also accepts ``confirm`` = discard and repeat (``None``).
    ``use_scale`` False: typed weights only, even with a scale configured (the operator
    weighs elsewhere, or a headless run supplies a weights file).
    """
    box: dict[str, Any] = {}
    capacity = proc.ctx.scale_capacity_g

    def typed(kind: str, data: Mapping[str, Any]) -> dict[str, Any] | None:
        if kind == "confirm":  # reweigh only: the operator discards the old catch
            box["data"] = None
            return None
        check = parse_weight_input(data, expected_g, capacity)
        box["data"] = finish(check, "typed")
        return box["data"]

    def request(prompt: str, required: bool, proposed: dict[str, Any] | None = None,
                accepts: tuple[str, ...] = ("weight",)) -> InputRequest:
        return InputRequest(accepts, prompt, required, key, repetition, expected_g, proposed)

    scale = proc.ctx.request_weight() if use_scale else None
    why: str = Msg("no scale configured") if use_scale \
        else Msg("typed weights ('Use the scale' is off)")
    if scale is not None:
        deadline = proc.ctx.now_s + timeout_s
        proc._set_step(Msg("{what}: weighing (waiting for a stable reading)", what=what),
                       deadline)
        proc._offer(request(Msg("{what}: weighing on the scale; or type the mass", what=what),
                            False), typed)
        last = None
        while "data" not in box:
            if scale.done:
                reading = scale.result
                if reading is None:
                    last = Msg("scale error: {error}", error=scale.error)
                elif reading.stable and reweigh and expected_g \
                        and reading.mass_g < EMPTY_FRACTION * expected_g:
                    proc._emit("warning", Msg("{what}: the scale reads {mass_g:.6g} g, the "
                                              "earlier catch is gone; repeating it",
                                              what=what, mass_g=reading.mass_g))
                    box["data"] = None
                    break
                elif reading.stable:
                    try:
                        check = validate_weight(reading.mass_g, "g", expected_g, capacity,
                                                field="scale reading")
                    except ValueError as exc:
                        why = text_of(exc)
                        break
                    if check.warning is None:
                        box["data"] = finish(check, "scale")
                        break
                    yield from _confirm_reading(proc, check, request, typed, finish, box)
                    break
                else:
                    last = Msg("unstable (last {mass_g:.6g} g)", mass_g=reading.mass_g)
                if proc.ctx.now_s >= deadline:
                    why = Msg("no stable reading within {timeout_s:g} s ({last})",
                              timeout_s=timeout_s, last=last)
                    break
                scale = proc.ctx.request_weight() or scale
            elif proc.ctx.now_s >= deadline + timeout_s:  # the request itself hangs
                why = Msg("the scale did not answer within {timeout_s:g} s",
                          timeout_s=2 * timeout_s)
                break
            yield
            if "data" in box:
                break
        proc._withdraw()
    if "data" not in box:
        proc._emit("warning", Msg("{what}: {why}; type the weight", what=what, why=why))
        proc._set_step(Msg("{what}: type the catch mass ({why})", what=what, why=why))
        if reweigh:
            prompt = Msg("{what}: {why}. Type the catch mass (of the catch taken before the "
                         "interruption), or confirm to repeat it", what=what, why=why)
        else:
            prompt = Msg("{what}: {why}. Type the catch mass", what=what, why=why)
        yield from proc._ask(request(prompt, True, None, ("weight", "confirm") if reweigh
                                     else ("weight",)), typed)
    return box["data"]


def _confirm_reading(proc: Procedure, check: WeightCheck, request: Callable[..., InputRequest],
                     typed: Callable[[str, Mapping[str, Any]], dict[str, Any] | None],
                     finish: Finish, box: dict[str, Any]) -> Steps:
    """A stable scale reading outside the tolerance: confirm it or type another."""

    def handle(kind: str, data: Mapping[str, Any]) -> dict[str, Any] | None:
        if kind == "weight":
            return typed(kind, data)
        box["data"] = finish(check, "scale")
        return box["data"]

    proc._set_step(Msg("scale reading {mass_g:.6g} g needs a confirmation",
                       mass_g=check.mass_g))
    yield from proc._ask(request(check.warning, True, {"mass_g": check.mass_g,
                                                       "warning": check.warning},
                                 ("confirm", "weight")), handle)
