import pytest

from app.engine.clock import FakeClock, RealClock
from app.engine.scheduler import LatenessStats, Scheduler


def test_on_time_cycles_have_zero_lateness():
    clock = FakeClock(start_s=100.0)
    sched = Scheduler(clock, period_s=0.1)
    timings = [sched.wait_next() for _ in range(6)]
    assert [t.index for t in timings] == list(range(6))
    for k, t in enumerate(timings):
        assert t.deadline_s == 100.0 + k * 0.1
        assert t.start_s == t.deadline_s
        assert t.lateness_s == 0.0 and not t.overrun and t.skipped == 0
        assert t.dt_s == pytest.approx(0.1)
    assert sched.stats.summary().max_ms == 0.0 and sched.overruns == 0


def test_deadlines_do_not_drift():
    clock = FakeClock()
    sched = Scheduler(clock, period_s=0.1)
    for _ in range(10_001):
        t = sched.wait_next()
    # computed as origin + k * period, not by summing 10 000 periods
    assert t.deadline_s == 10_000 * 0.1 == 1000.0


def test_stall_of_350_ms_is_one_overrun_and_resynchronises_without_burst():
    clock = FakeClock()
    sched = Scheduler(clock, period_s=0.1)
    sched.wait_next()  # cycle 0 at t = 0
    clock.advance(0.35)  # cycle 0's work stalls 350 ms
    late = sched.wait_next()
    assert late.index == 1 and late.overrun
    assert late.deadline_s == pytest.approx(0.1) and late.start_s == pytest.approx(0.35)
    assert late.lateness_s == pytest.approx(0.25) and late.skipped == 2
    after = [sched.wait_next() for _ in range(3)]
    # next deadlines are the grid points after the late start: 0.4, 0.5, 0.6 - no burst
    assert [t.deadline_s for t in after] == pytest.approx([0.4, 0.5, 0.6])
    assert [t.start_s for t in after] == pytest.approx([0.4, 0.5, 0.6])
    assert all(t.lateness_s == 0.0 and not t.overrun for t in after)
    assert [t.dt_s for t in after] == pytest.approx([0.05, 0.1, 0.1])
    assert [t.index for t in after] == [2, 3, 4]
    assert sched.overruns == 1 and sched.stats.summary().overruns == 1


def test_late_within_one_period_is_not_an_overrun_and_catches_up():
    clock = FakeClock()
    sched = Scheduler(clock, period_s=0.1)
    sched.wait_next()
    clock.advance(0.15)  # 50 ms late for the 0.1 deadline
    late = sched.wait_next()
    assert not late.overrun and late.lateness_s == pytest.approx(0.05)
    assert late.dt_s == pytest.approx(0.15)
    nxt = sched.wait_next()
    assert nxt.deadline_s == pytest.approx(0.2) and nxt.start_s == pytest.approx(0.2)
    assert nxt.dt_s == pytest.approx(0.05)


def test_next_deadline_and_first_cycle_dt():
    clock = FakeClock(start_s=3.0)
    sched = Scheduler(clock, period_s=0.25)
    assert sched.next_deadline_s is None
    first = sched.wait_next()
    assert first.dt_s == 0.25 and first.lateness_s == 0.0
    assert sched.next_deadline_s == 3.25


def test_scheduler_rejects_bad_arguments():
    with pytest.raises(ValueError, match="period_s"):
        Scheduler(FakeClock(), period_s=0)
    with pytest.raises(TypeError, match="clock"):
        Scheduler(object(), period_s=0.1)
    with pytest.raises(ValueError, match="window"):
        Scheduler(FakeClock(), period_s=0.1, stats_window=0)


def test_stats_percentiles_on_a_known_sequence():
    stats = LatenessStats(window=1000)
    assert stats.summary().p50_ms is None and stats.summary().cycles == 0
    for ms in range(101):  # 0, 1, ..., 100 ms
        stats.add(ms / 1000.0, overrun=(ms == 100))
    s = stats.summary()
    assert s.p50_ms == pytest.approx(50.0)
    assert s.p99_ms == pytest.approx(99.0)
    assert s.max_ms == pytest.approx(100.0) and s.worst_ms == pytest.approx(100.0)
    assert s.overruns == 1 and s.cycles == 101 and s.window_samples == 101
    assert s.as_dict()["p99_ms"] == pytest.approx(99.0)


def test_stats_window_is_bounded():
    stats = LatenessStats(window=10)
    stats.add(5.0)  # a huge old sample that falls out of the window
    for _ in range(20):
        stats.add(0.001)
    s = stats.summary()
    assert s.window_samples == 10 and s.cycles == 21
    assert s.max_ms == pytest.approx(1.0) and s.worst_ms == pytest.approx(5000.0)
    stats.reset()
    assert stats.summary().cycles == 0


def test_stats_reject_bad_lateness():
    stats = LatenessStats()
    with pytest.raises(ValueError, match="lateness_s"):
        stats.add(-0.001)
    with pytest.raises(ValueError, match="lateness_s"):
        stats.add(float("nan"))


def test_real_time_20_cycles_at_20_ms():
    sched = Scheduler(RealClock(), period_s=0.02)
    timings = [sched.wait_next() for _ in range(21)]
    elapsed_s = timings[-1].start_s - timings[0].start_s
    assert 0.39 <= elapsed_s < 1.0
    s = sched.stats.summary()
    assert s.p99_ms < 15.0
    assert all(0.0 <= t.lateness_s for t in timings)


def test_stepped_clock_ticks_listeners_at_each_deadline():
    clock = FakeClock()
    ticks = []
    clock.add_listener(ticks.append)
    sched = Scheduler(clock, period_s=0.1)
    for _ in range(4):
        sched.wait_next()
    assert ticks == pytest.approx([0.1, 0.2, 0.3])  # physics stepped in lockstep
