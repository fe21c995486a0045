"""The CLI's error messages follow the language (issue 16): ``--help`` may stay English,
but a bad input is refused in Chinese under ``--lang zh`` (anywhere on the line), under a
``zh_CN`` locale, or under the config's ``[ui] language = "zh"``: one line on stderr
naming the field or option and what it allows, exit code 2; ``--lang en`` keeps the
English (the existing tests' texts).

None of these tests starts an engine: each input is refused before one would be.
"""

from __future__ import annotations

import argparse
import tempfile

import pytest

from app.cli import _ARGPARSE_ERRORS, _argparse_message, main
from app.config import load, loads
from app.i18n import language, render
from control.text import Msg


@pytest.fixture
def env(tmp_path, monkeypatch):
    """Private data and runtime directories, and an English environment (the tests that
    want another locale set it)."""
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", tempfile.mkdtemp(prefix="fb-", dir="/tmp"))
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(tmp_path / "data"))
    for name in ("LC_ALL", "LC_MESSAGES"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("LANG", "C.UTF-8")
    return tmp_path


def _refused(capsys, argv: list[str]) -> str:
    """The one stderr line of a refused command line (exit code 2, nothing on stdout)."""
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.endswith("\n") and err.count("\n") == 1, err
    assert "Traceback" not in err
    return err.rstrip("\n")


def _config(path, text: str) -> str:
    path.write_text(text, encoding="utf-8")
    return str(path)


KP_ZH = "fertibench status：错误：controller.kp: 必须在 [0, 100] 范围内，实际为 -1.0"
KP_EN = "fertibench status: error: controller.kp: must be within [0, 100], got -1.0"
HORIZON_ZH = ("fertibench simulate：错误：--horizon-s 必须在 (0, 3600] s 范围内，实际为 '1e12'"
              "（参见 fertibench simulate --help）")
HORIZON_EN = ("fertibench simulate: error: --horizon-s must be within (0, 3600] s, got '1e12' "
              "(see fertibench simulate --help)")


def test_config_value_out_of_range_in_chinese_and_english(env, capsys):
    path = _config(env / "bad.toml", "[controller]\nkp = -1\n")
    assert _refused(capsys, ["--lang", "zh", "status", "--config", path]) == KP_ZH
    assert _refused(capsys, ["--lang", "en", "status", "--config", path]) == KP_EN


def test_device_settings_error_keeps_its_code_under_the_dotted_key(env, capsys):
    # DeviceConfigError -> ConfigError: the driver's own message, nested, rendered in zh
    path = _config(env / "wd.toml", "[devices.plc]\nwatchdog_ms = 5\n")
    assert _refused(capsys, ["--lang", "zh", "status", "--config", path]) == (
        "fertibench status：错误：devices.plc.watchdog_ms: 必须是 [50, 2000] ms 范围内的整数，"
        "实际为 5")
    assert _refused(capsys, ["status", "--config", path]) == (
        "fertibench status: error: devices.plc.watchdog_ms: must be an integer in "
        "[50, 2000] ms, got 5")


def test_config_messages_render_in_the_language_of_the_reader():
    # the ConfigError's Msg is rendered by whoever reads it (an engine client in zh)
    with pytest.raises(ValueError) as caught:
        loads("[machine]\ngate_mm = 500\n")
    assert str(caught.value) == "machine.gate_mm: must be within [1, 100] mm, got 500.0"
    with language("zh"):
        assert render(caught.value) == "machine.gate_mm: 必须在 [1, 100] mm 范围内，实际为 500.0"


def test_bad_cli_number_in_chinese_and_english(env, capsys):
    line = ["simulate", "--target", "100", "--horizon-s", "1e12"]
    assert _refused(capsys, ["--lang", "zh", *line]) == HORIZON_ZH
    assert _refused(capsys, ["--lang", "en", *line]) == HORIZON_EN
    assert _refused(capsys, line) == HORIZON_EN


def test_bad_whole_number_in_chinese(env, capsys):
    assert _refused(capsys, ["--lang", "zh", "history", "--limit", "0"]) == (
        "fertibench history：错误：--limit 必须是 [1, 100000] 范围内的整数，实际为 0")
    assert _refused(capsys, ["--lang", "zh", "tune", "--method", "pso", "--seed", "-1"]) == (
        "fertibench tune：错误：--seed 必须是 [0, 4294967295] 范围内的整数，实际为 '-1'"
        "（参见 fertibench tune --help）")


def test_lang_after_the_subcommand(env, capsys):
    line = ["simulate", "--target", "100", "--horizon-s", "1e12"]
    assert _refused(capsys, [*line, "--lang", "zh"]) == HORIZON_ZH
    assert _refused(capsys, [*line, "--lang=zh"]) == HORIZON_ZH


def test_unknown_lang_names_lang_and_the_choices(env, capsys, monkeypatch):
    assert _refused(capsys, ["--lang", "xx", "simulate"]) == (
        "fertibench: error: --lang must be one of en, zh, got 'xx'")
    # said in the language the user would get otherwise: the environment's ...
    monkeypatch.setenv("LANG", "zh_CN.UTF-8")
    assert _refused(capsys, ["--lang", "xx", "simulate"]) == (
        "fertibench：错误：--lang 必须是 en, zh 之一，实际为 'xx'")
    # ... or another --lang on the line
    monkeypatch.setenv("LANG", "C.UTF-8")
    assert _refused(capsys, ["--lang", "zh", "simulate", "--lang", "xx"]) == (
        "fertibench：错误：--lang 必须是 en, zh 之一，实际为 'xx'")
    assert _refused(capsys, ["--lang", "zh", "simulate", "--lang"]) == (
        "fertibench：错误：--lang 需要一个值：en, zh")


def test_argparse_required_argument_in_chinese_and_english(env, capsys):
    assert _refused(capsys, ["--lang", "zh", "simulate"]) == (
        "fertibench simulate：错误：缺少必需的参数：--target（参见 fertibench simulate --help）")
    assert _refused(capsys, ["--lang", "en", "simulate"]) == (
        "fertibench simulate: error: the following arguments are required: --target "
        "(see fertibench simulate --help)")


def test_argparse_other_errors_in_chinese(env, capsys):
    assert _refused(capsys, ["--lang", "zh", "simulate", "--target", "100", "--horizon-s"]) == (
        "fertibench simulate：错误：参数 --horizon-s：需要一个值（参见 fertibench simulate --help）")
    assert _refused(capsys, ["--lang", "zh", "simulate", "--target", "100", "--bogus"]) == (
        "fertibench：错误：无法识别的参数：--bogus（参见 fertibench --help）")
    err = _refused(capsys, ["--lang", "zh", "nosuch"])
    assert err.startswith("fertibench：错误：参数 COMMAND：无效的选项 'nosuch'（可选：'attach', ")
    assert err.endswith("'tune'）（参见 fertibench --help）")
    assert _refused(capsys, ["--lang", "zh", "--time-scale", "99"]) == (
        "fertibench：错误：--time-scale 必须是 'max' 或 [0.1, 10] 范围内的数值（实时的倍数），"
        "实际为 '99'（参见 fertibench --help）")


def test_environment_locale_gives_chinese(env, capsys, monkeypatch):
    monkeypatch.setenv("LANG", "zh_CN.UTF-8")
    line = ["simulate", "--target", "100", "--horizon-s", "1e12"]
    assert _refused(capsys, line) == HORIZON_ZH
    assert _refused(capsys, ["--lang", "en", *line]) == HORIZON_EN  # --lang wins


def test_config_ui_language_gives_chinese_and_lang_en_overrides_it(env, capsys):
    path = _config(env / "zh.toml", '[ui]\nlanguage = "zh"\n[controller]\nkp = -1\n')
    assert _refused(capsys, ["status", "--config", path]) == KP_ZH
    assert _refused(capsys, ["--lang", "en", "status", "--config", path]) == KP_EN
    # the config's language holds for the parse errors before its load too
    assert _refused(capsys, ["simulate", "--config", path, "--target", "100",
                             "--horizon-s", "1e12"]) == HORIZON_ZH


@pytest.mark.parametrize("argv", [
    ["--a", "x"], ["--c", "z"], ["--a"], [], ["p", "--zz", "1"], ["p", "--a", "1", "--b", "2"],
    ["p", "--ab", "1"],
])
def test_argparse_english_is_rendered_unchanged(argv):
    """Each template of _ARGPARSE_ERRORS renders argparse's own English exactly (the
    English line is argparse's); the message matched one of them."""
    parser = argparse.ArgumentParser(prog="x", exit_on_error=False)
    parser.add_argument("--a", type=int)
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--abc")
    group.add_argument("--b")
    parser.add_argument("--abd")
    parser.add_argument("--c", choices=["a", "b"])
    parser.add_argument("p")
    messages = []
    parser.error = messages.append  # type: ignore[method-assign]
    try:
        parser.parse_args(["--abc", "1", *argv] if "--b" in argv else argv)
    except argparse.ArgumentError as exc:
        messages.append(str(exc))
    assert messages
    message = messages[0]
    assert any(p.fullmatch(message) for p, _t in _ARGPARSE_ERRORS), message
    assert _argparse_message(message) == message
    with language("zh"):
        assert _argparse_message(message) != message


def test_msg_args_render_nested_in_the_same_language():
    inner = Msg("{name} must be within {range}, got {value!r}", name="", range="[0, 1]",
                value=2)
    outer = Msg("{key}:{detail}", key="ui.x", detail=inner)
    assert outer == "ui.x: must be within [0, 1], got 2"
    with language("zh"):
        assert render(outer) == "ui.x: 必须在 [0, 1] 范围内，实际为 2"


def test_config_load_unreadable_file_in_chinese(env):
    with pytest.raises(ValueError) as caught:
        load(env / "missing.toml")
    with language("zh"):
        assert render(caught.value) == (
            f"config：无法读取 {env / 'missing.toml'}：No such file or directory")


def test_status_and_stop_engine_report_in_the_chosen_language(env, capsys):
    """The lines a technician reads from ``status`` and ``stop-engine`` (no engine
    running here) follow --lang; English is unchanged."""
    assert main(["--lang", "zh", "status"]) == 0
    assert capsys.readouterr().out.startswith("试验台 'default' 没有运行中的引擎（套接字 ")
    assert main(["status"]) == 0
    assert capsys.readouterr().out.startswith("no engine running for bench 'default' (socket ")
    assert main(["stop-engine", "--lang", "zh"]) == 0
    assert capsys.readouterr().out == "试验台 'default' 没有运行中的引擎\n"
