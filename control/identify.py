"""Identification of the rigs' plants from bench records (the ``identify`` procedure).

Granular motor (DOMAIN G3 + G6): ``T dn/dt = n_ss(V) - n``, ``n_ss = a V + b`` while the
motor turns, 0 below the stop voltage. The records are what the PLC gives: the time of
each shaft Hall edge (its edge-time register, 0.1 ms) with the pulse count there, and
the voltage commanded each cycle. Each edge-to-edge interval is *exactly* a quarter
turn (4 magnets), so the fit is made on positions, not on edge-period speeds:

* the model's revolutions over each interval, ``a A_i + b B_i``, must be the interval's
  pulses / 4 (``A``, ``B``: the lag's position responses to the inputs ``V`` and ``1``
  while the motor is on, integrated exactly per held segment); for a given lag ``T``
  and output latency ``delta`` (PLC clock of the command to the DA switching) this is
  linear least squares in ``a`` and ``b``; ``T`` and ``delta`` are found by nested
  golden-section searches of the residual (variable projection);
* confidence intervals: 95 % (1.96 sigma) from the Jacobian of the residuals at the
  optimum and the residual variance, widened by the batch-means estimate of the
  residuals' long-run variance (the motor's slow speed drift makes neighbouring
  intervals err together for tens of seconds; without it the interval was 2-3x too
  narrow on the simulated bench). Measured coverage (60 fits of 2 step records on the
  simulated bench, noise on, 3 plants): the truth was inside the lag's interval in 58,
  inside the gain's in 50 -- the drift over a whole record is longer than a batch, so
  read the gain's interval as about 1.5 sigma, not 2;
* ``r2``: of the interval-mean speeds ``15 pulses / dt`` against the model's;
* the stop voltage from a slow downward voltage ramp: after the last edge the shaft
  rests within a quarter turn of it, so the crossing time ``t_s`` of the stop voltage
  satisfies ``theta(t_s) + n(t_s) T / 60 in [theta_L, theta_L + 1/4)`` (the coast of the
  lag), the position ``theta`` from the fitted model aligned on the ramp's last edges;
  the estimate is the middle of that interval, the half-width its uncertainty. The
  start voltage from the upward ramp the same way: the first edge comes within a
  quarter turn of the start. (A voltage held per cycle is a staircase; the model
  integrates it as such.)

Liquid line (DOMAIN L1): :mod:`control.identify_line` (the same searches and intervals).

Decision (the papers are silent on identification): the dead zone reported is the
*stop* voltage (the controller's ``stop_voltage_v``: below it the motor does not turn),
the start voltage beside it; a motor whose n(Vc) line reaches 0 r/min above its stop
voltage (``-b/a > V_stop``) has its dead zone where the line crosses zero.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from control import _validate as v
from control.text import Msg

#: Shaft magnets (DOMAIN §3): one edge-to-edge interval is 1/4 turn.
PULSES_PER_REV = 4
#: 95 % two-sided normal quantile.
Z95 = 1.96
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def golden_min(f: Callable[[float], float], lo: float, hi: float,
               tol: float) -> tuple[float, float]:
    """Minimum of a unimodal ``f`` on [lo, hi] to ``tol``: (x, f(x))."""
    a, b = lo, hi
    c, d = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tol:
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - _GOLDEN * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + _GOLDEN * (b - a)
            fd = f(d)
    x = 0.5 * (a + b)
    return x, f(x)


def grid_then_golden(f: Callable[[float], float], lo: float, hi: float, tol: float,
                      points: int = 24, log: bool = False) -> tuple[float, float]:
    """Coarse grid (to find the basin), then golden section between its neighbours."""
    xs = np.geomspace(lo, hi, points) if log else np.linspace(lo, hi, points)
    vals = [f(float(x)) for x in xs]
    i = int(np.argmin(vals))
    a, b = float(xs[max(i - 1, 0)]), float(xs[min(i + 1, points - 1)])
    return golden_min(f, a, b, tol)


def _inflation(res: np.ndarray) -> float:
    """How much wider than for independent residuals the intervals must be (>= 1):
    ``sqrt(m var(batch means) / var(res))`` over batches of ``m`` neighbours (at least 8
    batches). The batch-means estimate of the long-run variance also sees the motor's
    slow drift (tens of seconds), which a lag-1 autocorrelation does not."""
    n = res.size
    m = max(n // 8, 1)
    if n < 16 or not np.any(res):
        return 1.0
    k = n // m
    means = res[: k * m].reshape(k, m).mean(axis=1)
    var = float(np.var(res))
    return math.sqrt(max(1.0, m * float(np.var(means)) / var)) if var > 0 else 1.0


def ci95(jac: np.ndarray, res: np.ndarray) -> np.ndarray:
    """Half-widths of the 95 % intervals of the parameters (columns of ``jac``)."""
    dof = max(res.size - jac.shape[1], 1)
    s2 = float(np.dot(res, res)) / dof
    cov = s2 * np.linalg.pinv(jac.T @ jac)
    return np.asarray(Z95 * _inflation(res) * np.sqrt(np.maximum(np.diag(cov), 0.0)))


# --- granular motor ----------------------------------------------------------------------
@dataclass(frozen=True)
class MotorRecord:
    """A granular identification record on the PLC clock [s].

    ``command_t_s``/``command_v``: the voltage commanded from each time on (a held
    staircase, increasing times; before the first, 0 V with the shaft at rest);
    ``edge_t_s``/``edge_count``: the time of a shaft edge and the pulse count there
    (increasing; consecutive entries may differ by more than one pulse when a read
    missed an edge time).
    """

    command_t_s: np.ndarray
    command_v: np.ndarray
    edge_t_s: np.ndarray
    edge_count: np.ndarray

    def __post_init__(self) -> None:
        ct = v.array("command_t_s", self.command_t_s)
        cv = v.array("command_v", self.command_v)
        et = v.array("edge_t_s", self.edge_t_s, min_len=0)
        ec = v.array("edge_count", self.edge_count, min_len=0)
        if ct.size != cv.size or et.size != ec.size:
            raise ValueError(Msg("command_t_s/command_v and edge_t_s/edge_count must pair up"))
        if np.any(np.diff(ct) <= 0) or np.any(np.diff(et) <= 0) or np.any(np.diff(ec) <= 0):
            raise ValueError(Msg("record times and counts must increase"))
        object.__setattr__(self, "command_t_s", ct)
        object.__setattr__(self, "command_v", cv)
        object.__setattr__(self, "edge_t_s", et)
        object.__setattr__(self, "edge_count", ec)


def lag_positions(seg_t_s: np.ndarray, seg_u: np.ndarray, t_s: np.ndarray,
                  lag_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Position [rev] and speed of a first-order lag from rest at ``seg_t_s[0]``.

    The lag's input (a steady speed [r/min]) is ``seg_u[j]`` from ``seg_t_s[j]`` on; the
    response is exact for the held segments. Returns (theta(t_s), n(t_s)); times before
    the first segment give 0.
    """
    n_seg = seg_t_s.size
    n0 = np.zeros(n_seg)
    th0 = np.zeros(n_seg)
    n, th = 0.0, 0.0
    times, inputs = seg_t_s.tolist(), seg_u.tolist()
    for j in range(n_seg - 1):  # the state at each segment start, exactly
        dt = times[j + 1] - times[j]
        uj = inputs[j]
        decay = math.exp(-dt / lag_s)
        n0[j], th0[j] = n, th
        th += (uj * dt + (n - uj) * lag_s * (1.0 - decay)) / 60.0
        n = uj + (n - uj) * decay
    n0[-1], th0[-1] = n, th
    idx = np.searchsorted(seg_t_s, t_s, side="right") - 1
    ok = idx >= 0
    jj = np.maximum(idx, 0)
    x = np.where(ok, t_s - seg_t_s[jj], 0.0)
    u = seg_u[jj]
    e = np.exp(-x / lag_s)
    theta = th0[jj] + (u * x + (n0[jj] - u) * lag_s * (1.0 - e)) / 60.0
    speed = u + (n0[jj] - u) * e
    return np.where(ok, theta, 0.0), np.where(ok, speed, 0.0)


@dataclass(frozen=True)
class MotorFit:
    """The identified motor: ``n_ss = gain_rpm_per_v * V + offset_rpm`` while on, lag
    ``lag_s`` [s], output latency ``delay_s`` [s]; ``ci`` the 95 % half-widths of
    ``gain_rpm_per_v``, ``offset_rpm``, ``lag_s``; ``r2`` of the interval speeds;
    ``residual_rms_rpm`` the rms speed residual; ``intervals`` the edge intervals used;
    ``residuals_rpm`` each interval's measured minus model speed."""

    gain_rpm_per_v: float
    offset_rpm: float
    lag_s: float
    delay_s: float
    r2: float
    ci: dict[str, float]
    residual_rms_rpm: float
    intervals: int
    #: Measured minus model interval speed [r/min], per interval in record order.
    residuals_rpm: tuple[float, ...] = ()


def held_segments(t_s: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The staircase without repeats: a value held over many cycles is one segment (the
    lag's response does not depend on where a held input was re-commanded)."""
    keep = np.concatenate([[True], values[1:] != values[:-1]])
    return t_s[keep], values[keep]


def _motor_basis(rec: MotorRecord, on_v: float, lag_s: float,
                 delay_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-interval revolutions of the inputs V*on and on (the two columns of a, b)."""
    seg_t, volts = held_segments(rec.command_t_s + delay_s, rec.command_v)
    on = volts >= on_v
    th_a, _ = lag_positions(seg_t, np.where(on, volts, 0.0), rec.edge_t_s, lag_s)
    th_b, _ = lag_positions(seg_t, on.astype(float), rec.edge_t_s, lag_s)
    return np.diff(th_a), np.diff(th_b)


def _motor_ls(recs: Sequence[MotorRecord], on_v: float, lag_s: float,
              delay_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(a, b), the residuals [rev], the design matrix and the observations for (lag,
    delay); intervals within each record only."""
    cols = [_motor_basis(r, on_v, lag_s, delay_s) for r in recs]
    x = np.column_stack([np.concatenate([c[0] for c in cols]),
                         np.concatenate([c[1] for c in cols])])
    obs = np.concatenate([np.diff(r.edge_count) / PULSES_PER_REV for r in recs])
    coef, *_ = np.linalg.lstsq(x, obs, rcond=None)
    return coef, x @ coef - obs, x, obs


def fit_motor(records: MotorRecord | Sequence[MotorRecord], *, on_voltage_v: float,
              lag_range_s: tuple[float, float] = (0.05, 20.0),
              delay_max_s: float = 0.2) -> MotorFit:
    """Fit gain, offset, lag and output latency of the granular motor to the records
    (each from rest, on its own clock).

    ``on_voltage_v``: commands at or above it turn the motor (the records' steps must
    stay clear of the dead zone: 0 V or well above it). Raises ``ValueError`` when the
    records hold fewer than 8 edge intervals.
    """
    recs = [records] if isinstance(records, MotorRecord) else list(records)
    on_v = v.positive("on_voltage_v", on_voltage_v)
    lo, hi = (v.positive("lag_range_s[0]", lag_range_s[0]),
              v.positive("lag_range_s[1]", lag_range_s[1]))
    d_max = v.non_negative("delay_max_s", delay_max_s)
    n_int = sum(max(r.edge_t_s.size - 1, 0) for r in recs)
    if n_int < 8:
        raise ValueError(Msg("the records hold {n_int} edge intervals; a motor fit needs at "
                             "least 8",
                             n_int=n_int))

    def cost(lag: float, delay: float) -> float:
        res = _motor_ls(recs, on_v, lag, delay)[1]
        return float(np.dot(res, res))

    def best_lag(delay: float) -> tuple[float, float]:
        return grid_then_golden(lambda lag: cost(lag, delay), lo, hi, 1e-4, log=True)

    if d_max > 0.0:
        delay, _ = grid_then_golden(lambda d: best_lag(d)[1], 0.0, d_max, 2e-4, points=9)
    else:
        delay = 0.0
    lag, _ = best_lag(delay)
    coef, res, x, obs = _motor_ls(recs, on_v, lag, delay)
    a, b = float(coef[0]), float(coef[1])
    # Jacobian in (a, b, lag): the lag column by central differences.
    h = 1e-4 * lag
    dlag = (_motor_ls(recs, on_v, lag + h, delay)[2] @ coef
            - _motor_ls(recs, on_v, lag - h, delay)[2] @ coef) / (2 * h)
    ci = ci95(np.column_stack([x, dlag]), res)
    dt = np.concatenate([np.diff(r.edge_t_s) for r in recs])
    obs_rpm = 60.0 * obs / dt
    mod_rpm = 60.0 * (x @ coef) / dt
    ss_tot = float(np.sum((obs_rpm - obs_rpm.mean()) ** 2))
    ss_res = float(np.sum((obs_rpm - mod_rpm) ** 2))
    return MotorFit(gain_rpm_per_v=a, offset_rpm=b, lag_s=float(lag),
                    delay_s=float(delay), r2=1.0 - ss_res / ss_tot if ss_tot > 0 else 0.0,
                    ci={"gain_rpm_per_v": float(ci[0]), "offset_rpm": float(ci[1]),
                        "lag_s": float(ci[2])},
                    residual_rms_rpm=float(np.sqrt(ss_res / obs_rpm.size)),
                    intervals=int(obs_rpm.size),
                    residuals_rpm=tuple(float(x) for x in obs_rpm - mod_rpm))


# --- the dead zone ------------------------------------------------------------------------
@dataclass(frozen=True)
class Threshold:
    """A voltage [V] found from a ramp: ``voltage_v`` +- ``half_width_v``."""

    voltage_v: float
    half_width_v: float


def _ramp_positions(rec: MotorRecord, fit: MotorFit, stop_v: float,
                    t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    seg_t, volts = held_segments(rec.command_t_s + fit.delay_s, rec.command_v)
    on = volts >= stop_v
    u = np.where(on, np.maximum(0.0, fit.gain_rpm_per_v * volts + fit.offset_rpm), 0.0)
    return lag_positions(seg_t, u, t_s, fit.lag_s)


def _voltage_at(rec: MotorRecord, t_s: float, delay_s: float) -> float:
    j = int(np.searchsorted(rec.command_t_s + delay_s, t_s, side="right")) - 1
    return float(rec.command_v[max(j, 0)])


def stop_voltage(ramp: MotorRecord, fit: MotorFit, *, align_edges: int = 6) -> Threshold:
    """The stop voltage from a record of a slow *downward* ramp through it (running at
    its start, at rest at its end): see the module docstring. ``align_edges``: how many
    of the last edges align the model's position (its speed drift moves a longer
    alignment off)."""
    if ramp.edge_t_s.size < 2:
        raise ValueError(Msg("the ramp record has fewer than 2 shaft edges: it did not start "
                             "above the stop voltage"))
    v_lo, v_hi = float(ramp.command_v.min()), float(ramp.command_v.max())
    tail_t = ramp.edge_t_s[-align_edges:]
    tail_pos = (ramp.edge_count[-align_edges:] - ramp.edge_count[-1]) / PULSES_PER_REV

    def rest_minus_last(stop_v: float) -> float:
        """Where the model shaft comes to rest, relative to the last edge [rev]."""
        th, _ = _ramp_positions(ramp, fit, stop_v, tail_t)
        phase = float(np.mean(tail_pos - th))
        end = np.array([ramp.command_t_s[-1] + fit.delay_s + 20.0 * fit.lag_s])
        th_end, _ = _ramp_positions(ramp, fit, stop_v, end)
        return float(th_end[0]) + phase

    # rest_minus_last decreases with the stop voltage: find where it is 0 and 1/4.
    hi_v = _bisect(lambda s: rest_minus_last(s), v_lo, v_hi, 0.0)
    lo_v = _bisect(lambda s: rest_minus_last(s), v_lo, v_hi, 1.0 / PULSES_PER_REV)
    return Threshold(0.5 * (lo_v + hi_v), 0.5 * abs(hi_v - lo_v))


def start_voltage(ramp: MotorRecord, fit: MotorFit) -> Threshold:
    """The start voltage from a record of a slow *upward* ramp from rest: the first edge
    comes after at most a quarter turn; the start lies between the voltage at which the
    model turns exactly 1/4 turn by the first edge and the voltage at the first edge."""
    if ramp.edge_t_s.size < 1:
        raise ValueError(Msg("the ramp record has no shaft edge: the motor never started"))
    t_first = float(ramp.edge_t_s[0])
    v_first = _voltage_at(ramp, t_first, fit.delay_s)
    v_lo = float(ramp.command_v.min())

    def turned(start_v: float) -> float:
        th, _ = _ramp_positions(ramp, fit, start_v, np.array([t_first]))
        return float(th[0])

    lo_v = _bisect(turned, v_lo, v_first, 1.0 / PULSES_PER_REV)
    return Threshold(0.5 * (lo_v + v_first), 0.5 * (v_first - lo_v))


def _bisect(f: Callable[[float], float], lo: float, hi: float, level: float,
            tol: float = 1e-4) -> float:
    """The x in [lo, hi] where the decreasing ``f`` falls through ``level`` (an end when
    it does not cross)."""
    if f(lo) <= level:
        return lo
    if f(hi) > level:
        return hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if f(mid) > level:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
