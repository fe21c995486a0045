"""The sequence procedure on the fake bench: each finished step is a stored point, an
abort mid-step loses only that step, resume continues at the first unfinished one; the
speed trace is fed to auto mode every cycle."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.procedures import resume
from tests.app.procedures.fake_ctx import FakeContext, run

STEPS = {"source": "t.toml", "steps": [
    {"speed_rpm": 30, "hold_s": 8, "label": "first"},
    {"voltage_v": 3, "hold_s": 6},
    {"wait": "operator", "prompt": "look at the hopper"},
    {"rate_kg_ha": 200, "hold_s": 6,
     "speed_trace": {"source": "tr.csv", "t_s": [0, 2, 6], "speed_kmh": [2.0, 4.0, 4.0]}},
]}


def test_steps_are_points_and_resume_continues_at_the_first_unfinished(make, store):
    proc, ctx = make("sequence", STEPS)
    run(proc, ctx, until=lambda p, c: p.progress.points_done == 1 and c.now_s > 11.0)
    assert ctx.mode == ("voltage", 3.0)  # mid step 2
    first = store.points("R-1")[0]
    assert (first.point_key, first.data["label"]) == ("step:1", "first")
    proc.abort()
    proc.shutdown(ctx, "aborted")
    assert ctx.mode == ("stop",) and len(store.points("R-1")) == 1

    ctx2 = FakeContext(store, seed=2)
    again = resume(store, "R-1")
    assert again.progress.points_done == 1
    prompts: list[str] = []

    def operator(p, c):
        prompts.append(p.awaiting.prompt)
        assert c.mode == ("stop",)  # the wait stops the motor
        # The step line says the same step as the prompt (not the last target step).
        assert p.progress.step == "3/4: waiting for the operator (motor stopped)"
        p.submit_input("confirm", {})

    run(again, ctx2, operator=operator)
    assert again.state == "done" and again.passed()
    assert prompts == ["Sequence step 3/4, motor stopped: look at the hopper"]
    pts = store.points("R-1")
    assert [p.point_key for p in pts] == ["step:1", "step:2", "step:3", "step:4"]
    assert (pts[0].id, pts[0].data) == (first.id, first.data)  # untouched
    two = pts[1].data
    assert two["initial_rpm"] == 0.0  # step 2 ran again, from standstill
    assert two["step_end_s"] - two["step_start_s"] == pytest.approx(6.0, abs=0.11)
    # the fake's plant: n = 15.71 x 0.985 Vc - 20.32 = 26.103 r/min at 3 V, lag 1 s from
    # rest: the mean over t = 3..6 s is 26.103 (1 - (e^-3 - e^-6) / 3) = 25.691 r/min
    assert two["metrics"]["truth"]["speed_mean_rpm"] == pytest.approx(25.691, abs=0.1)
    s = again.summary()
    assert [(x["index"], x["kind"]) for x in s["steps"]] == [
        (1, "speed_rpm"), (2, "voltage_v"), (3, "wait"), (4, "rate_kg_ha")]
    assert s["steps_done"] == s["steps_planned"] == 4


def test_the_speed_trace_is_interpolated_and_fed_every_cycle(make):
    proc, ctx = make("sequence", {"steps": [STEPS["steps"][3]]})
    fed: list[tuple[float, float]] = []
    original = ctx.command_auto

    def spy(rate_kg_ha: float, fixed_speed_kmh: float) -> None:
        fed.append((ctx.now_s, fixed_speed_kmh))
        original(rate_kg_ha, fixed_speed_kmh)

    ctx.command_auto = spy  # type: ignore[method-assign]
    run(proc, ctx)
    t, v = np.array(fed).T
    assert len(fed) == 61  # t = 0, 0.1, ..., 6.0 s: every cycle of the hold
    np.testing.assert_allclose(v, np.interp(t, [0, 2, 6], [2.0, 4.0, 4.0]), atol=1e-9)
    m = proc.points[0]["metrics"]
    assert set(m) >= {"lag_s", "mean_error_pct", "mean_abs_error_pct", "max_abs_error_pct",
                      "truth"}
