"""BP-neural-network PID of the liquid rig (L10-23), Python reference and numba kernels.

Network (4-5-3, 35 weights, no other parameters):

* inputs ``x = (r(k), y(k), e(k), 1)``: setpoint, measured flow, error ``r - y`` [m^3/h]
  and a bias of 1 (L10). **Input scaling: none** -- the paper feeds the raw values, and
  with flows <= 1 m^3/h they are already O(1), so tanh is not driven into saturation by
  the units;
* hidden layer, 5 neurons: ``net2_i = sum_j w2[i, j] x_j``, ``O2_i = tanh(net2_i)``
  (L11-13). The hidden layer has no bias of its own (L14's sum from i = 0 would imply
  one, but 4-5-3 with 4*5 + 5*3 = 35 weights does not): the input bias is the only one;
* output layer, 3 neurons: ``net3_l = sum_i w3[l, i] O2_i``,
  ``O3_l = g(net3_l)``, ``g(x) = e^x/(e^x + e^-x) = 1/(1 + e^{-2x})`` in (0, 1) (L14-16),
  computed as ``1/(1 + exp(-2x))``; ``g'(x) = 2 g (1 - g)``, ``f'(x) = 1 - tanh(x)^2``.
  (The numba kernel evaluates tanh as ``1 - 2/(1 + e^{2x})``, equal to rounding and
  faster; the Python reference uses ``np.tanh``.)

Weight vector layout (what the bat algorithm searches): ``w[:20]`` is ``w2`` (5 x 4,
row = hidden neuron, column = input r, y, e, bias), ``w[20:]`` is ``w3`` (3 x 5, row =
output Kp, Ki, Kd). Initial weights for plain BP-PID: uniform in [-1, 1] (L §3) from a
caller-given :class:`numpy.random.Generator` (:func:`random_weights`).

**Gain scale (a decision: the paper is silent).** The sigmoid outputs lie in (0, 1).
Taken as per-sample gains at Ts = 0.1 s they would allow an integral of up to 10 /s and
a derivative of at most 0.1 s -- the loop's behaviour would then depend on the sample
time. Here the outputs are the *per-second* gains of :class:`control.pid.PIDGains`
times a scale ``gain_scale`` (default ``(1, 1, 1)``: kp in (0, 1), ki_per_s in (0, 1) /s,
kd_s in (0, 1) s -- the paper's range read at its 1 s identification sampling), and the
incremental PID uses the per-sample ``Kp = s_p O1``, ``Ki = s_i Ts O2``,
``Kd = s_d O3 / Ts``. kp < 1 keeps the proportional action below the ultimate gain
(~1.67); the range covers the Cohen-Coon gains except its kp and kd.

Online learning (L17-23), once per sample after the control is computed: gradient
descent on ``E(k) = 1/2 e(k)^2`` with momentum,
``dw(k) = alpha dw(k-1) + eta delta O`` then ``w += dw``, ``eta = 0.28``,
``alpha = 0.04``, with

* ``delta3_l = e(k) sgn(dy/du) (d du / d O3_l) g'(net3_l)`` (L21) where
  ``d du/d O3 = (s_p (e_k - e_{k-1}), s_i Ts e_k, s_d (e_k - 2e_{k-1} + e_{k-2})/Ts)`` --
  the exact derivative of L7's increment with respect to the network outputs, gain
  scale included (so a given network learns the same per-second gains whatever Ts);
* ``delta2_i = f'(net2_i) sum_l delta3_l w3[l, i]`` (L23) with the weights *of the
  forward pass* (before this sample's update of w3: the true gradient);
* ``sgn(dy/du) = sign(K) = +1`` instead of an estimated plant Jacobian. On a plant with
  6 s dead time the output does not respond to ``du(k)`` for 60 samples, so the usual
  estimate ``sign((y_k - y_{k-1})/(u_k - u_{k-1}))`` from successive samples is noise;
  the sign of the process gain is known and constant;
* the gradient ignores the 0..pump_max clamp (as the paper does).

Consequence (the paper's algorithm, not a defect here): the Ki gradient
``e^2 s_i Ts g'`` is never negative, so Ki only grows; during the 6 s dead time it
climbs towards its maximum and plain BP-PID from random weights oscillates (ITAE
200-500 over 50-60 s, never settling). Good initial weights (the bat algorithm) keep
Ki's sigmoid saturated low, where g' ~ 0 stops the drift.

The PID is :class:`control.pid.IncrementalPID` (L7-8, derivative on the error, errors
before the first sample zero, output clamped to the pump range). Closed-loop timing
and the plant are those of :mod:`control.liquid_loop`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from control import _validate as v
from control._types import FloatArray
from control.liquid_loop import (
    DEFAULT_SAMPLE_TIME_S,
    DelayLine,
    DiscreteLine,
    LiquidLoopResult,
    check_target,
    discretise,
    horizon_steps,
    line_step,
)
from control.pid import IncrementalPID
from control.plants import LiquidLine
from control.text import Msg

__all__ = ["N_HIDDEN", "N_INPUTS", "N_OUTPUTS", "N_WEIGHTS", "BPNetwork", "BPPIDController",
           "BPSettings", "bp_pid_population", "random_weights", "simulate_bp_pid",
           "simulate_bp_pid_fast"]

N_INPUTS, N_HIDDEN, N_OUTPUTS = 4, 5, 3
N_WEIGHTS = N_INPUTS * N_HIDDEN + N_HIDDEN * N_OUTPUTS  # 35
_SPLIT = N_INPUTS * N_HIDDEN


@dataclass(frozen=True)
class BPSettings:
    """Learning rate ``eta`` (0.28), momentum ``alpha`` (0.04), per-second gain scale."""

    learning_rate: float = 0.28
    momentum: float = 0.04
    gain_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        v.non_negative("learning_rate", self.learning_rate)
        v.in_range("momentum", self.momentum, 0.0, 0.999)
        if len(self.gain_scale) != 3:
            raise ValueError(Msg("gain_scale must have 3 values, got {count}",
                                 count=len(self.gain_scale)))
        for name, s in zip(("kp", "ki", "kd"), self.gain_scale, strict=True):
            v.positive(f"gain_scale[{name}]", s)

    def per_sample_scale(self, sample_time_s: float) -> tuple[float, float, float]:
        """``(s_p, s_i Ts, s_d / Ts)``: network output -> per-sample PID gain."""
        ts = v.positive("sample_time_s", sample_time_s)
        sp, si, sd = self.gain_scale
        return float(sp), float(si) * ts, float(sd) / ts


def random_weights(rng: np.random.Generator, count: int | None = None) -> np.ndarray:
    """Initial weights uniform in [-1, 1]: shape (35,), or (count, 35) for a population."""
    if not isinstance(rng, np.random.Generator):
        raise ValueError(Msg("rng must be a numpy.random.Generator (seeded by the caller)"))
    shape = (N_WEIGHTS,) if count is None else (v.count("count", count, 1), N_WEIGHTS)
    return rng.uniform(-1.0, 1.0, size=shape)


def _check_weights(weights: npt.ArrayLike, ndim: int) -> np.ndarray:
    w = v.array("weights", weights, ndim=ndim)
    if w.shape[-1] != N_WEIGHTS:
        raise ValueError(Msg("weights must have {expected} values per network, got {count}",
                             expected=N_WEIGHTS, count=w.shape[-1]))
    return w


class BPNetwork:
    """The 4-5-3 network with momentum learning (Python reference; module docstring)."""

    def __init__(self, weights: np.ndarray, settings: BPSettings | None = None) -> None:
        w = _check_weights(weights, 1)
        self.settings = settings or BPSettings()
        self.w2 = w[:_SPLIT].reshape(N_HIDDEN, N_INPUTS).copy()
        self.w3 = w[_SPLIT:].reshape(N_OUTPUTS, N_HIDDEN).copy()
        self.dw2 = np.zeros_like(self.w2)
        self.dw3 = np.zeros_like(self.w3)
        self.x = np.zeros(N_INPUTS)
        self.o2 = np.zeros(N_HIDDEN)
        self.o3 = np.zeros(N_OUTPUTS)

    @property
    def weights(self) -> np.ndarray:
        """Current weights in the flat layout (copy)."""
        return np.concatenate([self.w2.ravel(), self.w3.ravel()])

    def forward(self, setpoint: float, measurement: float, error: float) -> np.ndarray:
        """Outputs ``O3`` in (0, 1) for inputs ``(r, y, e, 1)``; keeps the pass for learn."""
        self.x = np.array([setpoint, measurement, error, 1.0])
        self.o2 = np.tanh(self.w2 @ self.x)
        net3 = self.w3 @ self.o2
        self.o3 = 1.0 / (1.0 + np.exp(-2.0 * net3))
        return self.o3.copy()

    def learn(self, error: float, du_do: np.ndarray, plant_sign: float = 1.0) -> None:
        """One gradient step (L18-23) for the last forward pass.

        ``error`` e(k), ``du_do`` the three ``d du / d O3_l``, ``plant_sign`` sgn(dy/du).
        """
        s = self.settings
        delta3 = error * plant_sign * np.asarray(du_do, dtype=float) * 2.0 * self.o3 * (
            1.0 - self.o3)
        delta2 = (1.0 - self.o2 ** 2) * (self.w3.T @ delta3)
        self.dw3 = s.momentum * self.dw3 + s.learning_rate * np.outer(delta3, self.o2)
        self.dw2 = s.momentum * self.dw2 + s.learning_rate * np.outer(delta2, self.x)
        self.w3 = self.w3 + self.dw3
        self.w2 = self.w2 + self.dw2


class BPPIDController:
    """BP network + incremental PID; ``update(r, y)`` returns the clamped pump command."""

    def __init__(self, weights: np.ndarray, *, sample_time_s: float = DEFAULT_SAMPLE_TIME_S,
                 settings: BPSettings | None = None,
                 output_limits: tuple[float, float] = (0.0, 1.0)) -> None:
        self.net = BPNetwork(weights, settings)
        self.sample_time_s = v.positive("sample_time_s", sample_time_s)
        self.scale = self.net.settings.per_sample_scale(sample_time_s)
        self.pid = IncrementalPID(0.0, 0.0, 0.0, output_limits=output_limits)
        self.gains_per_sample = (0.0, 0.0, 0.0)

    @property
    def gains_per_s(self) -> tuple[float, float, float]:
        kp, ki, kd = self.gains_per_sample
        return kp, ki / self.sample_time_s, kd * self.sample_time_s

    def update(self, setpoint: float, measurement: float) -> float:
        e = setpoint - measurement
        o3 = self.net.forward(setpoint, measurement, e)
        sp, si, sd = self.scale
        kp, ki, kd = sp * o3[0], si * o3[1], sd * o3[2]
        e1, e2 = self.pid.e1, self.pid.e2
        du_do = np.array([sp * (e - e1), si * e, sd * (e - 2.0 * e1 + e2)])
        self.pid.set_gains(kp, ki, kd)
        u = self.pid.update(setpoint, measurement)
        self.gains_per_sample = (kp, ki, kd)
        self.net.learn(e, du_do)
        return u


def simulate_bp_pid(weights: np.ndarray, target_m3_h: float, *,
                    plant: LiquidLine | None = None,
                    sample_time_s: float = DEFAULT_SAMPLE_TIME_S, horizon_s: float = 50.0,
                    settings: BPSettings | None = None) -> LiquidLoopResult:
    """Python reference closed loop of BP-PID from initial ``weights`` (35,), from rest."""
    plant = plant or LiquidLine()
    r = check_target(target_m3_h, plant)
    n = horizon_steps(horizon_s, sample_time_s)
    ctl = BPPIDController(weights, sample_time_s=sample_time_s, settings=settings,
                          output_limits=(0.0, plant.pump_max_m3_h))
    line = DelayLine(plant, sample_time_s)
    y, u, g = np.empty(n + 1), np.empty(n + 1), np.empty((n + 1, 3))
    flow = 0.0
    for k in range(n + 1):
        y[k] = flow
        u[k] = ctl.update(r, flow)
        g[k] = ctl.gains_per_s
        if k < n:
            flow = line.step(u[k])
    return LiquidLoopResult(np.arange(n + 1) * sample_time_s, y, u, r, float(sample_time_s), g)


# --------------------------------------------------------------------------- numba kernels
@njit(cache=True)
def _bp_run(w0: FloatArray, r: float, n_steps: int, sp: float, si: float, sd: float,
            eta: float, alpha: float, gain: float, d: int, has_frac: bool, decay_first: float,
            decay_rest: float, u_max: float, stop_sum: float, w2: FloatArray, w3: FloatArray,
            dw2: FloatArray, dw3: FloatArray, buf: FloatArray, o2: FloatArray, o3: FloatArray,
            delta3: FloatArray, record: bool, y_out: FloatArray, u_out: FloatArray,
            g_out: FloatArray) -> float:
    """One BP-PID closed loop; returns ``sum_k |e_k| k`` (stops once it exceeds stop_sum).

    Same arithmetic as :class:`BPPIDController` + :class:`DelayLine`; work arrays are
    passed in so a population run allocates once.
    """
    w2[:, :] = w0[:20].reshape(5, 4)
    w3[:, :] = w0[20:].reshape(3, 5)
    dw2[:, :] = 0.0
    dw3[:, :] = 0.0
    length = d + 2
    buf[:length] = 0.0
    head = 0
    y = 0.0
    u = 0.0
    e1 = 0.0
    e2 = 0.0
    acc = 0.0
    for k in range(n_steps + 1):
        e = r - y
        acc += abs(e) * k
        if acc > stop_sum:
            return acc
        for i in range(5):
            # tanh(x) = 1 - 2/(1 + e^{2x}): same value to rounding, ~20 % faster than libm
            net2 = w2[i, 0] * r + w2[i, 1] * y + w2[i, 2] * e + w2[i, 3]
            o2[i] = 1.0 - 2.0 / (1.0 + math.exp(2.0 * net2))
        for m in range(3):
            net3 = 0.0
            for i in range(5):
                net3 += w3[m, i] * o2[i]
            o3[m] = 1.0 / (1.0 + math.exp(-2.0 * net3))
        kp = sp * o3[0]
        ki = si * o3[1]
        kd = sd * o3[2]
        de = e - e1
        dde = e - 2.0 * e1 + e2
        du = kp * de + ki * e + kd * dde
        u = min(max(u + du, 0.0), u_max)
        if record:
            y_out[k] = y
            u_out[k] = u
            g_out[k, 0] = kp
            g_out[k, 1] = ki
            g_out[k, 2] = kd
        # learning (plant sign +1), forward-pass weights for delta2
        delta3[0] = e * (sp * de) * 2.0 * o3[0] * (1.0 - o3[0])
        delta3[1] = e * (si * e) * 2.0 * o3[1] * (1.0 - o3[1])
        delta3[2] = e * (sd * dde) * 2.0 * o3[2] * (1.0 - o3[2])
        for i in range(5):
            back = w3[0, i] * delta3[0] + w3[1, i] * delta3[1] + w3[2, i] * delta3[2]
            delta2 = (1.0 - o2[i] * o2[i]) * back
            dw2[i, 0] = alpha * dw2[i, 0] + eta * (delta2 * r)
            dw2[i, 1] = alpha * dw2[i, 1] + eta * (delta2 * y)
            dw2[i, 2] = alpha * dw2[i, 2] + eta * (delta2 * e)
            dw2[i, 3] = alpha * dw2[i, 3] + eta * (delta2 * 1.0)
            for j in range(4):
                w2[i, j] += dw2[i, j]
        for m in range(3):
            for i in range(5):
                dw3[m, i] = alpha * dw3[m, i] + eta * (delta3[m] * o2[i])
                w3[m, i] += dw3[m, i]
        e2 = e1
        e1 = e
        if k < n_steps:
            y, head = line_step(buf, length, head, u, y, gain, has_frac, decay_first,
                                decay_rest)
    return acc


@njit(cache=True)
def _bp_population(weights: FloatArray, targets: FloatArray, target_weights: FloatArray,
                   n_steps: int, ts: float, sp: float, si: float, sd: float, eta: float,
                   alpha: float, gain: float, d: int, has_frac: bool, decay_first: float,
                   decay_rest: float, u_max: float, thresholds: FloatArray,
                   out: FloatArray) -> FloatArray:
    """Fitness of each row of ``weights``: ``sum_t c_t ITAE_t`` over the targets.

    A row stops early, with fitness ``inf``, once its partial sum is certainly above
    ``thresholds[row]`` (by a relative 1e-9 margin, far beyond rounding; the ITAE only
    grows); every other row gets its exact fitness.
    """
    w2 = np.empty((5, 4))
    w3 = np.empty((3, 5))
    dw2 = np.empty((5, 4))
    dw3 = np.empty((3, 5))
    buf = np.empty(d + 2)
    o2 = np.empty(5)
    o3 = np.empty(3)
    delta3 = np.empty(3)
    dummy1 = np.empty(1)
    dummy2 = np.empty((1, 3))
    t2 = ts * ts
    for p in range(weights.shape[0]):
        total = 0.0
        for q in range(targets.shape[0]):
            c = target_weights[q] * t2
            limit = (thresholds[p] - total) / c * (1.0 + 1e-9)
            acc = _bp_run(weights[p], targets[q], n_steps, sp, si, sd, eta, alpha, gain, d,
                          has_frac, decay_first, decay_rest, u_max, limit, w2, w3, dw2,
                          dw3, buf, o2, o3, delta3, False, dummy1, dummy1, dummy2)
            if acc > limit:
                total = np.inf
                break
            total += c * acc
        out[p] = total
    return out


@njit(cache=True)
def _bp_trajectory(w0: FloatArray, r: float, n_steps: int, sp: float, si: float, sd: float,
                   eta: float, alpha: float, gain: float, d: int, has_frac: bool,
                   decay_first: float, decay_rest: float, u_max: float, y_out: FloatArray,
                   u_out: FloatArray, g_out: FloatArray) -> float:
    w2 = np.empty((5, 4))
    w3 = np.empty((3, 5))
    dw2 = np.empty((5, 4))
    dw3 = np.empty((3, 5))
    return _bp_run(w0, r, n_steps, sp, si, sd, eta, alpha, gain, d, has_frac, decay_first,
                   decay_rest, u_max, np.inf, w2, w3, dw2, dw3, np.empty(d + 2), np.empty(5),
                   np.empty(3), np.empty(3), True, y_out, u_out, g_out)


def _kernel_setup(plant: LiquidLine | None, sample_time_s: float, horizon_s: float,
                  settings: BPSettings | None) -> tuple[LiquidLine, BPSettings, int, DiscreteLine]:
    plant = plant or LiquidLine()
    settings = settings or BPSettings()
    n = horizon_steps(horizon_s, sample_time_s)
    line = discretise(plant, sample_time_s)
    return plant, settings, n, line


def bp_pid_population(weights: np.ndarray, targets_m3_h: npt.ArrayLike, *,
                      plant: LiquidLine | None = None,
                      sample_time_s: float = DEFAULT_SAMPLE_TIME_S, horizon_s: float = 50.0,
                      settings: BPSettings | None = None,
                      target_weights: npt.ArrayLike | None = None,
                      thresholds: np.ndarray | None = None) -> np.ndarray:
    """ITAE fitness (L31) of a population of BP-PID loops in one numba call.

    ``weights`` (P, 35) initial weights; ``targets_m3_h`` one or more setpoints; the
    fitness of a row is ``sum_t c_t liquid_itae(e_t, Ts)`` with ``target_weights`` c_t
    (default 1 each). ``thresholds`` (P,) lets a row stop as soon as its partial sum
    is certainly above its threshold: such rows return ``inf``, every other row its
    exact fitness.
    """
    plant, settings, n, line = _kernel_setup(plant, sample_time_s, horizon_s, settings)
    w = np.ascontiguousarray(_check_weights(weights, 2))
    r = np.atleast_1d(np.asarray(targets_m3_h, dtype=float))
    for x in r:
        check_target(x, plant)
    c = np.ones(r.size) if target_weights is None else v.array("target_weights", target_weights)
    if c.shape != r.shape or np.any(c <= 0):
        raise ValueError(Msg("target_weights must be {size} positive values", size=r.size))
    thr = np.full(w.shape[0], np.inf) if thresholds is None else np.asarray(thresholds, float)
    if thr.shape != (w.shape[0],):
        raise ValueError(Msg("thresholds must have shape ({rows},), got {shape}",
                             rows=w.shape[0], shape=thr.shape))
    sp, si, sd = settings.per_sample_scale(line.sample_time_s)
    out = np.empty(w.shape[0])
    _bp_population(w, r, c, n, line.sample_time_s, sp, si, sd, settings.learning_rate,
                   settings.momentum, *line.kernel_args(), thr, out)
    return out


def simulate_bp_pid_fast(weights: np.ndarray, target_m3_h: float, *,
                         plant: LiquidLine | None = None,
                         sample_time_s: float = DEFAULT_SAMPLE_TIME_S, horizon_s: float = 50.0,
                         settings: BPSettings | None = None) -> LiquidLoopResult:
    """:func:`simulate_bp_pid` through the numba kernel (same samples and gains)."""
    plant, settings, n, line = _kernel_setup(plant, sample_time_s, horizon_s, settings)
    w = _check_weights(weights, 1)
    r = check_target(target_m3_h, plant)
    ts = line.sample_time_s
    sp, si, sd = settings.per_sample_scale(ts)
    y, u, g = np.empty(n + 1), np.empty(n + 1), np.empty((n + 1, 3))
    _bp_trajectory(np.ascontiguousarray(w), r, n, sp, si, sd, settings.learning_rate,
                   settings.momentum, *line.kernel_args(), y, u, g)
    g[:, 1] /= ts
    g[:, 2] *= ts
    return LiquidLoopResult(np.arange(n + 1) * ts, y, u, r, float(ts), g)
