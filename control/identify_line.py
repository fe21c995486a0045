"""Identification of the liquid line (DOMAIN L1) from pump-command steps and the
flowmeter (the ``identify`` procedure on the liquid rig).

``y = K e^{-tau s}/(T s + 1) u``: linear in ``K`` for given ``(T, tau)``, which are found
by nested golden-section searches of the residual (variable projection), as the motor's
fit in :mod:`control.identify`; 95 % intervals from the Jacobian widened by the
residuals' long-run variance. Decision: the dead time is fitted, not taken from either of
the liquid paper's two values (its simulation section and its plant disagree on tau).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from control import _validate as v
from control.identify import ci95, grid_then_golden
from control.text import Msg


@dataclass(frozen=True)
class LineFit:
    """The identified liquid line ``K e^{-tau s}/(T s + 1)``: ``gain`` K, ``lag_s`` T,
    ``delay_s`` tau; ``ci`` 95 % half-widths; ``r2`` of the flow samples;
    ``residual_rms_m3_h`` [m^3/h]; ``samples`` used."""

    gain: float
    lag_s: float
    delay_s: float
    r2: float
    ci: dict[str, float]
    residual_rms_m3_h: float
    samples: int
    #: Flowmeter minus model flow [m^3/h], per sample.
    residuals_m3_h: tuple[float, ...] = ()


def fopdt_response(command_t_s: np.ndarray, command_m3_h: np.ndarray, t_s: np.ndarray,
                   lag_s: float, delay_s: float) -> np.ndarray:
    """Unit-gain response at ``t_s`` to the held command staircase (from 0 at rest)."""
    du = np.diff(np.concatenate([[0.0], command_m3_h]))
    x = t_s[:, None] - (command_t_s[None, :] + delay_s)
    return np.asarray((np.where(x > 0.0, 1.0 - np.exp(-np.maximum(x, 0.0) / lag_s), 0.0)
                       * du[None, :]).sum(axis=1))


def fit_line(command_t_s: np.ndarray, command_m3_h: np.ndarray, t_s: np.ndarray,
             flow_m3_h: np.ndarray, *, lag_range_s: tuple[float, float] = (0.1, 60.0),
             delay_range_s: tuple[float, float] = (0.0, 30.0)) -> LineFit:
    """Fit K, T and tau of the liquid line to flowmeter samples ``flow_m3_h`` at ``t_s``
    under the command staircase (times [s] on one clock; the line at rest before it)."""
    ct = v.array("command_t_s", command_t_s)
    cu = v.array("command_m3_h", command_m3_h)
    t = v.array("t_s", t_s, min_len=10)
    y = v.array("flow_m3_h", flow_m3_h, min_len=10)
    if ct.size != cu.size or t.size != y.size:
        raise ValueError(Msg("command_t_s/command_m3_h and t_s/flow_m3_h must pair up"))

    def ls(lag: float, delay: float) -> tuple[float, np.ndarray, np.ndarray]:
        x = fopdt_response(ct, cu, t, lag, delay)
        k = float(np.dot(x, y) / np.dot(x, x)) if np.dot(x, x) > 0 else 0.0
        return k, k * x - y, x

    def best_lag(delay: float) -> tuple[float, float]:
        return grid_then_golden(lambda lag: float(np.sum(ls(lag, delay)[1] ** 2)),
                                 lag_range_s[0], lag_range_s[1], 1e-4, log=True)

    delay, _ = grid_then_golden(lambda d: best_lag(d)[1], delay_range_s[0],
                                 delay_range_s[1], 1e-4, points=31)
    lag, _ = best_lag(delay)
    k, res, x = ls(lag, delay)
    h_l, h_d = 1e-4 * lag, 1e-4 * max(delay, 1.0)
    jl = k * (fopdt_response(ct, cu, t, lag + h_l, delay)
              - fopdt_response(ct, cu, t, lag - h_l, delay)) / (2 * h_l)
    jd = k * (fopdt_response(ct, cu, t, lag, delay + h_d)
              - fopdt_response(ct, cu, t, lag, max(delay - h_d, 0.0))) / (
                  delay + h_d - max(delay - h_d, 0.0))
    ci = ci95(np.column_stack([x, jl, jd]), res)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    ss_res = float(np.dot(res, res))
    return LineFit(gain=k, lag_s=float(lag), delay_s=float(delay),
                   r2=1.0 - ss_res / ss_tot if ss_tot > 0 else 0.0,
                   ci={"gain": float(ci[0]), "lag_s": float(ci[1]), "delay_s": float(ci[2])},
                   residual_rms_m3_h=float(np.sqrt(ss_res / y.size)), samples=int(y.size),
                   residuals_m3_h=tuple(float(x) for x in -res))
