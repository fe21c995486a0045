"""Plausibility of a PLC read (control.sanity): corrupted registers are rejected and
named, counters that wrap are not, a reset counter is re-based after consistent reads."""

from __future__ import annotations

import pytest

from control.sanity import RawRead, ReadingSanity, SanityLimits

WRAP = 1 << 32


def read(clock_ms=1000, shaft=100, period=5000, edge=9000, w1=10, w2=10, da=2.0):
    return RawRead(clock_ms % WRAP, shaft % WRAP, period, edge % WRAP, w1 % WRAP, w2 % WRAP,
                   da)


def started() -> ReadingSanity:
    s = ReadingSanity()
    assert s.check(read(), 1.0).ok
    return s


def test_a_steady_run_with_wrapping_counters_is_accepted():
    s = ReadingSanity()
    base = WRAP - 3  # every counter about to wrap
    assert s.check(read(clock_ms=WRAP - 50, shaft=base, edge=(WRAP - 50) * 10 - 30,
                        w1=base, w2=base), 0.0).ok
    # 100 ms later: one shaft edge 2 ms ago (ticks wrap too), 5 wheel pulses each.
    v = s.check(read(clock_ms=50, shaft=base + 1, period=3000, edge=50 * 10 - 20,
                     w1=base + 5, w2=base + 5), 0.1)
    assert v.ok and v.reason is None


@pytest.mark.parametrize(("changes", "words"), [
    ({"shaft": 100 + (1 << 31)}, "shaft counter"),
    ({"w1": 10 + 40_000}, "wheel 1 counter"),  # 3e8 km/h, as a corrupted reply read
    ({"w2": 10 + 5_000}, "wheel 2 counter"),
    ({"clock_ms": 1000 + 3_600_000}, "PLC clock"),
    ({"clock_ms": 500}, "PLC clock"),  # backwards
    ({"shaft": 101, "period": 20}, "period"),  # 2 ms: 7500 r/min
    ({"shaft": 101, "period": 4000, "edge": 9000}, "time-stamp"),  # stamp older than read
    ({"shaft": 101, "period": 4000, "edge": 11_300}, "time-stamp"),  # 30 ms in the future
    ({"period": 4000}, "without a pulse"),
    ({"da": 1e9}, "DA applied"),
    ({"da": float("nan")}, "DA applied"),
])
def test_implausible_registers_are_rejected_and_named(changes, words):
    s = started()
    args = {"clock_ms": 1100, "edge": 9000, **changes}
    v = s.check(read(**args), 1.1)
    assert not v.ok and words in v.reason
    # The baseline is kept: the next good read is judged against the last accepted one.
    assert s.check(read(clock_ms=1200, shaft=102, period=4000, edge=11_950), 1.2).ok


def test_a_reset_counter_is_rebased_after_three_consistent_reads():
    """The PLC restarted its counters (shaft 100 -> 5, wheels 10 -> 3) and stays there:
    rejected twice, accepted as the new baseline on the third consistent read."""
    s = started()
    out = [s.check(read(clock_ms=1100 + 100 * k, shaft=5, period=5000, edge=9000, w1=3,
                        w2=3), 1.1 + 0.1 * k) for k in range(4)]
    assert [v.ok for v in out] == [False, False, True, True]
    assert out[2].rebased and "re-based" in out[2].reason
    assert not out[3].rebased


def test_a_stamp_within_a_scan_ahead_of_the_clock_register_is_accepted():
    """The clock register holds its scan's ms; an edge later in the scan is stamped up to
    a scan ahead of it (seen with dropped replies)."""
    s = started()
    assert s.check(read(clock_ms=1100, shaft=101, period=4000, edge=11_001), 1.1).ok


def test_limits_are_validated_with_their_names():
    with pytest.raises(ValueError, match="max_shaft_rpm"):
        SanityLimits(max_shaft_rpm=float("inf"))
    with pytest.raises(ValueError, match="rebase_after"):
        SanityLimits(rebase_after=0)
