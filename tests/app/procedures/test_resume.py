"""Abort and resume: nothing completed is lost, nothing is measured twice."""

from __future__ import annotations

import pytest

from app.engine.procedures import create, options_for, resume
from tests.app.procedures.fake_ctx import FakeContext, run

SMALL = {"speeds_kmh": [2, 4], "targets_g_min": [251, 719], "repetitions": 2, "catch_s": 10}


def _weighed(store):
    """Stored points without the catch records committed before each weighing."""
    return [p for p in store.points("R-1") if not p.point_key.endswith(":catch")]


def _keys(store):
    return [(p.point_key, p.repetition) for p in _weighed(store)]


def test_abort_stops_the_motor_and_resume_continues_at_the_first_missing_point(make, store):
    proc, ctx = make("constant-speed", SMALL)
    run(proc, ctx, until=lambda p, c: len(p.points) == 3 and p.progress.step.endswith(
        "catching"))
    before = {(p.point_key, p.repetition): (p.id, p.data) for p in _weighed(store)}
    assert ctx.mode[0] == "auto" and ctx.frozen_g is None  # mid-catch, motor running
    proc.abort()
    assert proc.state == "aborted"
    proc.shutdown(ctx, "aborted")
    assert ctx.mode == ("stop",) and ctx.frozen_g is not None  # motor off, catch ended
    assert proc.run_status == "aborted" and len(_weighed(store)) == 3
    assert len(store.points("R-1")) == 6  # + the catch records, committed before weighing
    assert store.result("R-1") is None
    with pytest.raises(ValueError, match="no input expected now"):
        proc.submit_input("confirm", {})

    # engine restart: a new context (bench at rest), the procedure rebuilt from the store
    ctx2 = FakeContext(store, seed=2)
    again = resume(store, "R-1")
    assert again.options == options_for("constant-speed", SMALL)
    assert again.progress.points_done == 3
    run(again, ctx2)
    assert again.state == "done"
    keys = _keys(store)
    assert len(keys) == len(set(keys)) == 8  # 2 targets x 2 speeds x 2 repetitions
    assert keys[:3] == list(before)  # the first three untouched, in order
    for p in _weighed(store)[:3]:
        assert (p.id, p.data) == before[(p.point_key, p.repetition)]
    catches = [(p.point_key, p.repetition) for p in store.points("R-1")
               if p.point_key.endswith(":catch")]
    assert len(catches) == len(set(catches)) == 8
    assert ctx2.catches == 5  # only the missing points were caught
    assert len(again.summary()["points"]) == 8 and store.result("R-1") is not None


def _crash_while_weighing_the_second(make, store, **ctx_kwargs):
    proc, ctx = make("flowmeter-accuracy", {"speeds_rpm": [11, 27, 43], "catch_s": 10},
                     **ctx_kwargs)
    def operator(p, c):  # types the pan mass when there is no scale
        if p.awaiting.accepts == ("weight",):
            p.submit_input("weight", {"value": round(c.bench.catch_g, 2)})

    run(proc, ctx, operator=operator, until=lambda p, c: len(p.points) == 1 and (
        "weighing" in p.progress.step or "type the catch" in p.progress.step))
    # SIGKILL: no shutdown, no end_run; the catch is stored, its weight is not
    assert len(_weighed(store)) == 1
    assert [p.point_key for p in store.points("R-1")][-1] == "n:27:catch"
    return ctx


def test_resume_after_a_crash_repeats_a_catch_that_is_gone(make, store):
    _crash_while_weighing_the_second(make, store)
    again = resume(store, "R-1")
    ctx2 = FakeContext(store)  # a restarted simulator: the pan is empty
    run(again, ctx2)
    assert again.state == "done"
    assert [p["speed"] for p in again.summary()["points"]] == [11, 27, 43]
    assert len(_keys(store)) == 3 and ctx2.catches == 2  # 27 again, then 43
    assert any("the earlier catch is gone" in e.message for e in ctx2.events)


def test_resume_after_a_crash_weighs_the_catch_still_on_the_scale(make, store):
    ctx = _crash_while_weighing_the_second(make, store)
    caught = ctx.bench.catch_g
    again = resume(store, "R-1")
    ctx2 = FakeContext(store)
    ctx2.bench.catch_g = ctx2.frozen_g = caught  # the container is still on the scale
    run(again, ctx2)
    assert again.state == "done" and ctx2.catches == 1  # only 43 was caught anew
    p27 = again.points[1]
    assert p27["weighed_g"] == pytest.approx(caught, abs=0.5)
    assert p27["error_pct"] == pytest.approx(1.96, abs=0.6)


def test_resume_without_a_scale_asks_to_weigh_or_repeat(make, store):
    _crash_while_weighing_the_second(make, store, scale_mode="none")
    again = resume(store, "R-1")
    ctx2 = FakeContext(store, scale_mode="none")
    run(again, ctx2, until=lambda p, c: p.state == "waiting_input")
    assert set(again.awaiting.accepts) == {"weight", "confirm"}
    assert "or confirm to repeat it" in again.awaiting.prompt
    assert again.submit_input("confirm", {}) is None  # discard: the catch is repeated
    run(again, ctx2, until=lambda p, c: p.state == "waiting_input")
    assert again.awaiting.accepts == ("weight",) and ctx2.catches == 1


def test_resume_mid_stop_search_spins_up_first(make, store):
    proc, ctx = make("calibrate-speed", {"voltages_v": [5, 4, 3, 2]})
    run(proc, ctx, until=lambda p, c: sum(1 for x in p.points if x["type"] == "stop") == 3)
    proc.abort("operator")
    proc.shutdown(ctx, "operator")
    ctx2 = FakeContext(store)
    again = resume(store, "R-1")
    run(again, ctx2)
    assert again.state == "done"
    s = again.summary()
    assert s["stop_voltage_v"] == pytest.approx(1.5)
    stops = [x["voltage_v"] for x in s["stop_search"]]
    assert stops == sorted(set(stops), reverse=True)  # no step measured twice
    assert any(e.step == "stop search: spinning up to resume" for e in ctx2.events)


def test_resume_keeps_the_stored_options(make, store):
    proc, _ = make("flowmeter-accuracy", {"speeds_rpm": [11, 27], "catch_s": 10})
    with pytest.raises(ValueError, match="options differ"):
        create("flowmeter-accuracy", store, "R-1", {"speeds_rpm": [11], "catch_s": 10})
    with pytest.raises(ValueError, match="is a 'flowmeter-accuracy' run"):
        create("constant-speed", store, "R-1")
    with pytest.raises(ValueError, match="no such run"):
        resume(store, "R-404")
    with pytest.raises(ValueError, match="procedure must be one of"):
        create("dance", store, "R-1")


def test_completed_calibration_is_not_saved_twice_on_resume(make, store):
    proc, ctx = make("calibrate-speed", {"voltages_v": [5, 4, 3], "stop_search": False})
    run(proc, ctx, until=lambda p, c: p.awaiting is not None and "activate" in p.awaiting.accepts)
    version = proc.awaiting.proposed["version"]
    # crash before the operator answered: the version is saved but inactive
    again = resume(store, "R-1")
    ctx2 = FakeContext(store)
    run(again, ctx2)
    assert [c.version for c in store.calibrations("speed")] == [version]
    assert store.calibration(version).active


def test_shutdown_while_waiting_for_input(make, store):
    proc, ctx = make("flowmeter-accuracy", {"speeds_rpm": [11], "catch_s": 10},
                     scale_mode="none")
    run(proc, ctx, until=lambda p, c: p.state == "waiting_input")
    proc.shutdown(ctx, "engine stopping")
    assert proc.state == "aborted" and proc.message == "engine stopping"
    assert ctx.mode == ("stop",) and proc.awaiting is None
