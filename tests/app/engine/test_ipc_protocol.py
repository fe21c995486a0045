import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine.ipc_protocol import (
    MAX_LINE_BYTES,
    ProtocolError,
    Request,
    error_reply,
    event_message,
    ok_reply,
    one_line,
    parse_request,
    request_message,
    telemetry_message,
)


def test_messages_have_the_documented_shape():
    assert json.loads(request_message(7, "start_run", {"rate_kg_ha": 150})) == {
        "v": 1, "id": 7, "cmd": "start_run", "args": {"rate_kg_ha": 150}}
    assert json.loads(ok_reply(7, {"run_id": "R1"})) == {"v": 1, "id": 7, "ok": True,
                                                          "result": {"run_id": "R1"}}
    assert json.loads(error_reply(None, "bad\nthing")) == {"v": 1, "id": None, "ok": False,
                                                           "error": "bad thing"}
    assert json.loads(telemetry_message({"speed_rpm": float("nan")})) == {
        "v": 1, "type": "telemetry", "data": {"speed_rpm": None}}
    assert json.loads(event_message("alarm", {"code": "x"})) == {
        "v": 1, "type": "event", "event": "alarm", "data": {"code": "x"}}
    for line in (request_message(1, "x", {}), ok_reply(1, {}), error_reply(1, "e")):
        assert line.endswith(b"\n") and line.count(b"\n") == 1
    with pytest.raises(ValueError, match="not JSON-serialisable"):
        ok_reply(1, {"x": float("inf")})
    assert len(one_line("x" * 2000)) == 500


def test_parse_request_accepts_a_valid_request():
    assert parse_request(b'{"v": 1, "id": 3, "cmd": "stop"}') == Request(3, "stop", {})
    with pytest.raises(ProtocolError, match="version"):
        parse_request(b'{"v": true, "id": 3, "cmd": "stop"}')
    with pytest.raises(ProtocolError, match="nested too deeply"):
        parse_request(b"[" * 50_000)
    with pytest.raises(ProtocolError, match="longer than"):
        parse_request(b" " * (MAX_LINE_BYTES + 1))


@given(st.one_of(st.binary(max_size=200),
                 st.recursive(st.none() | st.booleans() | st.integers() | st.text(max_size=5),
                              lambda kids: st.lists(kids, max_size=3)
                              | st.dictionaries(st.sampled_from(["v", "id", "cmd", "args", "x"]),
                                                kids, max_size=5)).map(
                     lambda obj: json.dumps(obj).encode())))
def test_parse_request_never_fails_with_anything_but_protocol_error(line):
    try:
        req = parse_request(line)
    except ProtocolError as exc:
        assert "\n" not in str(exc)
    else:
        assert isinstance(req.id, int) and req.cmd and isinstance(req.args, dict)


# ------------------------------------------------------- non-finite arguments (issue 11)
@pytest.mark.parametrize(("args", "where", "shown"), [
    ({"mode": "manual", "rate_kg_h": float("nan")}, "rate_kg_h", "nan"),
    ({"mode": "manual", "voltage_v": float("inf")}, "voltage_v", "inf"),
    ({"procedure": "constant-speed", "options": {"catch_s": float("-inf")}},
     "options.catch_s", "-inf"),
    ({"options": {"speeds_rpm": [3.0, float("nan")]}}, "options.speeds_rpm[1]", "nan"),
])
def test_client_refuses_a_non_finite_argument_by_name(args, where, shown):
    with pytest.raises(ValueError) as info:
        request_message(3, "set_mode", args)
    assert str(info.value) == (f"set_mode: argument {where} must be a finite number, got "
                               f"{shown} (NaN and infinities are not JSON)")


@pytest.mark.parametrize(("literal", "shown"), [
    ("NaN", "nan"), ("Infinity", "inf"), ("-Infinity", "-inf"), ("1e999", "inf")])
def test_engine_refuses_non_finite_literals_before_any_handler(literal, shown):
    line = ('{"v": 1, "id": 9, "cmd": "procedure_start", "args": {"options": '
            f'{{"catch_s": {literal}}}}}}}').encode()
    with pytest.raises(ProtocolError) as info:
        parse_request(line)
    assert info.value.request_id == 9
    assert str(info.value) == (f"procedure_start: argument options.catch_s must be a finite "
                               f"number, got {shown} (NaN and infinities are not JSON)")


_json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.text(max_size=5)
    | st.floats(allow_nan=True, allow_infinity=True),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner,
                                                               max_size=3),
    max_leaves=8)


def _has_non_finite(value) -> bool:
    if isinstance(value, float):
        return value != value or value in (float("inf"), float("-inf"))
    if isinstance(value, dict):
        return any(_has_non_finite(v) for v in value.values())
    if isinstance(value, list):
        return any(_has_non_finite(v) for v in value)
    return False


@settings(max_examples=80, deadline=None)
@given(st.dictionaries(st.text(min_size=1, max_size=6), _json_values, max_size=4))
def test_arguments_are_sent_and_parsed_iff_every_number_is_finite(args):
    bad = _has_non_finite(args)
    try:
        line = request_message(1, "cmd", args)
    except ValueError as exc:
        assert bad and str(exc).startswith("cmd: argument ") and "must be a finite" in str(exc)
    else:
        assert not bad and parse_request(line.rstrip(b"\n")).args == args
    raw = json.dumps({"v": 1, "id": 1, "cmd": "cmd", "args": args}).encode()  # NaN literals
    try:
        assert parse_request(raw).args == args and not bad
    except ProtocolError as exc:
        assert bad and "must be a finite number" in str(exc)
