import json
import os
import signal
import socket
import stat
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from app.engine.ipc import (
    MAX_LINE_BYTES,
    CommandError,
    EngineError,
    EngineTimeout,
    EngineUnavailable,
    IpcClient,
    IpcServer,
    SocketInUse,
)

ROOT = Path(__file__).resolve().parents[3]


class Handler:
    CONTROL_COMMANDS = {"start", "stop"}

    def __init__(self):
        self.calls = []
        self.closed = []

    def __call__(self, client_id, cmd, args):
        self.calls.append((client_id, cmd, args))
        if cmd == "echo":
            return {"args": args, "client": client_id}
        if cmd in ("start", "stop"):
            return {cmd: True}
        if cmd == "fail":
            raise CommandError("rate 900 kg/ha is outside 0-500 kg/ha")
        if cmd == "boom":
            raise RuntimeError("kaboom\nsecond line")
        if cmd == "bad_result":
            return 5
        if cmd == "not_json":
            return {"x": object()}
        if cmd == "sleep":
            time.sleep(args["s"])
            return {}
        raise CommandError(f"unknown command {cmd!r}")

    def on_client_closed(self, client_id):
        self.closed.append(client_id)


def wait_for(predicate, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


@pytest.fixture
def handler():
    return Handler()


@pytest.fixture
def server(short_dir, handler):
    srv = IpcServer(short_dir / "run" / "engine.sock", handler).start()
    yield srv
    srv.close()


@pytest.fixture
def clients(server):
    made = []

    def connect(**kw):
        c = IpcClient(server.socket_path, timeout_s=5.0, **kw)
        made.append(c)
        return c

    yield connect
    for c in made:
        c.close()


class Raw:
    """A bare socket client, to send malformed bytes and to not read."""

    def __init__(self, path):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.connect(os.fspath(path))
        self.sock.settimeout(5.0)
        self.buf = b""

    def send(self, data):
        self.sock.sendall(data if isinstance(data, bytes) else data.encode())

    def recv_msg(self):
        while b"\n" not in self.buf:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise EOFError
            self.buf += chunk
        line, self.buf = self.buf.split(b"\n", 1)
        return json.loads(line)

    def request(self, rid, cmd, **args):
        self.send(json.dumps({"v": 1, "id": rid, "cmd": cmd, "args": args}) + "\n")
        return self.recv_msg()

    def close(self):
        self.sock.close()


def test_round_trip_and_session(clients):
    c = clients()
    assert c.call("echo", rate_kg_ha=150, name="ünï") == {"args": {"rate_kg_ha": 150,
                                                                   "name": "ünï"}, "client": 1}
    assert c.request("echo", {"cmd": "x"}) == {"args": {"cmd": "x"}, "client": 1}
    s = c.call("session")
    assert s == {"client_id": 1, "control": False, "controller": None, "telemetry": False,
                 "events": False, "events_dropped": 0}
    assert c.connected


def test_control_ownership_between_two_clients(server, clients):
    a, b = clients(), clients()
    b.subscribe(telemetry=False)
    with pytest.raises(EngineError, match="take_control first"):
        a.call("start")
    assert a.call("take_control") == {"control": True, "client_id": 1, "previous": None}
    assert a.call("take_control")["control"] is True  # idempotent
    assert a.call("start") == {"start": True}
    with pytest.raises(EngineError, match="control is held by client 1"):
        b.call("stop")
    assert b.call("echo")["client"] == 2  # watchers may still read
    with pytest.raises(EngineError, match="control is held by client 1"):
        b.call("take_control")
    assert b.call("take_control", force=True) == {"control": True, "client_id": 2,
                                                  "previous": 1}
    with pytest.raises(EngineError, match="control is held by client 2"):
        a.call("stop")
    assert a.call("release_control") == {"released": False}
    assert server.controller == 2
    events = [b.poll(2.0) for _ in range(2)]
    assert [(m.event, m.data["controller"], m.data["forced"]) for m in events] == [
        ("control_changed", 1, False), ("control_changed", 2, True)]
    b.close()  # disconnect releases control
    assert wait_for(lambda: server.controller is None)
    assert a.call("take_control")["previous"] is None
    with pytest.raises(EngineError, match="unknown argument"):
        a.call("take_control", forcefully=True)
    with pytest.raises(EngineError, match="must be true or false"):
        a.call("take_control", force="yes")


def test_disconnect_reaches_the_handler_after_queued_commands(server, handler):
    raw = Raw(server.socket_path)
    raw.send('{"v":1,"id":1,"cmd":"take_control"}\n{"v":1,"id":2,"cmd":"stop"}\n')
    raw.close()  # fire and forget: the commands still run, then control is released
    assert wait_for(lambda: handler.closed == [1])
    assert (1, "stop", {}) in handler.calls and server.controller is None


def test_malformed_requests_get_error_replies_and_the_connection_survives(server):
    raw = Raw(server.socket_path)
    cases = [
        (b"not json\n", None, "malformed JSON"),
        (b"[1, 2]\n", None, "must be a JSON object"),
        (b'{"id": 3, "cmd": "echo"}\n', 3, "missing field 'v'"),
        (b'{"v": 2, "id": 4, "cmd": "echo"}\n', 4, "unsupported protocol version 2"),
        (b'{"v": 1, "cmd": "echo"}\n', None, "missing field 'id'"),
        (b'{"v": 1, "id": "x", "cmd": "echo"}\n', None, "'id' must be an integer"),
        (b'{"v": 1, "id": 5}\n', 5, "missing field 'cmd'"),
        (b'{"v": 1, "id": 6, "cmd": ""}\n', 6, "'cmd' must be a non-empty string"),
        (b'{"v": 1, "id": 7, "cmd": "echo", "args": [1]}\n', 7, "'args' must be an object"),
        (b'{"v": 1, "id": 8, "cmd": "echo", "extra": 1}\n', 8, "unknown field(s) 'extra'"),
        (b'\xff\xfe\n', None, "not valid UTF-8"),
        (b'{"v": 1, "id": 9, "cmd": "nope"}\n', 9, "unknown command 'nope'"),
    ]
    for line, rid, message in cases:
        raw.send(line)
        reply = raw.recv_msg()
        assert reply["v"] == 1 and reply["ok"] is False and reply["id"] == rid, line
        assert message in reply["error"], (line, reply)
    raw.send(b"\n  \n")  # blank lines are ignored
    assert raw.request(10, "echo", x=1) == {"v": 1, "id": 10, "ok": True,
                                            "result": {"args": {"x": 1}, "client": 1}}
    raw.close()


def test_oversize_line_is_refused_and_the_connection_kept(server):
    raw = Raw(server.socket_path)
    big = b'{"v":1,"id":1,"cmd":"echo","args":{"pad":"' + b"x" * (MAX_LINE_BYTES + 10)
    raw.send(big[:40000])
    raw.send(big[40000:] + b'"}}\n')
    reply = raw.recv_msg()
    assert reply["ok"] is False and "longer than 65536 bytes" in reply["error"]
    assert raw.request(2, "echo")["ok"] is True
    raw.send(b'{"v":1,"id":3,"cmd":"echo","args":{"pad":"' + b"y" * (MAX_LINE_BYTES - 100)
             + b'"}}\n')  # just under the limit is fine
    assert raw.recv_msg()["id"] == 3
    raw.close()


def test_handler_errors_become_replies_and_the_server_keeps_serving(clients):
    c = clients()
    with pytest.raises(EngineError, match="rate 900 kg/ha is outside"):
        c.call("fail")
    with pytest.raises(EngineError, match="^internal error: RuntimeError: kaboom second line$"):
        c.call("boom")
    with pytest.raises(EngineError, match="internal error: TypeError: handler returned int"):
        c.call("bad_result")
    with pytest.raises(EngineError, match="internal error: ValueError: message is not JSON"):
        c.call("not_json")
    assert c.call("echo")["client"] == 1


def test_pipelined_requests_beyond_the_backlog_limit_all_answered(server):
    raw = Raw(server.socket_path)
    raw.send("".join(json.dumps({"v": 1, "id": i, "cmd": "echo", "args": {"i": i}}) + "\n"
                     for i in range(200)))
    replies = [raw.recv_msg() for _ in range(200)]
    assert [r["id"] for r in replies] == list(range(200))
    assert all(r["ok"] for r in replies)
    raw.close()


def test_reply_timeout_and_unavailable_engine(short_dir, clients):
    c = clients()
    with pytest.raises(EngineTimeout, match="no reply to 'sleep'"):
        c.request("sleep", {"s": 0.5}, timeout_s=0.1)
    assert c.call("echo")["client"] == 1  # the late reply is discarded, order kept
    with pytest.raises(EngineUnavailable, match="no engine is listening"):
        IpcClient(short_dir / "absent.sock")
    with pytest.raises(ValueError, match="args must be a dict"):
        c.request("echo", [1])


def test_telemetry_is_latest_wins_for_a_client_that_does_not_read(server):
    raw = Raw(server.socket_path)
    assert raw.request(1, "subscribe", events=False)["result"] == {"telemetry": True,
                                                                   "events": False}
    pad = "x" * 1000
    for seq in range(1000):
        server.publish_telemetry({"seq": seq, "pad": pad})
    time.sleep(0.2)
    stats = server.client_stats()[1]
    assert stats["out_bytes"] < 200_000  # ~1 MB was published; memory stays bounded
    seqs = []
    while not seqs or seqs[-1] != 999:
        msg = raw.recv_msg()
        assert msg["type"] == "telemetry"
        seqs.append(msg["data"]["seq"])
    assert len(seqs) < 1000 and seqs == sorted(seqs)  # older snapshots skipped, no backlog
    raw.close()


def test_client_poll_gets_the_newest_snapshot_and_events_in_order(server, clients):
    c = clients()
    assert c.poll(0.05) is None  # not subscribed: nothing arrives
    server.publish_telemetry({"seq": -1})
    server.publish_event("alarm", {"code": "x"})
    assert c.poll(0.1) is None
    c.subscribe()
    for n in range(3):
        server.publish_event("procedure_progress", {"n": n})
    for seq in range(100):
        server.publish_telemetry({"seq": seq, "nan": float("nan")})
    got = [c.poll(2.0) for _ in range(3)]
    assert [(m.type, m.event, m.data["n"]) for m in got] == [
        ("event", "procedure_progress", 0), ("event", "procedure_progress", 1),
        ("event", "procedure_progress", 2)]
    assert wait_for(lambda: c._telemetry is not None and c._telemetry["seq"] == 99)
    msg = c.poll(1.0)
    assert msg.type == "telemetry" and msg.data == {"seq": 99, "nan": None}
    assert c.poll(0.05) is None  # no backlog of older snapshots
    c.unsubscribe(events=False)
    server.publish_telemetry({"seq": 100})
    assert c.poll(0.1) is None
    with pytest.raises(ValueError, match="event name"):
        server.publish_event("bad name", {})
    with pytest.raises(ValueError, match="telemetry data must be a dict"):
        server.publish_telemetry([1])


def test_events_overflow_drops_oldest_and_reports_the_count(short_dir, handler):
    with IpcServer(short_dir / "e.sock", handler, event_queue_len=10) as srv:
        raw = Raw(srv.socket_path)
        raw.request(1, "subscribe", telemetry=False)
        pad = "x" * 2000
        for n in range(3000):
            srv.publish_event("progress", {"n": n, "pad": pad})
        assert wait_for(lambda: srv.client_stats()[1]["events_dropped"] > 0)
        assert srv.client_stats()[1]["events_queued"] <= 10
        ns, dropped = [], 0
        while not ns or ns[-1] != 2999:
            msg = raw.recv_msg()
            if msg["event"] == "events_dropped":
                dropped += msg["data"]["count"]
            else:
                ns.append(msg["data"]["n"])
        assert ns == sorted(ns) and dropped == 3000 - len(ns)
        raw.close()


def test_sigkill_of_a_client_mid_stream_leaves_the_server_serving(server, clients):
    script = textwrap.dedent(f"""
        import socket, time
        from app.engine.ipc import IpcClient
        c = IpcClient({str(server.socket_path)!r})
        c.subscribe()
        raw = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        raw.connect({str(server.socket_path)!r})
        raw.sendall(b'{{"v": 1, "id": 1, "cmd": "subscribe"}}\\n{{"v": 1, "id": 2, "cm')
        print("ready", flush=True)
        time.sleep(30)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, stdout=subprocess.PIPE,
                            text=True)
    stop = threading.Event()

    def publisher():
        seq = 0
        while not stop.is_set():
            server.publish_telemetry({"seq": seq, "pad": "p" * 500})
            seq += 1
            time.sleep(0.001)

    pub = threading.Thread(target=publisher)
    try:
        assert proc.stdout.readline().strip() == "ready"
        pub.start()
        time.sleep(0.2)
        assert len(server.client_stats()) == 2
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        assert wait_for(lambda: len(server.client_stats()) == 0)
        other = clients()
        other.subscribe()
        assert other.call("echo")["client"] == 3
        msg = other.poll(2.0)
        assert msg is not None and msg.type == "telemetry"
    finally:
        stop.set()
        if pub.is_alive():
            pub.join()
        proc.kill()
        proc.wait()
        proc.stdout.close()


def test_socket_and_directory_permissions(server):
    assert stat.S_IMODE(os.stat(server.socket_path.parent).st_mode) == 0o700
    st = os.stat(server.socket_path)
    assert stat.S_ISSOCK(st.st_mode) and stat.S_IMODE(st.st_mode) == 0o600


def test_stale_socket_is_replaced_but_a_live_one_is_not(short_dir, handler):
    path = short_dir / "stale.sock"
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    dead.bind(os.fspath(path))
    dead.close()  # the file stays, nobody listens: what a SIGKILLed engine leaves behind
    with IpcServer(path, handler) as srv:
        with IpcClient(path) as c:
            assert c.call("echo")["client"] == 1
        with pytest.raises(SocketInUse, match="already listening"):
            IpcServer(path, handler).start()
        assert srv.socket_path.exists()
    assert not path.exists()
    regular = short_dir / "file.sock"
    regular.write_text("keep me")
    with pytest.raises(SocketInUse, match="not a socket"):
        IpcServer(regular, handler).start()
    assert regular.read_text() == "keep me"


def test_bad_server_arguments(short_dir, handler):
    with pytest.raises(ValueError, match="socket_path is .* longer"):
        IpcServer(short_dir / ("x" * 120), handler)
    with pytest.raises(ValueError, match="handler must be callable"):
        IpcServer(short_dir / "s.sock", 42)
    with pytest.raises(ValueError, match="must not contain server commands: subscribe"):
        IpcServer(short_dir / "s.sock", handler, control_commands={"subscribe"})
    with pytest.raises(ValueError, match="not a string"):
        IpcServer(short_dir / "s.sock", handler, control_commands="start")
    with pytest.raises(ValueError, match="event_queue_len"):
        IpcServer(short_dir / "s.sock", handler, event_queue_len=0)


def test_clean_shutdown_leaves_no_threads_or_descriptors(short_dir, handler):
    threads0 = threading.active_count()
    fds0 = len(os.listdir("/proc/self/fd"))
    srv = IpcServer(short_dir / "clean.sock", handler).start()
    cs = [IpcClient(srv.socket_path) for _ in range(3)]
    for c in cs:
        c.subscribe()
    srv.publish_telemetry({"x": 1})
    srv.publish_event("alarm", {"code": "a"})
    assert cs[0].call("echo")["client"] == 1
    cs[0].close()
    srv.close()  # clients 2 and 3 still connected
    for c in cs[1:]:
        assert wait_for(lambda c=c: not c.connected)
        with pytest.raises(EngineUnavailable):
            c.call("echo")
        while True:  # queued messages are still handed out, then the loss is reported
            try:
                c.poll(0.5)
            except EngineUnavailable:
                break
        assert list(c) == []
        c.close()
    srv.close()  # idempotent
    assert not srv.socket_path.exists()
    assert wait_for(lambda: threading.active_count() == threads0)
    assert len(os.listdir("/proc/self/fd")) == fds0


def test_calls_from_several_threads_get_their_own_replies(clients):
    c = clients()
    results = {}

    def worker(n):
        results[n] = [c.call("echo", n=n, i=i)["args"] for i in range(20)]

    threads = [threading.Thread(target=worker, args=(n,)) for n in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results == {n: [{"n": n, "i": i} for i in range(20)] for n in range(4)}
