"""The engine's texts travel as codes and arguments; each client renders them in its own
language (issue 16): alarms in events and in the store, refusals as ``EngineError``,
telemetry text fields; and every text of the engine's modules has a Chinese translation.

The Chinese expected here is the catalog's; the English is the engine's own text,
unchanged.
"""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path

import pytest
from babel.messages.pofile import read_po

from app.config import Config
from app.engine.alarms import AlarmManager, message_for
from app.engine.ipc import EngineError, IpcClient
from app.engine.service import EngineService, store_path
from app.engine.store import Store
from app.engine.store_schema import MIGRATIONS
from app.i18n import field, language, render
from app.i18n.catalog import ROOT, extract, placeholders, po_path
from control.text import Msg
from devices.errors import DeviceTimeout

WATCHDOG_EN = "PLC heartbeat watchdog tripped: the PLC forced 0 V"
WATCHDOG_ZH = "PLC 心跳看门狗动作：PLC 已强制输出 0 V"


@pytest.fixture
def env(short_dir, monkeypatch):
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", str(short_dir / "run"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(short_dir / "data"))
    return short_dir


def start(env) -> EngineService:
    return EngineService(Config(), time_scale="max", socket=env / "e.sock",
                         data=env / "data").start_background()


def event(client: IpcClient, name: str, timeout_s: float = 20.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = client.poll(0.5)
        if msg is not None and msg.type == "event" and msg.event == name:
            return msg.data
    raise AssertionError(f"no {name} event")


def wait_t(client: IpcClient, t_s: float, timeout_s: float = 30.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = client.poll(1.0)
        if msg is not None and msg.type == "telemetry" and msg.data["t_s"] >= t_s:
            return msg.data
    raise AssertionError(f"engine clock did not reach {t_s} s")


def test_an_alarm_reaches_two_clients_each_reading_its_language_and_the_store_keeps_it(env):
    """The PLC watchdog trips (the PC's heartbeat freezes): both subscribed clients get
    the alarm with its code; the Chinese technician reads Chinese, the English engineer
    English, from the same event. A refusal (a start while the alarm latches) comes back
    as EngineError rendered in each language; the store's row keeps the code, so the
    alarm renders in Chinese when read back later."""
    svc = start(env)
    try:
        driver = svc.engine.rig.plc
        beat = driver._next_heartbeat
        with IpcClient(svc.socket_path) as zh_client, IpcClient(svc.socket_path) as en_client:
            with pytest.raises(EngineError) as nobody:
                en_client.call("set_mode", mode="stop")
            holder = zh_client.call("take_control")["client_id"]
            zh_client.subscribe()
            en_client.subscribe(telemetry=False)
            zh_client.call("set_mode", mode="manual", rate_kg_h=100.0)
            wait_t(zh_client, zh_client.call("status")["t_s"] + 2.0)
            frozen = beat()
            driver._next_heartbeat = lambda: frozen  # the PC hangs
            seen_zh = event(zh_client, "alarm")
            seen_en = event(en_client, "alarm")
            driver._next_heartbeat = beat
            wait_t(zh_client, zh_client.call("status")["t_s"] + 0.5)
            listed = en_client.call("status")["alarms"]
            with pytest.raises(EngineError) as refused:
                zh_client.call("set_mode", mode="manual", rate_kg_h=100.0)
            with pytest.raises(EngineError) as no_control:
                en_client.call("set_mode", mode="manual", rate_kg_h=100.0)
            with pytest.raises(EngineError) as bad_params:
                zh_client.call("set_params", machine="gate 20")
            zh_client.call("ack_alarm", all=True)
            closed = event(en_client, "alarm_acknowledged")
        stored = [a for a in svc.store.alarms() if a.code == "DEVICE_ERROR"]
    finally:
        svc.stop()
    for data in (seen_zh, seen_en):
        assert data["code"] == "DEVICE_ERROR" and data["severity"] == "stop"
        assert data["message"] == WATCHDOG_EN  # every reader without a catalog: English
        assert data["message_msg"] == {"t": WATCHDOG_EN, "a": {}}
    with language("zh"):
        assert field(seen_zh, "message") == WATCHDOG_ZH
    with language("en"):
        assert field(seen_en, "message") == WATCHDOG_EN
    (in_status,) = [a for a in listed if a["id"] == seen_en["id"]]
    with language("zh"):  # the status reply's alarm list carries the code too
        assert field(in_status, "message") == WATCHDOG_ZH
    assert closed["id"] == seen_en["id"] and "by" not in closed  # the operator acknowledged
    # refusals: rendered in the client's language, English text unchanged
    assert str(refused.value) == "mode: refused until the alarm(s) DEVICE_ERROR are acknowledged"
    with language("zh"):
        assert render(refused.value) == "mode：报警 DEVICE_ERROR 确认之前拒绝执行"
        assert render(no_control.value) == f"控制权由客户端 {holder} 持有"
        assert render(nobody.value) == "set_mode 需要控制权：请先发送 take_control"
        assert render(bad_params.value) == "machine 必须是键值表"
    with language("en"):
        assert render(refused.value) == str(refused.value)
        assert render(no_control.value) == f"control is held by client {holder}"
        assert render(nobody.value) == "set_mode needs control: send take_control first"
        assert render(bad_params.value) == "machine must be a table of keys"
    # the store: re-read (a report rendered later, in the other language)
    assert len(stored) == 1 and stored[0].message == WATCHDOG_EN
    with Store(store_path(env / "data")) as again:
        (row,) = [a for a in again.alarms() if a.code == "DEVICE_ERROR"]
    assert isinstance(row.message, Msg) and row.message.template == WATCHDOG_EN
    with language("zh"):
        assert render(row.message) == WATCHDOG_ZH


def test_alarm_arguments_render_in_both_languages(tmp_path):
    """An alarm with arguments (the wheel sensors disagree): the event's dict keeps the
    Msg (so ``with_codes`` sends ``message_msg``), the store keeps its code and
    arguments; English and Chinese render exactly, with the format specs applied."""
    from app.engine._json import with_codes

    sent: list[tuple[str, dict]] = []
    with Store(tmp_path / "b.db") as store:
        manager = AlarmManager(store, lambda: None, lambda n, d: sent.append((n, with_codes(d))))
        msg = Msg("wheel sensors disagree by {pct:.0f} % ({speed_1_kmh:.2f} vs "
                  "{speed_2_kmh:.2f} km/h)", pct=12.4, speed_1_kmh=6.0, speed_2_kmh=5.256)
        alarm = manager.raise_alarm("WHEEL_DISAGREE", msg, 3.0)
        assert alarm is not None and isinstance(alarm.as_dict()["message"], Msg)
        manager.close_run(None)  # type: ignore[arg-type]  # raised outside a run
        (row,) = store.alarms()
    (name, data), *_rest = sent
    assert name == "alarm"
    en = "wheel sensors disagree by 12 % (6.00 vs 5.26 km/h)"
    zh = "两个车轮传感器相差 12 %（6.00 与 5.26 km/h）"
    assert data["message"] == en and data["message_msg"]["a"]["pct"] == 12.4
    with language("zh"):
        assert field(data, "message") == zh and render(row.message) == zh
    with language("en"):
        assert field(data, "message") == en and render(row.message) == en
    # the run ended: its warning closes, the reason in both languages
    closed = [d for n, d in sent if n == "alarm_acknowledged"]
    assert closed and closed[0]["by"] == "run ended"
    with language("zh"):
        assert field(closed[0], "by") == "试验结束"


def test_device_errors_keep_the_device_and_their_detail():
    """A device's own text (no code) is shown as the driver said it, after its device;
    a nested Msg detail is translated."""
    exc = DeviceTimeout("plc", "no reply within 0.2 s")
    msg = message_for(exc)
    assert msg == str(exc) == "plc: no reply within 0.2 s"
    with language("zh"):
        assert render(msg) == "plc: no reply within 0.2 s"
        assert render(message_for(ValueError(Msg("engine stopped")))) == "引擎已停止"
        assert render(message_for("simulator stopped: boom")) == "simulator stopped: boom"
        trip = Msg("no device answer for {cycles} cycles: {error}", cycles=3, error=msg)
        assert render(trip) == "设备 3 个周期无应答：plc: no reply within 0.2 s"
    assert str(trip) == "no device answer for 3 cycles: plc: no reply within 0.2 s"


def test_a_schema_2_database_opens_and_gains_the_alarm_code_column(tmp_path):
    """A bench database of schema 2 (alarms without codes) is upgraded on open: its
    alarm rows keep their text (a plain str, rendered as stored), new rows keep codes."""
    path = tmp_path / "old.db"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE schema_migrations (version INTEGER PRIMARY KEY, "
               "applied_at TEXT NOT NULL)")
    for version in (1, 2):
        for statement in MIGRATIONS[version]:
            db.execute(statement)
        db.execute("INSERT INTO schema_migrations VALUES (?, '2026-01-01T00:00:00.000+00:00')",
                   (version,))
    db.execute("INSERT INTO alarms (run_id, time_s, wall_time, code, message) VALUES "
               "(NULL, 1.5, '2026-01-01T00:00:01.000+00:00', 'STALL', 'old text')")
    db.commit()
    db.close()
    with Store(path) as s:
        assert s.schema_version == 4
        (old,) = s.alarms()
        assert old.message == "old text" and not isinstance(old.message, Msg)
        s.add_alarm(None, 2.0, "DEVICE_ERROR", Msg(WATCHDOG_EN))
    with Store(path) as s:  # reopened: not migrated again, the code is there
        assert s.schema_version == 4
        old, new = s.alarms()
        with language("zh"):
            assert render(old.message) == "old text"
            assert render(new.message) == WATCHDOG_ZH


def _translations() -> dict[str, str]:
    """The Chinese catalog: msgid -> translation (translated, not fuzzy)."""
    with po_path("zh").open("rb") as f:
        return {m.id: m.string for m in read_po(f)
                if m.id and isinstance(m.id, str) and m.string and not m.fuzzy}


def _ours(filename: str) -> bool:
    """The engine's modules of this test's area (procedures have their own)."""
    name = Path(filename).name
    return (filename.startswith("app/engine/") and "/procedures/" not in filename
            and not name.startswith("procedure_ctx"))


def test_every_engine_text_has_a_chinese_translation_with_the_same_placeholders():
    """What ``python -m app.i18n.catalog check`` says about app/engine (procedures apart):
    nothing missing, nothing whose placeholders differ."""
    assert (ROOT / "app" / "engine").is_dir()
    zh = _translations()
    missing, broken = [], []
    for message in extract():
        if not message.id or not any(_ours(f) for f, _n in message.locations):
            continue
        msgid = message.id if isinstance(message.id, str) else message.id[0]
        found = zh.get(msgid)
        if not found:
            missing.append((msgid, message.locations[0]))
        elif placeholders(msgid) != placeholders(found):
            broken.append((msgid, found))
    assert missing == [] and broken == []


def test_a_message_json_cannot_carry_goes_as_its_text_and_a_multiline_one_on_one_line(tmp_path):
    """A refused reading of ``nan``: its code cannot go (JSON has no NaN, and no client
    could format ``{value:g}`` of null), so the reply has the English text alone instead
    of no reply at all; the store keeps such an alarm without its code. An error whose
    argument spans lines is sent on one line, its code too."""
    import json

    from app.engine.ipc_protocol import error_reply

    nan = Msg("value must be within [{lo:g}, {hi:g}] V, got {value:g}",
              lo=-1.0, hi=12.0, value=float("nan"))
    reply = json.loads(error_reply(7, ValueError(nan)))
    assert reply["error"] == "value must be within [-1, 12] V, got nan"
    assert "error_msg" not in reply
    multi = Msg("internal error: {exc}", exc="kaboom\nsecond line")
    reply = json.loads(error_reply(8, RuntimeError(multi)))
    assert reply["error"] == "internal error: kaboom second line"
    assert reply["error_msg"] == {"t": "internal error: {exc}",
                                  "a": {"exc": "kaboom second line"}}
    with language("zh"):
        assert render(reply["error_msg"]) == "内部错误：kaboom second line"
    with Store(tmp_path / "n.db") as store:
        store.add_alarm(None, 1.0, "OFF_RATE", nan)
        (row,) = store.alarms()
    assert row.message == str(nan) and not isinstance(row.message, Msg)
