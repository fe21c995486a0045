import json

import pytest
from hypothesis import given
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
