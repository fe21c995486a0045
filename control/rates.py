"""Sensor conversions and the application-rate model of the granular rig.

Equation numbers refer to the granular paper (see ``DOMAIN.md``):

* (G1) ground speed from the press-roller Hall sensors,
  ``V = 3.6 * m * pi * D / (magnets * t)`` [km/h] (16 magnets per revolution);
* (G5) meter-shaft speed from its Hall sensor, ``n = 60 * m / (magnets * t)`` [r/min]
  (4 magnets per revolution, so ``15 * m / t``);
* (G2) rate model ``Q = 0.6 * q / (k_v * V * B * N)``.

Interpretation of G2 (the paper leaves it implicit): ``q`` [g/min] is the **total**
discharge of all ``N`` motors and the swath is ``N * B`` [m], ``B`` being the working
width served by one motor.  Units check: 1 g/min spread over 1 m at 1 km/h is
``1 g/min * 60 min/h / (1000 m/h * 1 m) = 0.06 g/m^2 = 0.6 kg/ha``.  The per-motor
target is therefore ``q_motor = Q * k_v * V * B / 0.6`` and the total is ``N`` times that.
``k_v`` (default 1.05) is the paper's slip factor: the wheel-derived speed is multiplied
by it, i.e. more product is metered than the nominal speed alone would ask for.

Manual-mode rates (``MANUAL_PRESETS_KG_H``) are totals over all motors, in kg/h.

All functions are pure and validate their arguments (``ValueError`` naming the argument).
"""

from __future__ import annotations

import math

from control import _validate as v

__all__ = [
    "MANUAL_PRESETS_KG_H",
    "DEFAULT_SLIP",
    "ROLLER_MAGNETS",
    "SHAFT_MAGNETS",
    "ground_speed_kmh",
    "ground_speed_two_sensors_kmh",
    "shaft_speed_rpm",
    "shaft_speed_from_period_rpm",
    "kg_h_to_g_min",
    "g_min_to_kg_h",
    "total_flow_g_min",
    "per_motor_flow_g_min",
    "rate_kg_ha",
    "per_motor_flow_from_kg_h",
]

#: Manual-screen fixed rates [kg/h], totals over all motors (G §4).
MANUAL_PRESETS_KG_H: tuple[float, ...] = (200.0, 150.0, 100.0, 50.0)

#: Slip factor k_v of G2 (dimensionless).
DEFAULT_SLIP = 1.05

#: Magnets per press-roller revolution (G1).
ROLLER_MAGNETS = 16

#: Magnets per meter-shaft revolution (G5).
SHAFT_MAGNETS = 4

#: kg/ha produced by 1 g/min over a 1 m swath at 1 km/h (G2's constant 0.6).
_KG_HA_PER_G_MIN_M_KMH = 0.6


# --- sensors -------------------------------------------------------------------------


def ground_speed_kmh(
    pulses: int, window_s: float, roller_diameter_m: float, magnets: int = ROLLER_MAGNETS
) -> float:
    """Ground speed [km/h] from ``pulses`` counted in ``window_s`` seconds (G1).

    ``V = 3.6 * pulses * pi * D / (magnets * window_s)``; each pulse is ``pi*D/magnets``
    metres of travel of a roller of diameter ``roller_diameter_m`` [m].
    """
    m = v.count("pulses", pulses)
    t = v.positive("window_s", window_s)
    d = v.positive("roller_diameter_m", roller_diameter_m)
    k = v.count("magnets", magnets, minimum=1)
    return 3.6 * m * math.pi * d / (k * t)


def ground_speed_two_sensors_kmh(
    pulses_left: int,
    pulses_right: int,
    window_s: float,
    roller_diameter_m: float,
    magnets: int = ROLLER_MAGNETS,
) -> float:
    """Ground speed [km/h] from the two roller sensors: the larger of the two (G1).

    A slipping or blocked roller can only read low, so the larger reading is kept.
    Both counts are validated even though only one is used.
    """
    left = ground_speed_kmh(pulses_left, window_s, roller_diameter_m, magnets)
    right = ground_speed_kmh(pulses_right, window_s, roller_diameter_m, magnets)
    return max(left, right)


def shaft_speed_rpm(pulses: int, window_s: float, magnets: int = SHAFT_MAGNETS) -> float:
    """Meter-shaft speed [r/min] from ``pulses`` counted in ``window_s`` seconds (G5).

    ``n = 60 * pulses / (magnets * window_s)``, i.e. ``15 * pulses / window_s`` for the
    rig's 4 magnets.  The resolution is one pulse, ``60 / (magnets * window_s)`` r/min.
    """
    m = v.count("pulses", pulses)
    t = v.positive("window_s", window_s)
    k = v.count("magnets", magnets, minimum=1)
    return 60.0 * m / (k * t)


def shaft_speed_from_period_rpm(period_s: float, magnets: int = SHAFT_MAGNETS) -> float:
    """Meter-shaft speed [r/min] from the time ``period_s`` [s] between successive edges.

    ``n = 60 / (magnets * period_s)``.  A stalled shaft has no finite period; detecting
    "no edge for longer than expected" is the caller's job.
    """
    p = v.positive("period_s", period_s)
    k = v.count("magnets", magnets, minimum=1)
    return 60.0 / (k * p)


# --- units ---------------------------------------------------------------------------


def kg_h_to_g_min(rate_kg_h: float) -> float:
    """Convert a mass flow from kg/h to g/min (``* 1000 / 60``)."""
    return v.non_negative("rate_kg_h", rate_kg_h) * 1000.0 / 60.0


def g_min_to_kg_h(flow_g_min: float) -> float:
    """Convert a mass flow from g/min to kg/h (``* 60 / 1000``)."""
    return v.non_negative("flow_g_min", flow_g_min) * 60.0 / 1000.0


# --- rate model (G2) -----------------------------------------------------------------


def _rate_args(
    speed_kmh: float, width_per_motor_m: float, motors: int, slip: float
) -> tuple[float, float, int, float]:
    return (
        v.non_negative("speed_kmh", speed_kmh),
        v.positive("width_per_motor_m", width_per_motor_m),
        v.count("motors", motors, minimum=1),
        v.positive("slip", slip),
    )


def per_motor_flow_g_min(
    rate_kg_ha: float,
    speed_kmh: float,
    width_per_motor_m: float,
    motors: int = 2,
    slip: float = DEFAULT_SLIP,
) -> float:
    """Discharge [g/min] one motor must deliver for ``rate_kg_ha`` [kg/ha] (G2).

    ``q_motor = Q * k_v * V * B / 0.6`` with ``V = speed_kmh`` [km/h] and
    ``B = width_per_motor_m`` [m].  ``motors`` is validated but does not enter: every
    motor serves its own width ``B``.
    """
    q = v.non_negative("rate_kg_ha", rate_kg_ha)
    speed, width, _, k_v = _rate_args(speed_kmh, width_per_motor_m, motors, slip)
    return q * k_v * speed * width / _KG_HA_PER_G_MIN_M_KMH


def total_flow_g_min(
    rate_kg_ha: float,
    speed_kmh: float,
    width_per_motor_m: float,
    motors: int = 2,
    slip: float = DEFAULT_SLIP,
) -> float:
    """Total discharge [g/min] of all ``motors`` for ``rate_kg_ha`` [kg/ha] (G2).

    ``q = Q * k_v * V * B * N / 0.6`` (swath ``N * B`` metres).
    """
    q = v.non_negative("rate_kg_ha", rate_kg_ha)
    speed, width, n, k_v = _rate_args(speed_kmh, width_per_motor_m, motors, slip)
    return q * k_v * speed * width * n / _KG_HA_PER_G_MIN_M_KMH


def rate_kg_ha(
    total_flow_g_min: float,
    speed_kmh: float,
    width_per_motor_m: float,
    motors: int = 2,
    slip: float = DEFAULT_SLIP,
) -> float:
    """Application rate [kg/ha] given the total discharge [g/min] of all motors (G2).

    ``Q = 0.6 * q / (k_v * V * B * N)``.  The speed must be > 0 (at standstill any
    discharge is an infinite rate).
    """
    q = v.non_negative("total_flow_g_min", total_flow_g_min)
    speed = v.positive("speed_kmh", speed_kmh)
    _, width, n, k_v = _rate_args(speed, width_per_motor_m, motors, slip)
    return _KG_HA_PER_G_MIN_M_KMH * q / (k_v * speed * width * n)


def per_motor_flow_from_kg_h(rate_kg_h: float, motors: int = 2) -> float:
    """Per-motor discharge [g/min] for a manual-mode rate ``rate_kg_h`` [kg/h].

    Manual rates are totals over all motors, shared equally:
    ``kg_h_to_g_min(rate_kg_h) / motors``.
    """
    n = v.count("motors", motors, minimum=1)
    return kg_h_to_g_min(rate_kg_h) / n
