"""Cohen-Coon (L9): golden values from the formula; the paper's printed gains are unstable."""

import math

import numpy as np
import pytest

from control.cohen_coon import PAPER_COHEN_COON, cohen_coon, cohen_coon_for, ultimate_gain
from control.liquid_loop import simulate_pid
from control.metrics import settling_time_s
from control.plants import LiquidLine

WIDE = (-1e9, 1e9)  # clamp removed: linear stability analysis


def test_golden_values_for_the_liquid_line():
    cc = cohen_coon(1.0, 6.0, 3.63)
    assert cc.kp == pytest.approx(1.057, abs=5e-4)
    assert cc.ti_s == pytest.approx(9.59, abs=5e-3)
    assert cc.td_s == pytest.approx(1.678, abs=5e-4)
    g = cc.gains
    assert g.ki_per_s == pytest.approx(0.110, abs=5e-4)
    assert g.kd_s == pytest.approx(1.773, abs=5e-4)
    assert g.ki_per_s == pytest.approx(cc.kp / cc.ti_s)
    assert g.kd_s == pytest.approx(cc.kp * cc.td_s)
    assert cohen_coon_for(LiquidLine()) == cc


def test_formula_written_out():
    k, tau, t = 2.0, 3.0, 5.0
    cc = cohen_coon(k, tau, t)
    assert cc.kp == pytest.approx(t / (k * tau) * (4 / 3 + tau / (4 * t)))
    assert cc.ti_s == pytest.approx(tau * (32 + 6 * tau / t) / (13 + 8 * tau / t))
    assert cc.td_s == pytest.approx(4 * tau / (11 + 2 * tau / t))


def test_paper_preset_exceeds_the_ultimate_gain():
    assert PAPER_COHEN_COON.as_dict() == {"kp": 1.71, "ki_per_s": 0.18, "kd_s": 2.86}
    ku, wu = ultimate_gain(1.0, 6.0, 3.63)
    assert ku == pytest.approx(1.67, abs=0.01)
    assert wu * 6.0 + math.atan(wu * 3.63) == pytest.approx(math.pi)
    assert PAPER_COHEN_COON.kp > ku > cohen_coon().kp


def _ptp(res, t0, t1):
    sel = (res.t_s >= t0) & (res.t_s < t1)
    return float(np.ptp(res.error[sel]))


def test_paper_preset_is_unstable_on_the_exact_delay_plant():
    res = simulate_pid(PAPER_COHEN_COON, 0.6, horizon_s=400.0, output_limits=WIDE)
    early, late = _ptp(res, 50, 150), _ptp(res, 300, 400)
    assert late > 3.0 * early  # the oscillation grows
    # With the pump clamp it becomes a limit cycle that never settles.
    clamped = simulate_pid(PAPER_COHEN_COON, 0.6, horizon_s=300.0)
    assert settling_time_s(clamped.t_s, clamped.measured_m3_h, 0.6, initial=0.0) is None
    assert _ptp(clamped, 200, 300) > 0.4


def test_formula_gains_are_stable_without_the_clamp():
    res = simulate_pid(cohen_coon().gains, 0.6, horizon_s=300.0, output_limits=WIDE)
    assert _ptp(res, 200, 300) < 1e-3 * _ptp(res, 0, 100)


@pytest.mark.parametrize("name, args", [("gain", (0, 6, 3.63)), ("delay_s", (1, -1, 3.63)),
                                        ("lag_s", (1, 6, float("nan")))])
def test_bad_parameters_name_the_argument(name, args):
    with pytest.raises(ValueError, match=name):
        cohen_coon(*args)
