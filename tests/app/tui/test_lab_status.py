"""The lab database in the status bar (issue 17): one short item per replication state
in English and 中文 at 80x24, nothing cut, nothing left untranslated, the warning colour
on a problem, and no item at all on a bench without a lab; and its line on the
Monitoring page (F4) with the last sync."""

from __future__ import annotations

import itertools
import time
from typing import Any

import pytest
from rich.cells import cell_len

from app.i18n import language
from app.tui.app import FertibenchApp
from app.tui.screens.monitoring import MonitoringScreen
from app.tui.state import BenchState
from app.tui.widgets import StatusBar, status_text
from tests.app.tui.conftest import screen_is, wait_for
from tests.app.tui.fakes import FakeLink, frozen_telemetry
from tests.app.tui.i18n_checks import cut_texts, screen_lines, untranslated
from tests.app.tui.test_i18n_pages import zh_link

SIZE = (80, 24)
WARN = "bold reverse yellow"


def lab(state: str, backlog: int = 0, rejected: int = 0) -> dict[str, Any]:
    """The telemetry's ``lab`` (app.engine.snapshots.lab_telemetry)."""
    return {"state": state, "backlog": backlog, "rejected": rejected,
            "last_sync_at": "2025-11-30T22:41:49.108+00:00"}


#: (the telemetry's lab, the item in English, in Chinese, in the warning colour)
STATES = [
    (lab("synced"), "lab ✓", "实验室 ✓", False),
    (lab("shipping", 37), "lab ↑37", "实验室 ↑37", False),
    (lab("unreachable", 37), "lab ✗37", "实验室 ✗37", True),
    (lab("refused", 37), "lab: upgrade", "实验室 需升级", True),
    (lab("error", 37), "lab !", "实验室 异常", True),
    (lab("synced", 0, 3), "lab rej 3", "实验室 拒收 3", True),
    (lab("starting", 5), "lab …", "实验室 …", False),
]


def bar_style(state: BenchState, item: str) -> str:
    """The style of the status bar's ``item`` as the bar draws it at 80 columns."""
    text = status_text(state, SIZE[0])
    start = text.plain.index(f" {item} ")
    return " ".join(str(s.style) for s in text.spans if s.start <= start + 1 < s.end)


@pytest.mark.parametrize("lang", ["en", "zh"])
async def test_each_lab_state_has_its_item_in_the_status_bar(lang):
    link = zh_link() if lang == "zh" else FakeLink()
    app = FertibenchApp(link, lang=lang)
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(pilot, lambda: app.state.connected and app.state.telemetry,
                       what="the fake engine")
        for telemetry_lab, en, zh, warned in STATES:
            item = zh if lang == "zh" else en
            link.push({**link.frames[-1], "lab": telemetry_lab})
            await wait_for(pilot, lambda item=item: screen_lines(app)[0].rstrip()
                           .endswith(f"│ {item}"), what=lambda item=item: (
                               f"{item!r} in {screen_lines(app)[0]!r}"))
            line = screen_lines(app)[0]
            assert cell_len(line.rstrip()) <= SIZE[0] and cut_texts(app.screen) == [], line
            assert "…" not in line.replace(" … ", ""), line  # not an ellipsis: all of it
            if lang == "zh":
                assert untranslated([line]) == [], line
            with language(lang):
                assert (bar_style(app.state, item) == WARN) is warned, (item, line)
        # telemetry without a lab: the item goes
        link.push({**link.frames[-1], "lab": None})
        await wait_for(pilot, lambda: "│ lab" not in screen_lines(app)[0]
                       and "实验室" not in screen_lines(app)[0], what="no lab item")
        assert app.screen.query_one(StatusBar).display


async def test_a_bench_without_a_lab_has_no_lab_item():
    """The fake engine's status says ``{configured: false}`` and its telemetry ``lab``
    is null, as the engine's without a ``[lab]`` section."""
    link = FakeLink()
    for frame in link.frames:
        frame["lab"] = None
    app = FertibenchApp(link, lang="en")
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(pilot, lambda: app.state.connected and app.state.telemetry,
                       what="the fake engine")
        await pilot.pause(0.2)
        line = screen_lines(app)[0]
        assert "ctl free" in line and "lab" not in line, line
    state = BenchState(connected=True, status={"lab": {"configured": False}})
    assert state.lab is None and "lab" not in status_text(state, 200).plain


def test_the_status_replys_lab_counts_before_the_first_snapshot_and_not_when_disconnected():
    status_lab = {"configured": True, "state": "unreachable", "lab": "lab-host/fertibench",
                  "backlog": 12, "rejected": 0, "last_sync_at": None}
    state = BenchState(connected=True, status={"lab": status_lab, "simulated": True})
    assert state.lab == status_lab
    assert status_text(state, 80).plain.rstrip().endswith("│ lab ✗12")
    state.update_telemetry({**frozen_telemetry(frames=1)[0], "lab": None})
    assert state.lab is None  # the engine's snapshot has the last word
    state.update_telemetry({**frozen_telemetry(frames=1)[0], "lab": lab("synced")})
    state.connected = False  # what it said may be stale: like the commissioning item
    assert "lab" not in status_text(state, 200).plain


@pytest.mark.parametrize("lang", ["en", "zh"])
def test_every_lab_item_fits_80_columns_on_a_commissioned_real_bench(lang):
    """A lab's benches are real ones: commissioned, any mode, up to 9 open alarms, any
    holder of control, a backlog of thousands: the bar fits 80 cells with the lab item
    whole (its counts too, but for both a backlog and refused rows; ``lab: upgrade`` may
    become ``lab ✗ver``); compacted first, then without the all-is-well items."""
    frame = frozen_telemetry(frames=1)[0]
    labs = [lab("synced"), lab("shipping", 37), lab("unreachable", 1234), lab("refused", 37),
            lab("error", 37), lab("synced", 0, 3), lab("shipping", 37, 3)]
    words = {"en": ("lab ✓", "lab ↑37", "lab ✗1234", "lab: upgrade", "lab !", "lab rej 3",
                    "lab ↑37 rej 3"),
             "zh": ("实验室 ✓", "实验室 ↑37", "实验室 ✗1234", "实验室 需升级", "实验室 异常",
                    "实验室 拒收 3", "实验室 ↑37 拒收 3")}[lang]
    with language(lang):
        for mode, alarms, controller in itertools.product(
                ("manual", "auto", "procedure"), (0, 1, 9), (3, None, 12)):
            for telemetry_lab, word in zip(labs, words, strict=True):
                state = BenchState(connected=True, client_id=3, controller=controller)
                state.update_telemetry({
                    **frame, "mode": mode, "alarms_active": alarms, "lab": telemetry_lab,
                    "run_id": "constant-speed-20261218-064149-ab12",
                    "commissioning": {"state": "passed", "simulated": False}})
                state.status = {"simulated": False}
                text = status_text(state, 80).plain
                assert cell_len(text) <= 80, text
                if word.endswith("✓") and "│ " + word not in text:
                    # synced: an all-is-well item, left out of the tightest bar only
                    assert ("commissioned" if lang == "en" else "已调试") not in text, text
                    continue
                if word in ("lab: upgrade", "实验室 需升级") and "│ " + word not in text:
                    word = "lab ✗ver" if lang == "en" else "实验室 版本"
                if word in ("lab ↑37 rej 3", "实验室 ↑37 拒收 3") and "│ " + word not in text:
                    word = "lab ↑ rej" if lang == "en" else "实验室 ↑ 拒收"  # two counts
                assert text.rstrip().endswith(f"│ {word}"), (word, text)
                assert (bar_style(state, word) == WARN) is (word not in words[:2]), text


@pytest.fixture
def shanghai_time(monkeypatch):
    """This computer's local time is China's (UTC+8) for the test."""
    monkeypatch.setenv("TZ", "Asia/Shanghai")
    time.tzset()
    yield
    monkeypatch.undo()
    time.tzset()


@pytest.mark.parametrize(("lang", "lines"), [
    ("en", ["lab: unreachable, backlog 37, last sync 2025-11-30 22:41:49 UTC, rejected 3",
            "lab: refused (upgrade fertibench), backlog 37, last sync never"]),
    ("zh", ["实验室库：无法连接，积压 37 条，上次同步 2025-11-30 22:41:49 UTC，拒收 3 条",
            "实验室库：拒绝同步（请升级 fertibench），积压 37 条，上次同步 无"]),
])
async def test_monitoring_page_shows_the_lab_under_the_devices(lang, lines, shanghai_time):
    """F4: the lab's state, backlog and last sync in UTC (not this computer's zone, here
    UTC+8, where it is already the next day), whole at 80x24."""
    link = zh_link() if lang == "zh" else FakeLink()
    app = FertibenchApp(link, lang=lang)
    devices = "设备：" if lang == "zh" else "devices: "
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f4")
        await screen_is(pilot, app, MonitoringScreen)
        for telemetry_lab, line in zip((lab("unreachable", 37, 3), {**lab("refused", 37),
                                                                      "last_sync_at": None}),
                                       lines, strict=True):
            link.push({**link.frames[-1], "lab": telemetry_lab})
            await wait_for(pilot, lambda line=line: line in screen_lines(app)[-2],
                           what=lambda: "\n".join(screen_lines(app)[-4:]))
            assert screen_lines(app)[-3].lstrip().startswith(devices)
            assert cut_texts(app.screen) == []
            if lang == "zh":
                assert untranslated(screen_lines(app)[-3:]) == [], screen_lines(app)[-3:]
        link.push({**link.frames[-1], "lab": None})
        await wait_for(pilot, lambda: screen_lines(app)[-2].lstrip().startswith(devices),
                       what=lambda: "\n".join(screen_lines(app)[-4:]))


def test_last_sync_is_utc_labelled_with_the_date_unless_today():
    from datetime import date

    from app.tui.widgets import utc_time_text

    at = "2026-12-18T23:21:30.500+00:00"
    assert utc_time_text(at, date(2026, 12, 18)) == "23:21:30 UTC"
    assert utc_time_text(at, date(2026, 12, 19)) == "2026-12-18 23:21:30 UTC"
    assert utc_time_text("2026-12-19T07:21:30+08:00", date(2026, 12, 18)) == "23:21:30 UTC"
    assert utc_time_text(None) == "never" and utc_time_text("soon") == "soon"


#: The telemetry's lab error (app.lab.pg's message, its code sibling as with_codes sends)
ERROR = {"last_error": "lab-db.example:5432/fertibench_lab is unreachable: connection "
                       "timeout expired after 5 s (is the server running and accepting "
                       "TCP/IP connections?)",
         "last_error_msg": {"t": "{where} is unreachable: {error}",
                            "a": {"where": "lab-db.example:5432/fertibench_lab",
                                  "error": "connection timeout expired after 5 s (is the "
                                           "server running and accepting TCP/IP "
                                           "connections?)"}}}


@pytest.mark.parametrize(("lang", "start"), [
    ("en", "lab error: lab-db.example:5432/fertibench_lab is unreachable: connection"),
    ("zh", "实验室库错误：无法连接 lab-db.example:5432/fertibench_lab：connection")])
async def test_monitoring_page_shows_the_labs_last_error_cut_to_the_width(lang, start):
    """F4 while the lab fails: one more line, the last error in the client's language,
    cut with an ellipsis at 80 columns; today's last sync as a time only; never on the
    status bar."""
    from datetime import UTC, datetime

    link = zh_link() if lang == "zh" else FakeLink()
    app = FertibenchApp(link, lang=lang)
    now = datetime.now(UTC)
    async with app.run_test(size=SIZE) as pilot:
        await pilot.press("f4")
        await screen_is(pilot, app, MonitoringScreen)
        failing = {**lab("unreachable", 37), "last_sync_at": now.isoformat(), **ERROR}
        link.push({**link.frames[-1], "lab": failing})
        await wait_for(pilot, lambda: start in screen_lines(app)[-2],
                       what=lambda: "\n".join(screen_lines(app)[-5:]))
        lines = screen_lines(app)
        error = lines[-2].strip()
        assert error.endswith("…") and cell_len(lines[-2].rstrip()) <= SIZE[0]
        assert error.startswith(start)
        assert f"{now:%H:%M:%S} UTC" in lines[-3] or f"{now:%H:%M}" in lines[-3]
        assert f"{now:%Y-%m-%d}" not in lines[-3]
        assert "error" not in lines[0] and "错误" not in lines[0]  # the status bar
        assert cut_texts(app.screen) == []
        if lang == "zh":
            # the server's address and own words (psycopg's, English) are the only Latin ones
            assert untranslated(lines[-4:-2] + [lines[-2].split(" lab-db")[0]]) == []
        link.push({**link.frames[-1], "lab": {**failing, "state": "synced",
                                              "last_error": None, "last_error_msg": None}})
        await wait_for(pilot, lambda: "unreachable" not in " ".join(screen_lines(app)[-3:])
                       and "无法连接" not in " ".join(screen_lines(app)[-3:]),
                       what=lambda: "\n".join(screen_lines(app)[-5:]))
        assert not any(start in line for line in screen_lines(app))


def test_monitoring_lateness_formats_p50_p99_and_max_alike():
    """``0.0/0.2/0 ms`` showed a max below the p99: the three to 0.1 ms."""
    from app.tui.screens.monitoring import value_rows

    state = BenchState(telemetry={"lateness_ms": {"p50": 0.04, "p99": 0.21, "max": 0.43}})
    assert dict(value_rows(state))["Lateness p50/99/max"] == "0.0/0.2/0.4 ms"
    with language("zh"):
        assert "0.0/0.2/0.4 ms" in dict(value_rows(state)).values()


@pytest.mark.parametrize(("age_s", "en", "zh"), [
    (45.2, "lab ✗37 45s", "实验室 ✗37 45秒"),
    (750.0, "lab ✗37 12min", "实验室 ✗37 12分"),
    (5 * 3600.0, "lab ✗37 5h", "实验室 ✗37 5时"),
    (3 * 86400.0 + 5, "lab ✗37 3d", "实验室 ✗37 3天"),
])
def test_a_failing_lab_shows_how_long_since_its_last_sync(age_s, en, zh):
    """Issue 17: the bar shows the backlog and the last sync: while the lab fails, the
    time since the last sync (the engine's telemetry gives its age); left out with the
    counts when the bar has no room, and never shown while the lab works."""
    from app.tui.widgets import lab_part

    down = {**lab("unreachable", 37), "last_sync_age_s": age_s}
    assert lab_part(down) == (en, WARN)
    assert lab_part(down, numbers=False) == ("lab ✗", WARN)
    assert lab_part({**lab("synced"), "last_sync_age_s": age_s})[0] == "lab ✓"
    with language("zh"):
        assert lab_part(down)[0] == zh
        assert not untranslated([zh])


def test_the_engine_gives_the_age_of_the_last_sync_only_while_the_lab_fails():
    from datetime import UTC, datetime, timedelta

    from app.engine.snapshots import lab_telemetry

    class Engine:
        def __init__(self, status):
            self.lab_status = lambda: status

    ago = (datetime.now(UTC) - timedelta(seconds=90)).isoformat(timespec="milliseconds")
    down = {"state": "unreachable", "backlog": 3, "rejected": 0, "last_sync_at": ago,
            "last_error": "x"}
    age = lab_telemetry(Engine(down))["last_sync_age_s"]
    assert 90 <= age < 100
    assert lab_telemetry(Engine({**down, "state": "synced"}))["last_sync_age_s"] is None
    assert lab_telemetry(Engine({**down, "last_sync_at": None}))["last_sync_age_s"] is None
