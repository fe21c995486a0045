"""An outlier in calibrate-discharge can be caught and weighed again instead of
overridden (issue 12, item 7): the repeated point replaces the stored one and the fit is
saved without an override."""

from __future__ import annotations

from tests.app.procedures.fake_ctx import auto_operator, run

OPTIONS = {"speeds_rpm": [11, 27, 43], "gates_mm": [10, 20], "catch_s": 10,
           "use_scale": False}
SLIPPED = "L20:n27"


def test_an_outlier_is_repeated_and_replaces_the_stored_point(make, store):
    asked: list[str] = []
    weighed: dict[str, int] = {}

    def operator(proc, ctx):
        req = proc.awaiting
        if req is None or not req.required:
            return
        if "weight" in req.accepts:
            weighed[req.point_key] = weighed.get(req.point_key, 0) + 1
            # a slip on the first weighing of one point: 25 % heavy
            slip = 1.25 if req.point_key.endswith(SLIPPED) and weighed[req.point_key] == 1 \
                else 1.0
            proc.submit_input("weight", {"value": round(req.expected_g * slip, 2)})
        elif "repeat" in req.accepts:
            asked.append(req.prompt)
            assert "override" in req.accepts and SLIPPED in req.prompt
            proc.submit_input("repeat", {})
        else:
            auto_operator()(proc, ctx)

    proc, ctx = make("calibrate-discharge", OPTIONS)
    run(proc, ctx, operator=operator)
    assert proc.state == "done", proc.message
    assert len(asked) == 1  # asked once; the repeat fixed it
    key = next(k for k in weighed if k.endswith(SLIPPED))
    assert weighed[key] == 2 and all(n == 1 for k, n in weighed.items() if k != key)
    s = proc.summary()
    assert not s["outliers"] and not s["problems"] and s["override_reason"] is None
    stored = [p for p in store.points("R-1") if p.point_key == key]
    assert len(stored) == 1  # replaced, not added
    assert proc.passed()
