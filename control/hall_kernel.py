"""Compiled core of the Hall-predictive speed controller: one cycle = observe + control.

The granular rig measures its shaft speed with 4 Hall pulses per revolution, read by the
PLC every 100 ms (DOMAIN §3): an edge period is a *mean* speed over the last quarter turn,
up to 2.3 s old at 6.5 r/min. A PID on that number either limit-cycles (fast gains) or
crawls (gentle gains). This controller instead runs the motor model between edges and
uses every edge to correct it:

* **prediction** -- the model ``T dn/dt = n_ss(u) - n`` with the calibration's n(Vc)
  (``n_ss = (1 + k)(a u + b) + d`` above the stop voltage, else 0), an estimated gain
  error ``k`` (relative), bias ``d`` [r/min] and lag ``T`` [s] (starting at the nominal
  one), advanced exactly (zero-order hold) over each measured PLC-clock interval. The
  model also integrates its revolutions ``theta`` and the sensitivities ``s = dn/dd``,
  ``S = dtheta/dd`` (the same lag with input 1 / 0 for motor on / off), ``s_k = dn/dk``,
  ``S_k`` (input ``a u + b`` while on) and ``z = dn/dT``, ``Z = dtheta/dT``, kept per
  cycle in a ring of :data:`HISTORY` entries.
* **correction on an edge** -- the PLC gives the edge-to-edge period ``P`` and the time
  of the last edge (0.1 ms ticks), so the measured speed is *exactly* the mean over
  ``[t_e - P, t_e]``: ``m = 60 (1 + eps_k) / (4 P)``, where ``eps_k`` is the learnt
  spacing error of the gap that ended at this edge (``k`` = counter mod 4).
* **the magnet ring** -- real magnets sit a fraction of a spacing off their quarter
  turns (+-0.5 % of a spacing is +-0.5 % of speed on that edge, repeating every
  revolution). Fed to the correction, that periodic error moved the voltage once a
  revolution (1.0-1.3 % peak to peak of speed on the wide grid). Over a whole revolution
  the errors sum to zero, so when two consecutive revolutions took the same time
  (within :data:`REV_STEADY`) and no period of them is more than :data:`SPACING_MAX` off
  the others, the shaft is steady and the newest gap's share of the revolution *is* its
  spacing: ``eps_k`` moves towards ``4 P / P_rev - 1`` at :data:`SPACING_RATE`. The ring is
  a property of the shaft, so what is learnt persists across runs (a stop, a new
  target). (Learning from any revolution was tried first: accelerating revolutions bias
  it. Replacing the quarter-turn innovation by the revolution's was tried too: it mixes
  the rise at full voltage into the bias at the holding voltage.)
* The model's mean over the same interval is
  ``p = 60 (theta(t_e) - theta(t_e - P)) / P`` and its sensitivities
  ``h = 60 (S(t_e) - S(t_e - P)) / P`` (to the bias), ``h_k`` (to the gain, from
  ``S_k``) and ``g`` (to the lag, from ``Z``). One innovation ``e = m - p``, three
  unknowns: the update of least norm in the prior scales ``sigma_d`` (bias), ``sigma_k``
  (gain) and ``sigma_T`` (lag), ``dd = kappa e sd h / (sd h^2 + sk h_k^2 + sT g^2)``,
  ``dk = kappa e sk h_k / (...)``, ``dT = kappa e sT g / (...)``: in steady running ``g``
  is 0 and the innovation is shared by bias and gain; at the end of a rise, where a lag
  error shows, most of it is lag (a plant 20 % slower than the model is not a bias).
  The gain is the structure of a motor off its calibration (the plant grids are gain x
  dead zone x lag): an error seen during the full-voltage rise, where ``h_k`` is
  ``a v_max + b`` (58 r/min), weighs on the holding voltage only by ``a u + b`` (the
  target), where a bias would carry it whole into the feed-forward. With bias and lag
  alone the narrow grid's plant g1.05 dz+0.05 lag1.2 overshot 2.8-4.7 % against
  allowances of 2.0-2.7 % at 19 r/min and 50 kg/h (the rise's shortfall went into the
  bias and raised the feed-forward); with ``sigma_k`` = 0.1 the same gains passed all
  104 narrow cases (kernel replay of bench/control.py; 1226 of 1248 over 4 shaft
  phases x 3 magnet rings, against 1189), the re-tuned schedule 1239.
  ``kappa`` is the segment's correction gain (1 = match this edge exactly); ``T`` stays
  within [0.5, 2] x nominal, ``|k| <= k_max``. Because the model is linear in ``d``,
  ``k`` and ``T`` to first order
  for the held inputs, the whole stored trajectory and the current state are shifted by
  the changes times their sensitivities: the next edge is compared with the trajectory
  the corrected model would have predicted.
  ``|d| <= d_max`` (a bias beyond it is a plant far from its calibration: the engine's
  stall and off-rate checks handle it). An interval whose mean sensitivity is below
  ``h_min`` (the model's motor was mostly off: a restart after a standstill) carries no
  information about ``d`` and is skipped. (A two-state Kalman filter of speed and bias
  errors was tried here and lost to this on the plant grid: a gain error seen during
  the full-voltage rise is not the bias at the holding voltage.) A bias-only correction
  overshot on plants with a slower lag (4-12 % against an allowance of ~3 %); the lag
  term removed that.
* **a missing edge is information** -- no edge since ``t_ref`` (the last edge) means the
  shaft turned less than one pulse spacing: if the model predicts more than
  ``(1 + margin)`` spacings, the same correction is applied towards the bound
  ``60 (1 + margin) / (4 (t - t_ref))`` (one-sided: it only slows the model).
* **control** -- a positional PID on the *predicted* speed with the feed-forward from
  the corrected model (``((n* - d)/(1 + k) - b)/a``), conditional anti-windup, derivative on the
  prediction, output clamped to ``[v_stop, v_max]`` while a speed is asked for, and to
  ``[0, v_max]`` only while the prediction is more than 10 % above the target (braking
  between presets). When the output saturates towards the target and one more cycle at
  that voltage would take the model past it, :func:`_land` holds the voltage that lands
  the model on the target at the end of the cycle instead (a minimum-time move switches
  inside a cycle; switching at the next read overshot by up to 0.1 s of full voltage).
  Holding a speed below the stop voltage is refused: there the motor's
  behaviour is the least known part of the plant (static friction), and the model's
  "off" state would hide the shaft from the bias estimate.

The functions work on three arrays the caller owns (``state`` float64[:data:`N_F`],
``istate`` int64[:data:`N_I`], ``hist`` float64[:data:`HISTORY`, :data:`N_H`]) and a model
vector (:data:`M_*`), so the engine (one controller) and the tuners' population kernel
(N controllers) run the *same compiled code*; a test replays an engine cycle log through
:func:`hall_cycle` and reproduces every commanded voltage. The file also holds the
simulated closed loop (:func:`sim_run`, :func:`sim_population`) and is longer than the
house's ~400 lines for that reason: numba's on-disk cache tracks the file a function
lives in, not the files it calls, so the loop and the controller it runs must share one.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from control._types import FloatArray, IntArray

#: Cycles of model trajectory kept (25.6 s at 100 ms: an edge period at the slowest
#: holdable speed, 3.25 r/min, is 4.6 s).
HISTORY = 256

# float state
#: Edge periods kept for the revolution innovation (>= the pulses per revolution).
MAX_PULSES = 8
(F_T, F_N, F_D, F_TH, F_S, F_SI, F_U, F_NSS, F_ON, F_I, F_PREV, F_REF, F_INNOV, F_P, F_DT,
 F_FF, F_DD, F_LAG, F_Z, F_ZI, F_G, F_SG, F_SGI, F_LIN0) = range(24)
F_PER = 24  # MAX_PULSES edge periods [s], a ring
F_EPS = F_PER + MAX_PULSES  # learnt spacing error of each gap (relative), by count % pulses
N_F = F_EPS + MAX_PULSES
# int state: initialised, last clock [ms], last count, ring head, ring length, PID running,
# edges seen, consecutive periods in the period ring and its head
I_INIT, I_CLOCK, I_COUNT, I_HEAD, I_LEN, I_PID, I_EDGES, I_NPER, I_PHEAD = range(9)
N_I = 9
# history columns: time, theta, n, n_ss, S, s, on, z = dn/dT, Z = dtheta/dT, the gain's
# sensitivities s_g = dn/dg, S_g = dtheta/dg and its input (the nominal n(Vc) while on)
H_T, H_TH, H_N, H_NSS, H_SI, H_S, H_ON, H_Z, H_ZI, H_SG, H_SGI, H_LIN0 = range(12)
N_H = 12
# model vector: slope a, intercept b, stop voltage, max voltage, lag (nominal), d_max,
# margin, h_min, pulses per revolution, prior scales of the bias [r/min] and of the lag
# (relative to the nominal lag), prior scale of the gain error (relative) and its bound
(M_A, M_B, M_STOP, M_VMAX, M_LAG, M_DMAX, M_MARGIN, M_HMIN, M_PULSES, M_SIG_D,
 M_SIG_LAG, M_SIG_G, M_GMAX) = range(13)
N_M = 13

MODE_OFF, MODE_OPEN, MODE_CLOSED = 0, 1, 2
_WRAP = 1 << 32
_HALF = 1 << 31


@njit(cache=True)
def _advance(n0: float, n_ss: float, tau: float, lag: float) -> tuple[float, float]:
    """First-order lag held at ``n_ss`` for ``tau`` s: (n(tau), integral of n dt)."""
    e = math.exp(-tau / lag)
    return n_ss + (n0 - n_ss) * e, n_ss * tau + (n0 - n_ss) * lag * (1.0 - e)


@njit(cache=True)
def _advance_z(z0: float, n0: float, n_ss: float, tau: float,
               lag: float) -> tuple[float, float]:
    """Sensitivity to the lag over a held step: (dn/dT (tau), integral of it dt)."""
    e = math.exp(-tau / lag)
    z = e * (z0 + (n0 - n_ss) * tau / (lag * lag))
    zi = z0 * lag * (1.0 - e) + (n0 - n_ss) * (1.0 - (1.0 + tau / lag) * e)
    return z, zi


@njit(cache=True)
def _at(istate: IntArray, hist: FloatArray, lag: float,
        t: float) -> tuple[bool, float, float, float, float, float]:
    """(ok, theta(t), S(t), n(t), Z(t), S_g(t)) from the ring: the newest entry at or
    before t."""
    head, length = istate[I_HEAD], istate[I_LEN]
    for k in range(length):
        j = (head - k) % HISTORY
        tj = hist[j, H_T]
        if tj <= t + 1e-9:
            tau = t - tj if t > tj else 0.0
            n_t, i_n = _advance(hist[j, H_N], hist[j, H_NSS], tau, lag)
            _, i_s = _advance(hist[j, H_S], hist[j, H_ON], tau, lag)
            _, i_z = _advance_z(hist[j, H_Z], hist[j, H_N], hist[j, H_NSS], tau, lag)
            _, i_g = _advance(hist[j, H_SG], hist[j, H_LIN0], tau, lag)
            return (True, hist[j, H_TH] + i_n / 60.0, hist[j, H_SI] + i_s / 60.0, n_t,
                    hist[j, H_ZI] + i_z / 60.0, hist[j, H_SGI] + i_g / 60.0)
    return False, 0.0, 0.0, 0.0, 0.0, 0.0


@njit(cache=True)
def _oldest_t(istate: IntArray, hist: FloatArray) -> float:
    j = (istate[I_HEAD] - istate[I_LEN] + 1) % HISTORY
    t: float = hist[j, H_T]  # an element of a float64 array
    return t


@njit(cache=True)
def _correct(state: FloatArray, istate: IntArray, hist: FloatArray, model: FloatArray,
             delta: float, delta_lag: float, delta_g: float) -> None:
    """Shift the bias by ``delta``, the lag by ``delta_lag`` and the gain error by
    ``delta_g`` (each bounded) and the trajectory by their sensitivities (first order in
    the changes)."""
    d_max = model[M_DMAX]
    new = state[F_D] + delta
    new = d_max if new > d_max else new
    new = -d_max if new < -d_max else new
    delta = new - state[F_D]
    state[F_D] = new
    lag0 = model[M_LAG]
    new_lag = state[F_LAG] + delta_lag
    new_lag = 2.0 * lag0 if new_lag > 2.0 * lag0 else new_lag
    new_lag = 0.5 * lag0 if new_lag < 0.5 * lag0 else new_lag
    delta_lag = new_lag - state[F_LAG]
    state[F_LAG] = new_lag
    g_max = model[M_GMAX]
    new_g = state[F_G] + delta_g
    new_g = g_max if new_g > g_max else new_g
    new_g = -g_max if new_g < -g_max else new_g
    delta_g = new_g - state[F_G]
    state[F_G] = new_g
    state[F_N] += delta * state[F_S] + delta_lag * state[F_Z] + delta_g * state[F_SG]
    state[F_N] = state[F_N] if state[F_N] > 0.0 else 0.0
    state[F_TH] += delta * state[F_SI] + delta_lag * state[F_ZI] + delta_g * state[F_SGI]
    state[F_NSS] += delta * state[F_ON] + delta_g * state[F_LIN0]
    for k in range(istate[I_LEN]):
        j = (istate[I_HEAD] - k) % HISTORY
        hist[j, H_N] += delta * hist[j, H_S] + delta_lag * hist[j, H_Z] + delta_g * hist[j, H_SG]
        hist[j, H_TH] += (delta * hist[j, H_SI] + delta_lag * hist[j, H_ZI]
                          + delta_g * hist[j, H_SGI])
        hist[j, H_NSS] += delta * hist[j, H_ON] + delta_g * hist[j, H_LIN0]


@njit(cache=True)
def _innovate(state: FloatArray, istate: IntArray, hist: FloatArray, model: FloatArray,
              t0: float, t1: float, measured_rpm: float, kappa: float,
              upper_only: bool) -> float:
    """Compare the model's mean speed over [t0, t1] with ``measured_rpm``; correct.
    Returns the innovation [r/min] (0 when the interval could not be used)."""
    span = t1 - t0
    if span <= 0.0 or istate[I_LEN] == 0:
        return 0.0
    lag = state[F_LAG]
    ok0, th0, s0, _, z0, q0 = _at(istate, hist, lag, t0)
    ok1, th1, s1, _, z1, q1 = _at(istate, hist, lag, t1)
    if not (ok0 and ok1):
        return 0.0
    predicted = (th1 - th0) * 60.0 / span
    h = (s1 - s0) * 60.0 / span
    g = (z1 - z0) * 60.0 / span
    hg = (q1 - q0) * 60.0 / span
    err = measured_rpm - predicted
    if upper_only and err >= 0.0:
        return 0.0
    state[F_INNOV] = err
    if h > model[M_HMIN]:
        # One measurement, three unknowns: the update of least norm in the prior scales
        # (a bias acts in steady running, a gain in proportion to n(Vc), a lag error
        # only while the speed changes).
        sd = model[M_SIG_D] ** 2
        sl = (model[M_SIG_LAG] * model[M_LAG]) ** 2
        sg = model[M_SIG_G] ** 2
        den = sd * h * h + sl * g * g + sg * hg * hg
        _correct(state, istate, hist, model, kappa * err * sd * h / den,
                 kappa * err * sl * g / den, kappa * err * sg * hg / den)
    return err


@njit(cache=True)
def _hold(state: FloatArray, istate: IntArray, hist: FloatArray, model: FloatArray, u: float,
          push: bool) -> None:
    """The voltage held from now to the next read; ``push`` stores a new ring entry,
    otherwise the newest one is rewritten (the output was overridden this cycle)."""
    lin0 = model[M_A] * u + model[M_B]
    lin = (1.0 + state[F_G]) * lin0 + state[F_D]
    on = 1.0 if (u >= model[M_STOP] and lin > 0.0) else 0.0
    state[F_U] = u
    state[F_ON] = on
    state[F_NSS] = lin if on > 0.0 else 0.0
    state[F_LIN0] = lin0 if on > 0.0 else 0.0
    if push:
        istate[I_HEAD] = (istate[I_HEAD] + 1) % HISTORY
        if istate[I_LEN] < HISTORY:
            istate[I_LEN] += 1
    j = istate[I_HEAD]
    hist[j, H_T] = state[F_T]
    hist[j, H_TH] = state[F_TH]
    hist[j, H_N] = state[F_N]
    hist[j, H_NSS] = state[F_NSS]
    hist[j, H_SI] = state[F_SI]
    hist[j, H_S] = state[F_S]
    hist[j, H_ON] = on
    hist[j, H_Z] = state[F_Z]
    hist[j, H_ZI] = state[F_ZI]
    hist[j, H_SG] = state[F_SG]
    hist[j, H_SGI] = state[F_SGI]
    hist[j, H_LIN0] = state[F_LIN0]


#: Largest relative difference of two consecutive revolution periods for the newest to
#: teach the magnets' spacing (a steady shaft), and the learning rate per such edge.
REV_STEADY = 0.003
SPACING_RATE = 0.2
#: Largest spacing error learnt (fraction of a spacing): beyond it a period is not a
#: steady gap (a restart after a standstill, a missed edge).
SPACING_MAX = 0.1


@njit(cache=True)
def _on_edge(state: FloatArray, istate: IntArray, hist: FloatArray, model: FloatArray,
             t_e: float, new: int, period_raw: int, count: int, kappa: float) -> None:
    """A read with ``new`` fresh edges, the last (counter value ``count``) at model time
    ``t_e``."""
    pulses = model[M_PULSES]
    n_rev = int(pulses)
    edges = istate[I_EDGES] + new
    if period_raw > 0 and istate[I_EDGES] > 0:
        period = period_raw / 1e4
        # The ring of consecutive periods: an edge missed between two reads breaks it.
        if new != 1:
            istate[I_NPER] = 0
        istate[I_PHEAD] = (istate[I_PHEAD] + 1) % MAX_PULSES
        state[F_PER + istate[I_PHEAD]] = period
        if istate[I_NPER] < MAX_PULSES:
            istate[I_NPER] += 1
        gap = count % n_rev if n_rev <= MAX_PULSES else 0
        if n_rev <= MAX_PULSES // 2 and new == 1 and istate[I_NPER] >= 2 * n_rev:
            rev1 = 0.0
            rev0 = 0.0
            lo = 1e300
            hi = 0.0
            for k in range(2 * n_rev):
                pk = state[F_PER + (istate[I_PHEAD] - k) % MAX_PULSES]
                lo = pk if pk < lo else lo
                hi = pk if pk > hi else hi
                if k < n_rev:
                    rev1 += pk
                else:
                    rev0 += pk
            share = pulses * period / rev1 - 1.0
            if (abs(rev1 - rev0) < REV_STEADY * rev1 and hi < (1.0 + SPACING_MAX) * lo
                    and abs(share) < SPACING_MAX):
                # Two revolutions alike, every gap within SPACING_MAX of the others: the
                # speed is steady, so this gap's share of the revolution is its spacing.
                state[F_EPS + gap] += SPACING_RATE * (share - state[F_EPS + gap])
        eps = state[F_EPS + gap] if n_rev <= MAX_PULSES else 0.0
        _innovate(state, istate, hist, model, t_e - period, t_e,
                  60.0 * (1.0 + eps) / (pulses * period), kappa, False)
    istate[I_EDGES] = edges
    state[F_REF] = t_e


@njit(cache=True)
def _observe(state: FloatArray, istate: IntArray, hist: FloatArray, model: FloatArray,
             clock_ms: int, count: int, period_raw: int, edge_raw: int,
             kappa: float) -> None:
    """Advance the model to this read and apply what the counters say (module doc)."""
    if istate[I_INIT] == 0:
        state[:] = 0.0
        istate[:] = 0
        istate[I_INIT] = 1
        istate[I_CLOCK] = clock_ms
        istate[I_COUNT] = count
        istate[I_HEAD] = HISTORY - 1
        state[F_LAG] = model[M_LAG]
        return
    dms = (clock_ms - istate[I_CLOCK]) % _WRAP
    if dms >= _HALF:  # the clock went backwards (a PLC restart): no time passed
        dms = 0
    istate[I_CLOCK] = clock_ms
    dt = dms / 1000.0
    state[F_DT] = dt
    lag = state[F_LAG]
    t_now = state[F_T] + dt
    if dt > 0.0:
        z1, i_z = _advance_z(state[F_Z], state[F_N], state[F_NSS], dt, lag)
        state[F_Z] = z1
        state[F_ZI] += i_z / 60.0
        n1, i_n = _advance(state[F_N], state[F_NSS], dt, lag)
        s1, i_s = _advance(state[F_S], state[F_ON], dt, lag)
        q1, i_q = _advance(state[F_SG], state[F_LIN0], dt, lag)
        state[F_SG] = q1
        state[F_SGI] += i_q / 60.0
        state[F_TH] += i_n / 60.0
        state[F_SI] += i_s / 60.0
        state[F_N] = n1
        state[F_S] = s1
        state[F_T] = t_now
    pulses = model[M_PULSES]
    new = (count - istate[I_COUNT]) % _WRAP
    istate[I_COUNT] = count
    if new > 0:
        age_raw = (clock_ms * 10 - edge_raw) % _WRAP
        age = age_raw / 1e4 if age_raw < _HALF else 0.0
        age = dt if age > dt else age
        _on_edge(state, istate, hist, model, t_now - age, new, period_raw, count, kappa)
        return
    # No edge: the shaft turned less than one pulse spacing since the last edge.
    t_ref = state[F_REF]
    if istate[I_LEN] > 0:
        oldest = _oldest_t(istate, hist)
        t_ref = oldest if t_ref < oldest else t_ref
    span = t_now - t_ref
    if span <= 0.0:
        return
    ok, th_ref, _, _, _, _ = _at(istate, hist, lag, t_ref)
    if ok and (state[F_TH] - th_ref) * pulses > 1.0 + model[M_MARGIN]:
        bound = 60.0 * (1.0 + model[M_MARGIN]) / (pulses * span)
        _innovate(state, istate, hist, model, t_ref, t_now, bound, kappa, True)


@njit(cache=True)
def _land(state: FloatArray, model: FloatArray, u: float, target_rpm: float,
          dt: float) -> float:
    """The last cycle of a saturated move: if holding ``u`` for one more cycle (``dt`` s)
    takes the model past the target, the voltage that lands it on the target instead (a
    sampled minimum-time move switches inside the cycle, not at its end)."""
    lag = state[F_LAG]
    e = math.exp(-dt / lag)
    n = state[F_N]
    a, b, d, k = model[M_A], model[M_B], state[F_D], 1.0 + state[F_G]
    lin = k * (a * u + b) + d
    n_ss = lin if (u >= model[M_STOP] and lin > 0.0) else 0.0
    n_next = n_ss + (n - n_ss) * e
    if (n_next - target_rpm) * (n - target_rpm) >= 0.0:
        return u  # the move does not reach the target within this cycle
    need = (target_rpm - n * e) / (1.0 - e)
    u_land: float = ((need - d) / k - b) / a
    if u_land < model[M_STOP] or u_land > model[M_VMAX]:
        return u
    return u_land


@njit(cache=True)
def hall_cycle(state: FloatArray, istate: IntArray, hist: FloatArray, model: FloatArray,
               clock_ms: int, count: int, period_raw: int, edge_raw: int, mode: int,
               target_rpm: float, u_open: float, kp: float, ki: float, kd: float,
               kappa: float, ff_on: int) -> float:
    """One control cycle: observe the counters, compute, hold. Returns the voltage [V].

    ``clock_ms``, ``count``, ``period_raw`` (0.1 ms, 0 = none), ``edge_raw`` (0.1 ms ticks
    of the last edge) are the PLC's raw registers. ``mode``: :data:`MODE_OFF` (0 V),
    :data:`MODE_OPEN` (``u_open`` V, the observer keeps tracking), :data:`MODE_CLOSED`
    (PID on the prediction towards ``target_rpm``). Gains are per second (V per r/min,
    1/s, s); ``kappa`` the correction gain; ``ff_on`` 1 for feed-forward.
    """
    _observe(state, istate, hist, model, clock_ms, count, period_raw, edge_raw, kappa)
    dt = state[F_DT]
    v_max = model[M_VMAX]
    if mode == MODE_CLOSED:
        n_hat = state[F_N]
        ff = 0.0
        if ff_on:
            ff = ((target_rpm - state[F_D]) / (1.0 + state[F_G]) - model[M_B]) / model[M_A]
            ff = 0.0 if ff < 0.0 else (v_max if ff > v_max else ff)
        err = target_rpm - n_hat
        prev = state[F_PREV] if istate[I_PID] == 1 else n_hat
        d_term = -kd * (n_hat - prev) / dt if dt > 0.0 else 0.0
        p_term = kp * err
        candidate = state[F_I] + ki * err * dt
        raw = ff + p_term + candidate + d_term
        # Below the stop voltage only to brake (the model far above the target): holding
        # there is the least known part of the plant (module docstring).
        lo = model[M_STOP] if (target_rpm > 0.0 and err > -0.1 * target_rpm) else 0.0
        u = lo if raw < lo else (v_max if raw > v_max else raw)
        pushing_out = (raw > v_max and err > 0.0) or (raw < lo and err < 0.0)
        if pushing_out and dt > 0.0:
            u = _land(state, model, u, target_rpm, dt)
        if not pushing_out:
            state[F_I] = candidate
        state[F_PREV] = n_hat
        state[F_P] = p_term
        state[F_DD] = d_term
        state[F_FF] = ff
        istate[I_PID] = 1
    else:
        u = u_open if mode == MODE_OPEN else 0.0
        state[F_I] = 0.0
        state[F_P] = 0.0
        state[F_DD] = 0.0
        state[F_FF] = 0.0
        istate[I_PID] = 0
    _hold(state, istate, hist, model, u, True)
    return u


@njit(cache=True)
def hall_override(state: FloatArray, istate: IntArray, hist: FloatArray, model: FloatArray,
                  u: float) -> None:
    """The output actually held this cycle differs from the computed one (a stop)."""
    _hold(state, istate, hist, model, u, False)


# ------------------------------------------------------------------ the simulated loop
# Kept in this file on purpose: numba's on-disk cache is invalidated by a change of the
# file a function lives in, not of the files it calls, so the closed loop of
# control.hall_sim must be compiled from the same file as the controller it runs.

@njit(cache=True)
def sim_run(model: FloatArray, plant: FloatArray, gains: FloatArray, targets: FloatArray,
            ts: float, scan: float, n_out: FloatArray, u_out: FloatArray) -> None:
    """Simulate the loop over ``targets`` [r/min per cycle, <= 0: motor off] with
    ``gains[k]`` = (kp, ki, kd, kappa) in cycle k (a schedule's segment per target); fills
    n_out (true speed at t_k) and u_out (voltage held from t_k) for every cycle."""
    a, b, stop = model[M_A], model[M_B], model[M_STOP]
    u0 = -b / a
    g_true = plant[0] * a
    dz = plant[1]
    stop_true = stop + plant[8]
    lag_true = plant[2] * model[M_LAG]
    state = np.zeros(N_F)
    istate = np.zeros(N_I, dtype=np.int64)
    hist = np.zeros((HISTORY, N_H))
    n = 0.0
    angle = plant[7] / 4.0  # revolutions
    m_next = 1
    count = 0
    edge_raw = 0
    period_raw = 0
    have_edge = False
    n_scan = max(1, int(math.ceil(ts / scan - 1e-9)))
    step = ts / n_scan
    decay = math.exp(-step / lag_true)
    total = targets.shape[0]
    for k in range(total):
        t = k * ts
        clock_ms = int(round(t * 1000.0)) % (1 << 32)
        tgt = targets[k]
        mode = MODE_CLOSED if tgt > 0.0 else MODE_OFF
        u = hall_cycle(state, istate, hist, model, clock_ms, count, period_raw,
                       edge_raw, mode, tgt if tgt > 0.0 else 0.0, 0.0, gains[k, 0],
                       gains[k, 1], gains[k, 2], gains[k, 3], 1)
        n_out[k] = n
        u_out[k] = u
        if plant[9] > 0.0:  # the PLC's DA holds whole counts (DaScaling)
            u = round(u * plant[9]) / plant[9]
        lin = g_true * (u - u0 - dz)
        n_ss = lin if (u >= stop_true and lin > 0.0) else 0.0
        for sc in range(n_scan):
            t0 = t + sc * step
            n1 = n_ss + (n - n_ss) * decay
            turns = (n_ss * step + (n - n_ss) * lag_true * (1.0 - decay)) / 60.0
            if turns > 0.0:
                a1 = angle + turns
                while True:
                    target_angle = (m_next + plant[3 + (m_next % 4)]) / 4.0
                    if target_angle > a1:
                        break
                    t_edge = t0 + step * (target_angle - angle) / turns
                    raw = int(round(t_edge * 1e4)) % (1 << 32)
                    if have_edge:
                        period_raw = (raw - edge_raw) % (1 << 32)
                    edge_raw = raw
                    have_edge = True
                    count = (count + 1) % (1 << 32)
                    m_next += 1
                angle = a1
            n = n1


@njit(cache=True)
def sim_metrics(n: FloatArray, target: float, speed0: float, ts: float,
                out: FloatArray) -> None:
    """Fill out[6] (METRIC_NAMES) from the true speed samples n[0..K]."""
    k_max = n.shape[0] - 1
    step = target - speed0
    tol = 0.02 * abs(step)
    last_out = -1
    peak = -1e300
    sign = 1.0 if step > 0.0 else -1.0
    itae = 0.0
    itse = 0.0
    prev = 0.0
    prev2 = 0.0
    for k in range(k_max + 1):
        e = abs(target - n[k])
        if e > tol:
            last_out = k
        x = (n[k] - speed0) * sign
        peak = x if x > peak else peak
        g = k * ts * e
        g2 = g * e
        if k > 0:
            itae += ts * (g + prev) / 2.0
            itse += ts * (g2 + prev2) / 2.0
        prev = g
        prev2 = g2
    out[0] = (last_out + 1) * ts if last_out < k_max else np.nan
    out[1] = max(0.0, (peak * sign / step - 1.0) * 100.0) if step != 0.0 else 0.0
    k0 = int(k_max * 0.7)
    mean = 0.0
    lo = 1e300
    hi = -1e300
    for k in range(k0, k_max + 1):
        mean += n[k]
        lo = n[k] if n[k] < lo else lo
        hi = n[k] if n[k] > hi else hi
    mean /= (k_max + 1 - k0)
    out[2] = (mean - target) / target * 100.0
    out[3] = (hi - lo) / target * 100.0
    out[4] = itae
    out[5] = itse


@njit(cache=True, parallel=True)
def sim_population(model: FloatArray, plants: FloatArray, params: FloatArray,
                   targets: FloatArray, first: int, speed0: float, target: float, ts: float,
                   scan: float, metrics: FloatArray) -> None:
    """metrics[N, P, 6] for N parameter rows (kp, ki, kd, kappa) x P plants, each run
    over ``targets`` with the metrics of cycles ``first..`` (a step speed0 -> target)."""
    n_pop = params.shape[0]
    n_plants = plants.shape[0]
    total = targets.shape[0]
    for job in prange(n_pop * n_plants):
        i = job // n_plants
        p = job % n_plants
        n = np.empty(total)
        u = np.empty(total)
        g = np.empty((total, 4))
        for k in range(total):
            for c in range(4):
                g[k, c] = params[i, c]
        sim_run(model, plants[p], g, targets, ts, scan, n, u)
        sim_metrics(n[first:], target, speed0, ts, metrics[i, p])


def new_arrays() -> tuple[FloatArray, IntArray, FloatArray]:
    """Fresh (state, istate, hist) for one controller."""
    return (np.zeros(N_F), np.zeros(N_I, dtype=np.int64), np.zeros((HISTORY, N_H)))
