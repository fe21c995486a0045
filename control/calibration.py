"""Calibration of the metering motor: voltage -> speed (G3) and speed -> discharge (G4).

* (G3) ``n = slope * Vc + intercept`` [r/min], ``Vc`` the drive's control voltage [V].
  Below the stop voltage (1.5 V) the motor does not turn: the static map is
  ``max(0, slope * Vc + intercept)`` for ``Vc >= stop`` and 0 below.
* (G4) ``q = c0 + c_n * n + c_L * L`` [g/min **per motor**], ``n`` [r/min], ``L`` gate
  (opening) width [mm].

The controller's target chain inverts both: per-motor flow -> shaft speed -> voltage.
A target that needs more than the speed reached at ``max_voltage_v`` or less than the
speed reached at ``stop_voltage_v`` raises :class:`OutOfRange`; it is never clipped.
With the paper's fit the speed at 1.5 V is 3.25 r/min, so the paper's measured
3 r/min (1.48 V) is out of range; 200 kg/h over 2 motors at L = 10 mm needs 64.7 r/min,
above the 58.23 r/min reachable at 5 V.

Fits use ordinary least squares (``numpy.linalg.lstsq``) with an intercept column.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from control import _validate as v
from control.text import Msg

__all__ = [
    "LinearFit", "SpeedFit", "DischargeFit", "Calibration", "OutOfRange", "Reachable",
    "fit_linear", "fit_speed_voltage", "fit_discharge", "PAPER_SPEED_FIT",
    "PAPER_DISCHARGE_FIT", "PAPER_CALIBRATION", "G_TABLE1_VOLTAGE_V", "G_TABLE1_SPEED_RPM",
    "DEFAULT_OUTLIER_THRESHOLD",
]  # fmt: skip

#: |internally studentised residual| above which a point is flagged as an outlier.
DEFAULT_OUTLIER_THRESHOLD = 2.5

#: Residual norm below this fraction of |y| counts as an exact fit (s = 0).
_EXACT_FIT_RTOL = 1e-12

#: Relative tolerance of the reachability check (absorbs float round-off only).
_RANGE_RTOL = 1e-9


def _frozen(values: Sequence[float]) -> np.ndarray:
    a = np.array(values, dtype=float)
    a.flags.writeable = False
    return a


#: G Table 1: control voltage [V] and measured motor speed [r/min].
G_TABLE1_VOLTAGE_V = _frozen([5.0, 4.5, 4.0, 3.5, 3.0, 2.5, 2.0, 1.5])
G_TABLE1_SPEED_RPM = _frozen([58.0, 50.0, 43.0, 35.0, 27.0, 19.0, 11.0, 3.0])


# --- generic least squares -----------------------------------------------------------


@dataclass(frozen=True)
class LinearFit:
    """Result of an ordinary least-squares fit ``y = coef[0] + sum(coef[j] * x_j)``.

    ``coef`` and ``std_errors`` are in the units of y per unit of each regressor
    (intercept first).  ``standardised_residuals`` are *internally studentised*
    residuals ``e_i / (s * sqrt(1 - h_ii))`` with ``s^2 = SSE / (n - p)`` and ``h_ii``
    the leverage; ``outliers`` are the indices whose absolute value exceeds the
    threshold.  An exact fit (residual norm below 1e-12 |y|, i.e. round-off) has
    ``s = 0``: zero standard errors and studentised residuals, ``r2`` = 1.
    """

    coef: tuple[float, ...]
    names: tuple[str, ...]
    r2: float
    adj_r2: float
    residuals: tuple[float, ...]
    std_errors: tuple[float, ...]
    standardised_residuals: tuple[float, ...]
    outliers: tuple[int, ...]
    n_points: int
    outlier_threshold: float = DEFAULT_OUTLIER_THRESHOLD


def fit_linear(
    regressors: Sequence[Sequence[float]] | np.ndarray,
    y: Sequence[float] | np.ndarray,
    names: Sequence[str],
    *,
    outlier_threshold: float = DEFAULT_OUTLIER_THRESHOLD,
) -> LinearFit:
    """Least-squares fit of ``y`` on the columns of ``regressors`` plus an intercept.

    ``regressors`` is (n_points, p) without the intercept column; ``names`` names those
    p columns.  Needs ``n_points > p + 1`` (at least one residual degree of freedom)
    and a full-rank design, otherwise ``ValueError``.
    """
    x = v.array("regressors", regressors, ndim=2)
    yy = v.array("y", y)
    thr = v.positive("outlier_threshold", outlier_threshold)
    n, p = x.shape
    if len(names) != p:
        raise ValueError(Msg("names needs {expected} name(s), got {count}",
                             expected=p, count=len(names)))
    if yy.shape[0] != n:
        raise ValueError(Msg("y has {count} value(s) but regressors has {rows} row(s)",
                             count=yy.shape[0], rows=n))
    k = p + 1
    if n <= k:
        raise ValueError(Msg("too few points: {k} coefficients need at least {needed}, got {n}",
                             k=k, needed=k + 1, n=n))
    design = np.column_stack([np.ones(n), x])
    coef, _, rank, _ = np.linalg.lstsq(design, yy, rcond=None)
    if rank < k:
        raise ValueError(
            Msg("degenerate design: rank {rank} < {k} coefficients ({names} constant or "
                "collinear)",
                rank=rank, k=k, names=', '.join(names))
        )
    resid = yy - design @ coef
    dof = n - k
    sse = float(resid @ resid)
    if sse <= (_EXACT_FIT_RTOL * float(np.linalg.norm(yy))) ** 2:
        sse = 0.0  # exact fit: residuals are round-off, not information
    sst = float(((yy - yy.mean()) ** 2).sum())
    r2 = 1.0 - sse / sst if sst > 0.0 else 1.0
    adj_r2 = 1.0 - (1.0 - r2) * (n - 1) / dof
    s2 = sse / dof
    q_mat, r_mat = np.linalg.qr(design)
    r_inv = np.linalg.inv(r_mat)  # (X^T X)^-1 = R^-1 R^-T
    std_err = np.sqrt(s2 * np.sum(r_inv**2, axis=1))
    leverage = np.sum(q_mat**2, axis=1)
    denom = np.sqrt(s2 * np.clip(1.0 - leverage, 0.0, None))
    student = resid / np.where(denom > 0.0, denom, np.inf)  # 0 where leverage is 1 or s is 0
    outliers = tuple(int(i) for i in np.flatnonzero(np.abs(student) > thr))
    return LinearFit(
        coef=tuple(float(c) for c in coef),
        names=("intercept", *names),
        r2=float(r2),
        adj_r2=float(adj_r2),
        residuals=tuple(float(e) for e in resid),
        std_errors=tuple(float(s) for s in std_err),
        standardised_residuals=tuple(float(s) for s in student),
        outliers=outliers,
        n_points=n,
        outlier_threshold=thr,
    )


# --- G3: voltage -> speed ------------------------------------------------------------


@dataclass(frozen=True)
class SpeedFit:
    """G3 ``n = slope_rpm_per_v * Vc + intercept_rpm`` [r/min]; ``fit`` None for presets."""

    slope_rpm_per_v: float
    intercept_rpm: float
    r2: float
    fit: LinearFit | None = None

    def __post_init__(self) -> None:
        v.finite("slope_rpm_per_v", self.slope_rpm_per_v)
        v.finite("intercept_rpm", self.intercept_rpm)
        v.in_range("r2", self.r2, -np.inf, 1.0)


def fit_speed_voltage(
    voltage_v: Sequence[float] | np.ndarray,
    speed_rpm: Sequence[float] | np.ndarray,
    *,
    outlier_threshold: float = DEFAULT_OUTLIER_THRESHOLD,
) -> SpeedFit:
    """Fit G3 to measured (voltage [V], speed [r/min]) pairs; needs >= 3 points.

    Include only points at or above the stop voltage (the dead zone is not linear).
    """
    vc = v.array("voltage_v", voltage_v)
    n = v.array("speed_rpm", speed_rpm)
    if vc.shape != n.shape:
        raise ValueError(Msg("voltage_v has {voltages} value(s) but speed_rpm has {speeds}",
                             voltages=vc.size, speeds=n.size))
    if vc.size < 3:
        raise ValueError(Msg("voltage_v: too few points for the speed fit, need >= 3, got "
                             "{size}",
                             size=vc.size))
    if np.ptp(vc) == 0.0:
        raise ValueError(Msg("voltage_v: all voltages are equal ({voltage_v:g} V), no slope to fit",
                             voltage_v=vc[0]))
    if np.any(vc < 0.0):
        raise ValueError(Msg("voltage_v must be >= 0 V"))
    lf = fit_linear(vc[:, None], n, ("voltage_v",), outlier_threshold=outlier_threshold)
    return SpeedFit(slope_rpm_per_v=lf.coef[1], intercept_rpm=lf.coef[0], r2=lf.r2, fit=lf)


# --- G4: speed, gate -> discharge ----------------------------------------------------


@dataclass(frozen=True)
class DischargeFit:
    """G4 ``q = c0_g_min + cn_g_min_per_rpm * n + cl_g_min_per_mm * L`` [g/min per motor]."""

    c0_g_min: float
    cn_g_min_per_rpm: float
    cl_g_min_per_mm: float
    r2: float
    fit: LinearFit | None = None

    def __post_init__(self) -> None:
        v.finite("c0_g_min", self.c0_g_min)
        v.finite("cn_g_min_per_rpm", self.cn_g_min_per_rpm)
        v.finite("cl_g_min_per_mm", self.cl_g_min_per_mm)
        v.in_range("r2", self.r2, -np.inf, 1.0)


def fit_discharge(
    speed_rpm: Sequence[float] | np.ndarray,
    gate_mm: Sequence[float] | np.ndarray,
    flow_g_min: Sequence[float] | np.ndarray,
    *,
    outlier_threshold: float = DEFAULT_OUTLIER_THRESHOLD,
) -> DischargeFit:
    """Fit G4 to per-motor catches: speed [r/min], gate [mm], discharge [g/min].

    Needs >= 4 points, >= 2 distinct gate widths, >= 2 distinct speeds and a design of
    full rank (speed and gate not collinear).
    """
    n = v.array("speed_rpm", speed_rpm)
    gate = v.array("gate_mm", gate_mm)
    q = v.array("flow_g_min", flow_g_min)
    if not n.shape == gate.shape == q.shape:
        raise ValueError(
            Msg("speed_rpm, gate_mm, flow_g_min must have equal lengths, got {speeds}, {gates}, "
                "{flows}",
                speeds=n.size, gates=gate.size, flows=q.size)
        )
    if n.size < 4:
        raise ValueError(
            Msg("speed_rpm: too few points for the discharge fit, need >= 4, got {size}",
                size=n.size)
        )
    if np.unique(gate).size < 2:
        raise ValueError(Msg("gate_mm: needs at least 2 distinct gate widths (all equal)"))
    if np.unique(n).size < 2:
        raise ValueError(Msg("speed_rpm: needs at least 2 distinct speeds (all equal)"))
    if np.any(n < 0.0) or np.any(gate < 0.0):
        raise ValueError(Msg("speed_rpm and gate_mm must be >= 0"))
    x = np.column_stack([n, gate])
    if np.linalg.matrix_rank(np.column_stack([np.ones(n.size), x])) < 3:
        raise ValueError(Msg("speed_rpm, gate_mm: degenerate design (speed and gate collinear)"))
    lf = fit_linear(x, q, ("speed_rpm", "gate_mm"), outlier_threshold=outlier_threshold)
    c0, cn, cl = lf.coef
    return DischargeFit(c0_g_min=c0, cn_g_min_per_rpm=cn, cl_g_min_per_mm=cl, r2=lf.r2, fit=lf)


#: The paper's fits (G3, G4).
PAPER_SPEED_FIT = SpeedFit(slope_rpm_per_v=15.71, intercept_rpm=-20.32, r2=0.9998)
PAPER_DISCHARGE_FIT = DischargeFit(
    c0_g_min=-28.9090, cn_g_min_per_rpm=26.0226, cl_g_min_per_mm=1.1075, r2=0.9978
)


class OutOfRange(ValueError):
    """A target outside the speed range the drive can hold (never clipped silently).

    ``limit_name`` is ``'max'`` (needs more than ``max_voltage_v`` gives) or ``'min'``
    (needs less than the speed at ``stop_voltage_v``); speeds in r/min, voltages in V.
    """

    def __init__(
        self,
        message: Msg,
        needed_rpm: float,
        limit_rpm: float,
        limit_name: str,
        needed_voltage_v: float,
        limit_voltage_v: float,
    ) -> None:
        super().__init__(message)
        self.needed_rpm, self.limit_rpm, self.limit_name = needed_rpm, limit_rpm, limit_name
        self.needed_voltage_v, self.limit_voltage_v = needed_voltage_v, limit_voltage_v


@dataclass(frozen=True)
class Reachable:
    """A reachable target: shaft speed [r/min] and the control voltage [V] for it."""

    speed_rpm: float
    voltage_v: float


@dataclass(frozen=True)
class Calibration:
    """Speed fit (G3) + discharge fit (G4) + the drive's voltage limits [V].

    Requires a positive slope, a positive speed at the stop voltage, stop < max
    voltage and a positive ``cn`` (flow rising with speed), so both maps invert.
    """

    speed: SpeedFit = PAPER_SPEED_FIT
    discharge: DischargeFit = PAPER_DISCHARGE_FIT
    stop_voltage_v: float = 1.5
    max_voltage_v: float = 5.0
    version: str | None = None

    def __post_init__(self) -> None:
        stop = v.non_negative("stop_voltage_v", self.stop_voltage_v)
        vmax = v.positive("max_voltage_v", self.max_voltage_v)
        slope, cn = self.speed.slope_rpm_per_v, self.discharge.cn_g_min_per_rpm
        problems = [
            (stop >= vmax, Msg("stop_voltage_v ({stop:g} V) must be below max_voltage_v "
                               "({vmax:g} V)", stop=stop, vmax=vmax)),
            (slope <= 0.0, Msg("speed.slope_rpm_per_v must be > 0, got {slope:g}",
                               slope=slope)),
            (cn <= 0.0, Msg("discharge.cn_g_min_per_rpm must be > 0, got {cn:g}", cn=cn)),
            (
                self.min_speed_rpm <= 0.0,
                Msg("speed fit gives {speed_rpm:.3g} r/min at the stop voltage "
                    "stop_voltage_v = {stop:g} V; must be > 0",
                    speed_rpm=self.min_speed_rpm, stop=stop),
            ),
        ]
        for bad, message in problems:
            if bad:
                raise ValueError(message)

    def _linear_speed(self, voltage_v: float) -> float:
        return self.speed.slope_rpm_per_v * voltage_v + self.speed.intercept_rpm

    @property
    def min_speed_rpm(self) -> float:
        """Speed [r/min] at the stop voltage: the lowest speed the drive can hold."""
        return self._linear_speed(self.stop_voltage_v)

    @property
    def max_speed_rpm(self) -> float:
        """Speed [r/min] at the maximum voltage."""
        return self._linear_speed(self.max_voltage_v)

    def speed_for_voltage_rpm(self, voltage_v: float) -> float:
        """Steady motor speed [r/min] at ``voltage_v`` in [0, max]; 0 below the stop voltage."""
        vc = v.in_range("voltage_v", voltage_v, 0.0, self.max_voltage_v, "V")
        if vc < self.stop_voltage_v:
            return 0.0
        return max(0.0, self._linear_speed(vc))

    def voltage_for_speed_v(self, speed_rpm: float) -> float:
        """Inverse of G3: voltage [V] for ``speed_rpm`` [r/min], *without* range check."""
        n = v.non_negative("speed_rpm", speed_rpm)
        return (n - self.speed.intercept_rpm) / self.speed.slope_rpm_per_v

    def flow_for_speed_g_min(self, speed_rpm: float, gate_mm: float) -> float:
        """Per-motor discharge [g/min] at ``speed_rpm`` [r/min] and gate ``gate_mm`` [mm].

        Clamped at 0: the regression extrapolates to negative flow near standstill.
        """
        n = v.non_negative("speed_rpm", speed_rpm)
        gate = v.positive("gate_mm", gate_mm)
        d = self.discharge
        return max(0.0, d.c0_g_min + d.cn_g_min_per_rpm * n + d.cl_g_min_per_mm * gate)

    def speed_for_flow_rpm(self, flow_g_min: float, gate_mm: float) -> float:
        """Inverse of G4: shaft speed [r/min] for a per-motor flow [g/min], no range check."""
        q = v.non_negative("flow_g_min", flow_g_min)
        gate = v.positive("gate_mm", gate_mm)
        d = self.discharge
        return max(0.0, (q - d.c0_g_min - d.cl_g_min_per_mm * gate) / d.cn_g_min_per_rpm)

    def check_reachable_speed(self, speed_rpm: float, *, what: str = "") -> Reachable:
        """Speed [r/min] and voltage [V] for a target speed, or raise :class:`OutOfRange`."""
        n = v.non_negative("speed_rpm", speed_rpm)
        vc = self.voltage_for_speed_v(n)
        what = what or Msg("target {speed_rpm:.3g} r/min", speed_rpm=n)
        lo, hi = self.min_speed_rpm, self.max_speed_rpm
        if n > hi * (1.0 + _RANGE_RTOL):
            msg = Msg("{what} needs {speed_rpm:.1f} r/min ({voltage_v:.2f} V) > "
                      "{limit_rpm:.1f} r/min reachable at {limit_v:g} V (short by "
                      "{short_rpm:.1f} r/min)", what=what, speed_rpm=n, voltage_v=vc,
                      limit_rpm=hi, limit_v=self.max_voltage_v, short_rpm=n - hi)
            raise OutOfRange(msg, n, hi, "max", vc, self.max_voltage_v)
        if n < lo * (1.0 - _RANGE_RTOL):
            msg = Msg("{what} needs {speed_rpm:.2f} r/min ({voltage_v:.2f} V) < "
                      "{limit_rpm:.2f} r/min at the {limit_v:g} V stop voltage (below by "
                      "{below_rpm:.2f} r/min)", what=what, speed_rpm=n, voltage_v=vc,
                      limit_rpm=lo, limit_v=self.stop_voltage_v, below_rpm=lo - n)
            raise OutOfRange(msg, n, lo, "min", vc, self.stop_voltage_v)
        vc = min(max(vc, self.stop_voltage_v), self.max_voltage_v)  # round-off only
        return Reachable(speed_rpm=n, voltage_v=vc)

    def check_reachable_flow(
        self, flow_g_min_per_motor: float, gate_mm: float, *, motors: int | None = None
    ) -> Reachable:
        """Speed and voltage for a per-motor flow [g/min] at gate [mm], or :class:`OutOfRange`.

        ``motors`` only enriches the error message with the total in kg/h.
        """
        q = v.non_negative("flow_g_min_per_motor", flow_g_min_per_motor)
        gate = v.positive("gate_mm", gate_mm)
        if motors is None:
            what = Msg("target {flow_g_min:.1f} g/min per motor ({rate_kg_h:.4g} kg/h per "
                       "motor) at gate {gate_mm:g} mm", flow_g_min=q, rate_kg_h=q * 0.06,
                       gate_mm=gate)
        else:
            n_m = v.count("motors", motors, minimum=1)
            what = Msg("target {flow_g_min:.1f} g/min per motor ({rate_kg_h:.4g} kg/h total "
                       "over {motors} motor(s)) at gate {gate_mm:g} mm", flow_g_min=q,
                       rate_kg_h=q * 0.06 * n_m, motors=n_m, gate_mm=gate)
        return self.check_reachable_speed(self.speed_for_flow_rpm(q, gate), what=what)

    def target_voltage_v(self, flow_g_min_per_motor: float, gate_mm: float) -> float:
        """Control voltage [V] for a per-motor flow [g/min] at gate [mm] (inverse G4, G3).

        Raises :class:`OutOfRange` when the needed speed is outside
        [``min_speed_rpm``, ``max_speed_rpm``] -- a zero flow included: stopping the
        motor (0 V) is the caller's decision, not a target of this chain.
        """
        return self.check_reachable_flow(flow_g_min_per_motor, gate_mm).voltage_v


#: The paper's calibration: G3 + G4, stop 1.5 V, max 5 V.
PAPER_CALIBRATION = Calibration(version="paper")
