"""The procedures' texts travel as codes (issue 16): a constant-speed run headless on the
simulated bench sends its step text, its input request's prompt and its result with their
codes (``step_msg``, ``prompt_msg``, ``message_msg``), which a client renders in Chinese or
English; a bad option or a bad typed weight is refused in the client's language, naming
the field and its range.

The Chinese comes from the zh_CN catalog."""

from __future__ import annotations

import pytest

from app.config import Config
from app.engine import _json
from app.engine.ipc import IpcClient
from app.engine.ipc_protocol import EngineError
from app.engine.procedures import ConstantSpeedOptions
from app.engine.procedures._options import typed_number
from app.engine.procedures._text import joined
from app.engine.service import EngineService
from app.i18n import field, language, render
from control.text import Msg, message_of
from tests.app.engine.test_engine_procedures import until

#: One catch of 2 s at 3 km/h and 719 g/min, weighed by hand (the prompt asks for it).
ONE_TYPED_CATCH = {"speeds_kmh": [3.0], "targets_g_min": [719.0], "repetitions": 1,
                   "min_repetitions": 1, "catch_s": 2.0, "settle_min_s": 1.0,
                   "settle_window_s": 1.0, "use_scale": False}
WHAT_EN = "run 1/1 (3 km/h, 719 g/min, #1)"
WHAT_ZH = "第 1/1 次（3 km/h，719 g/min，#1）"
PROMPT_EN = f"{WHAT_EN}: typed weights ('Use the scale' is off). Type the catch mass"
PROMPT_ZH = f"{WHAT_ZH}：手动输入质量（“使用电子秤”已关闭）。请输入接样质量"


@pytest.fixture
def engine(short_dir, monkeypatch):
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    svc = EngineService(Config(), time_scale="max", socket=short_dir / "e.sock",
                        data=short_dir / "data").start_background()
    try:
        yield svc
    finally:
        svc.stop()


def _procedure_event(kind: str):
    return lambda m: m.type == "event" and m.event == "procedure" and m.data["kind"] == kind


def _awaiting(msg) -> dict | None:
    if msg.type != "telemetry" or not msg.data.get("procedure"):
        return None
    return msg.data["procedure"].get("awaiting")


def test_a_procedure_run_sends_codes_each_client_renders_in_its_language(engine):
    with IpcClient(engine.socket_path, timeout_s=30) as c:
        c.call("take_control")
        c.subscribe()
        # a bad option: refused naming the field and its range, in the client's language
        with pytest.raises(EngineError) as refused:
            c.call("procedure_start", procedure="constant-speed",
                   options={**ONE_TYPED_CATCH, "catch_s": 0.5})
        for lang in ("zh", "en"):
            with language(lang):
                text = render(refused.value)
            assert "catch_s" in text and "[1, 3600] s" in text and "0.5" in text, text

        run_id = c.call("procedure_start", procedure="constant-speed",
                        options=ONE_TYPED_CATCH)["run_id"]
        # the settling step: an event whose step carries its code
        settling = until(c, lambda m: _procedure_event("step")(m)
                         and m.data["step"].endswith("settling"), 120).data
        assert settling["step"] == f"{WHAT_EN}: settling"
        assert settling["step_msg"]["t"] == "{what}: settling"
        with language("zh"):
            assert field(settling, "step") == f"{WHAT_ZH}：稳定中"
        with language("en"):
            assert field(settling, "step") == f"{WHAT_EN}: settling"

        # the typed-weight request in telemetry: the step and the prompt with their codes
        snapshot = until(c, lambda m: bool(_awaiting(m)), 120).data["procedure"]
        request = snapshot["awaiting"]
        assert request["prompt"] == PROMPT_EN
        assert request["prompt_msg"]["t"] == "{what}: {why}. Type the catch mass"
        with language("zh"):
            assert field(request, "prompt") == PROMPT_ZH
            assert field(snapshot, "step") == (f"{WHAT_ZH}：输入接样质量（手动输入质量"
                                               "（“使用电子秤”已关闭））")
        with language("en"):
            assert field(request, "prompt") == PROMPT_EN
            assert field(snapshot, "step") == (f"{WHAT_EN}: type the catch mass (typed "
                                               "weights ('Use the scale' is off))")

        # a decimal comma is refused in the client's language, naming the field
        guard = {"point_key": request["point_key"], "repetition": request["repetition"]}
        with pytest.raises(EngineError) as comma:
            c.call("procedure_input", run_id=run_id, kind="weight",
                   data={"value": "143,8", **guard})
        with language("zh"):
            assert render(comma.value) == ("weighed_g 必须为如 251.3 的数（小数点，无千位分隔符），"
                                           "实际为 '143,8'")
        with language("en"):
            assert render(comma.value) == ("weighed_g must be a number such as 251.3 (decimal "
                                           "point, no thousands separator), got '143,8'")

        reply = c.call("procedure_input", run_id=run_id, kind="weight",
                       data={"value": request["expected_g"], **guard})
        assert reply["accepted"]
        stored = until(c, _procedure_event("point"), 60).data
        with language("zh"):
            assert field(stored, "message") == "cs:v3:q719 #1 已保存"
        result = until(c, _procedure_event("result"), 60).data
        assert result["data"]["passed"] is True  # the expected mass: θ = 100 %
        assert result["message"] == "passed" and result["message_msg"]["t"] == "passed"
        with language("zh"):
            assert field(result, "message") == "通过"
        ended = until(c, _procedure_event("state"), 60).data
        with language("zh"):
            assert field(ended, "message") == "已完成"
        with language("en"):
            assert field(ended, "message") == "completed"


@pytest.mark.parametrize(("options", "zh", "en"), [
    ({"catch_s": 0.5}, "catch_s 必须在 [1, 3600] s 内，实际为 0.5",
     "catch_s must be within [1, 3600] s, got 0.5"),
    ({"repetitions": 0}, "repetitions 必须为 [1, 100] 内的整数，实际为 0",
     "repetitions must be a whole number within [1, 100], got 0"),
    ({"speeds_kmh": [2.0, 2.0]}, "speeds_kmh 不得有重复值，2 km/h 出现两次",
     "speeds_kmh must not repeat a value, got 2 km/h twice"),
    ({"speeds_kmh": [2.0, 40.0]}, "speeds_kmh 的值必须在 [0.1, 30] km/h 内，索引 1 处为 40.0",
     "speeds_kmh values must be within [0.1, 30] km/h, got 40.0 at index 1"),
])
def test_a_bad_option_is_refused_in_the_readers_language(options, zh, en):
    with pytest.raises(ValueError) as refused:
        ConstantSpeedOptions(**options)
    with language("zh"):
        assert render(refused.value) == zh
    with language("en"):
        assert render(refused.value) == en
    assert str(refused.value) == en  # the English text is unchanged


def test_a_typed_nan_is_refused_with_a_message_json_can_carry():
    # the voltmeter reading of commission: "nan" is a float for Python, not for JSON
    with pytest.raises(ValueError) as refused:
        typed_number("value", "nan", -1.0, 12.0, "V")
    assert str(refused.value) == "value must be within [-1, 12] V, got nan"
    sent = _json.loads(_json.dumps({"error": message_of(refused.value)}))
    with language("zh"):
        assert field(sent, "error") == "value 必须在 [-1, 12] V 内，实际为 nan"


def test_joined_problems_keep_their_codes_and_their_english():
    problems = [Msg("R² {r2:.5f} is below the required {r2_min:g}", r2=0.9, r2_min=0.98),
                Msg("outlier(s) at {points}", points="1 V")]
    text = joined(problems)
    assert text == "R² 0.90000 is below the required 0.98; outlier(s) at 1 V"
    with language("zh"):
        assert render(text) == "R² 0.90000 低于要求的 0.98；离群点：1 V"
    assert joined([]) == ""


def test_a_summary_built_from_stored_points_keeps_their_codes(tmp_path):
    from app.engine.procedures.commission import summarize_commission
    from app.engine.store import Store

    with Store(tmp_path / "fb.sqlite") as store:
        store.create_run("R-1", "commission", rig="granular", config_hash="c", seed=1)
        store.add_point("R-1", "commission", "scale_zero", 1, {
            "name": "scale_zero", "title": Msg("scale zero"), "passed": False,
            "measured": {"empty_g": 1.25},
            "message": Msg("zero refused: {error}", error="busy"),
            "summary": Msg("empty pan reads {mass_g} g", mass_g="1.25")})
        points = [p.data for p in store.points("R-1")]
    sent = _json.loads(_json.dumps(summarize_commission(points)))
    step = sent["steps"][0]
    with language("zh"):
        assert [field(step, k) for k in ("title", "message", "summary")] == [
            "电子秤清零", "清零被拒绝：busy", "空秤盘读数 1.25 g"]
    with language("en"):
        assert field(step, "title") == "scale zero" and step["summary"] == "empty pan reads 1.25 g"


def test_a_sequence_operator_wait_and_its_steps_render_in_the_readers_language(tmp_path):
    from app.engine.procedures import create, options_for, run_meta
    from app.engine.store import Store
    from tests.app.procedures.fake_ctx import FakeContext, run

    steps = {"source": "t.toml", "steps": [
        {"speed_rpm": 30, "hold_s": 4}, {"wait": "operator"}]}
    seen: list[tuple[str, str]] = []
    with Store(tmp_path / "fb.sqlite") as store:
        store.create_run("R-1", "sequence", rig="granular", config_hash="c", seed=1,
                         meta=run_meta("sequence", options_for("sequence", steps)))
        proc, ctx = create("sequence", store, "R-1"), FakeContext(store)

        def operator(p, c):
            sent = _json.loads(_json.dumps({"step": p.progress.step,
                                            **p.awaiting.to_dict()}))
            for lang in ("zh", "en"):
                with language(lang):
                    seen.append((field(sent, "step"), field(sent, "prompt")))
            p.submit_input("confirm", {})

        run(proc, ctx, operator=operator)
        assert proc.state == "done"
        first_step = next(e for e in ctx.events
                          if getattr(e, "kind", None) == "step").to_dict()
    assert seen == [
        ("2/2：等待操作员（电机已停止）", "序列第 2/2 步，电机已停止：确认后继续"),
        ("2/2: waiting for the operator (motor stopped)",
         "Sequence step 2/2, motor stopped: confirm to go on")]
    sent = _json.loads(_json.dumps(first_step))
    with language("zh"):
        assert field(sent, "step") == "1/2：speed_rpm 30 r/min，保持 4 s"
    assert sent["step"] == "1/2: speed_rpm 30 r/min for 4 s"
