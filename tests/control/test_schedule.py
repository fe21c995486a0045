"""Gain schedule: validation, lookup at the edges, dict round trip."""

import pytest

from control.pid import PIDGains
from control.schedule import PAPER_TABLE2, GainSchedule, GainSegment

G = PIDGains(1.0)


def test_paper_table2_lookup():
    assert PAPER_TABLE2.gains_for(4.5) == PIDGains(2.00, 0.98, 0.32)
    assert PAPER_TABLE2.gains_for(5.0) == PIDGains(2.00, 0.98, 0.32)  # closed top edge
    assert PAPER_TABLE2.gains_for(4.0) == PIDGains(2.00, 0.98, 0.32)  # [4, 5]
    assert PAPER_TABLE2.gains_for(3.99) == PIDGains(2.00, 0.94, 0.23)
    assert PAPER_TABLE2.gains_for(2.5) == PIDGains(1.40, 0.97, 0.12)
    assert PAPER_TABLE2.gains_for(1.5) == PIDGains(2.00, 0.93, 0.10)


def test_lookup_outside_range_names_range():
    with pytest.raises(ValueError, match=r"target must be within .*\[1.5, 5\] V"):
        PAPER_TABLE2.gains_for(1.2)


def test_rejects_overlap_gap_and_empty():
    with pytest.raises(ValueError, match="overlap"):
        GainSchedule([GainSegment(0, 2, G), GainSegment(1, 3, G)])
    with pytest.raises(ValueError, match="gap"):
        GainSchedule([GainSegment(0, 1, G), GainSegment(2, 3, G)])
    with pytest.raises(ValueError, match="segments"):
        GainSchedule([])
    with pytest.raises(ValueError, match="low must be < high"):
        GainSegment(2, 2, G)
    with pytest.raises(ValueError, match="key"):
        GainSchedule([GainSegment(0, 1, G)], key="amps")


def test_dict_round_trip_and_strict_keys():
    d = PAPER_TABLE2.to_dict()
    assert GainSchedule.from_dict(d) == PAPER_TABLE2
    with pytest.raises(ValueError, match="unknown schedule key"):
        GainSchedule.from_dict({**d, "colour": "red"})
    bad = {"segments": [{"low": 0, "high": 1, "kp": 1, "kx": 2}]}
    with pytest.raises(ValueError, match=r"segments\[0\] has unknown key"):
        GainSchedule.from_dict(bad)
    with pytest.raises(ValueError, match="missing"):
        GainSchedule.from_dict({"segments": [{"low": 0, "high": 1}]})
