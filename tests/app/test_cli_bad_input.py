"""Every bad command-line input is refused (issue 11): one line on stderr naming the
option or field and what it allows, exit code 2, no traceback, no engine started and
nothing stored.

None of these tests starts an engine: each input is refused before one would be.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import tempfile
from types import SimpleNamespace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.cli import main
from app.commands import _args
from app.commands.procedure import (
    MAX_WEIGHT_G,
    Responder,
    parse_weights,
    read_weights,
)
from app.config import MAX_INPUT_BYTES
from app.engine.paths import read_running

FAST = settings(max_examples=60, deadline=None)


@pytest.fixture
def env(tmp_path, monkeypatch):
    """Data and runtime directories of their own (the runtime one short and private)."""
    run = tempfile.mkdtemp(prefix="fb-", dir="/tmp")
    monkeypatch.setenv("FERTIBENCH_RUNTIME_DIR", run)
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(tmp_path / "data"))
    yield tmp_path
    assert read_running("default") is None  # nothing here may start an engine
    shutil.rmtree(run, ignore_errors=True)


def one_line_error(capsys, *argv: str) -> str:
    """Run the CLI; assert exit code 2 and exactly one line on stderr; return it."""
    code = main(list(argv))
    out = capsys.readouterr()
    assert code == 2, out
    lines = out.err.strip().splitlines()
    assert len(lines) == 1, out.err
    assert "Traceback" not in out.err
    return lines[0]


# ----------------------------------------------------------------------- 1. config files
def test_config_that_is_not_a_regular_file_is_refused_at_once(capsys, tmp_path):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)  # no writer: a blocking open would hang
    for path in ("/dev/zero", str(fifo), str(tmp_path)):
        line = one_line_error(capsys, "probe", "--config", path)
        assert line == f"fertibench probe: error: config: {path} is not a regular file"


def test_config_larger_than_one_mib_is_refused(capsys, tmp_path):
    big = tmp_path / "big.toml"
    big.write_text("#" * MAX_INPUT_BYTES + "\n")
    line = one_line_error(capsys, "probe", "--config", str(big))
    assert line == (f"fertibench probe: error: config: {big} is larger than 1024 KiB "
                    f"({MAX_INPUT_BYTES + 1} bytes)")


def test_config_not_utf8_is_refused_and_a_bom_is_accepted(capsys, tmp_path):
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"[bench]\nname = \"\xff\"\n")
    line = one_line_error(capsys, "status", "--config", str(binary))
    assert line.endswith(f"config: {binary} is not UTF-8 text (byte 0xff at offset 16)")
    from app.config import load

    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf[bench]\nname = \"rig-2\"\n")
    assert load(bom).bench.name == "rig-2"


def test_schedule_file_is_bounded_too(capsys):
    line = one_line_error(capsys, "simulate", "--target", "35", "--schedule", "/dev/zero")
    assert line == "fertibench simulate: error: --schedule: /dev/zero is not a regular file"


# ---------------------------------------------------------- 2. simulate / tune numbers
@pytest.mark.parametrize(("argv", "message"), [
    (["simulate", "--rig", "liquid", "--target", "0.5", "--horizon-s", "1e12"],
     "--horizon-s must be within (0, 3600] s, got '1e12'"),
    (["simulate", "--rig", "liquid", "--target", "0.5", "--sample-time-s", "1e-9"],
     "--sample-time-s must be within [0.01, 1] s, got '1e-9'"),
    (["simulate", "--target", "1e308"], "--target must be within (0, 10000], got '1e308'"),
    (["simulate", "--target", "nan"], "--target must be within (0, 10000], got 'nan'"),
    (["simulate", "--target", "50", "--controller", "pid", "--kp", "1e308"],
     "--kp must be within [0, 100], got '1e308'"),
    (["simulate", "--target", "50", "--plant-lag", "inf"],
     "--plant-lag must be within [0.2, 5], got 'inf'"),
    (["tune", "--seed", "1", "--method", "ga", "--population", "1e9"],
     "--population must be a whole number within [2, 100000], got '1e9'"),
    (["tune", "--seed", "99999999999", "--method", "ga"],
     "--seed must be a whole number within [0, 4294967295], got '99999999999'"),
    (["tune", "--seed", "1", "--method", "ga", "--horizon-s=-inf"],
     "--horizon-s must be within (0, 3600] s, got '-inf'"),
    (["compare", "--seed", "-3"], "--seed must be a whole number within [0, 4294967295]"),
    (["schedule", "show", "99999999999999999999"],
     "version must be a whole number within [1, 2147483647]"),
    (["history", "--limit", "99999999999999999999"],
     "--limit must be a whole number within [1, 100000]"),
])
def test_numeric_options_are_finite_and_bounded(capsys, env, argv, message):
    line = one_line_error(capsys, *argv)
    assert line.startswith(f"fertibench {argv[0]}: error: {message}"), line


# ------------------------------------------------------------------ 3. --time-scale
@pytest.mark.parametrize("argv", [
    ["run", "--mode", "manual", "--rate-kg-h", "100", "--duration-s", "10"],
    ["engine"],
    ["procedure", "calibrate-speed"],
    [],
])
@pytest.mark.parametrize("scale", ["0", "1e9", "-2", "nan", "fast", "0.05", "10.5", "101"])
def test_time_scale_is_bounded_everywhere(capsys, env, argv, scale):
    argv = ["--time-scale", scale] if not argv else [*argv, "--time-scale", scale]
    line = one_line_error(capsys, *argv)
    assert f"--time-scale must be 'max' or a number within [0.1, 10] (times real time), " \
        f"got '{scale}'" in line


@pytest.mark.parametrize(("text", "expected"), [
    ("max", "max"), (" MAX ", "max"), ("0.1", 0.1), ("2", 2.0), ("10", 10.0)])
def test_time_scale_type_accepts_the_range_and_max(text, expected):
    assert _args.time_scale(text) == expected


# ------------------------------------------------------------------ 4. --duration-s
@pytest.mark.parametrize("duration", ["inf", "nan", "0", "-1", "604801", "1e308"])
def test_run_duration_is_finite_and_at_most_a_week(capsys, env, duration):
    line = one_line_error(capsys, "run", "--mode", "manual", "--rate-kg-h", "100",
                          "--duration-s", duration)
    assert line.startswith(f"fertibench run: error: --duration-s must be within "
                           f"(0, 604800] s, got '{duration}'")


@pytest.mark.parametrize(("flag", "value", "allowed"), [
    ("--rate-kg-h", "nan", "[0, 10000] kg/h"), ("--voltage-v", "11", "[0, 10] V"),
    ("--rate-kg-ha", "inf", "[0, 5000] kg/ha"), ("--speed-kmh", "-1", "[0, 30] km/h")])
def test_run_targets_are_refused_before_reaching_the_engine(capsys, env, flag, value,
                                                             allowed):
    mode = "auto" if flag in ("--rate-kg-ha", "--speed-kmh") else "manual"
    line = one_line_error(capsys, "run", "--mode", mode, flag, value, "--duration-s", "5")
    assert f"{flag} must be within {allowed}, got '{value}'" in line


# ------------------------------------------------------------------ 5. --resume
def test_resume_of_an_unknown_run_names_the_option(capsys, env):
    line = one_line_error(capsys, "procedure", "calibrate-speed", "--resume", "no-such-run")
    assert line == ("fertibench procedure: error: --resume: unknown run id 'no-such-run' "
                    "(fertibench history lists the runs)")


def test_options_with_nan_or_bad_json_are_refused_by_name(capsys, env):
    line = one_line_error(capsys, "procedure", "constant-speed", "--options",
                          '{"catch_s": NaN}')
    assert line == "fertibench procedure: error: --options: catch_s must be a finite number, " \
        "got nan"
    line = one_line_error(capsys, "procedure", "constant-speed", "--options",
                          '{"speeds_kmh": [1, 1e999]}')
    assert line.endswith("--options: speeds_kmh[1] must be a finite number, got inf")
    line = one_line_error(capsys, "procedure", "constant-speed", "--options", "{catch_s: 5}")
    assert line.endswith("--options: not valid JSON (Expecting property name enclosed in "
                         "double quotes at column 2)")
    line = one_line_error(capsys, "procedure", "constant-speed", "--options",
                          '{"catch_s": 0.5}')
    assert "options.catch_s: must be within [1, 3600] s, got 0.5" in line


# ------------------------------------------------------------------ 6. weights files
@pytest.mark.parametrize(("text", "message"), [
    ("weighed_g\n60,5\n", "line 2: '60,5' is not a number (use a decimal point)"),
    ('weighed_g\n"60,5"\n', "line 2: '60,5' is not a number (use a decimal point)"),
    ("point_key,repetition,weighed_g\nk,1,60,5\n",
     "line 2: '60,5' is not a number (use a decimal point)"),
    ("weighed_g\n1,234\n", "line 2: '1,234' is not a number (use a decimal point)"),
    ("weighed_g\n\n250\ninf\n",
     "line 4: weighed_g must be a number within (0, 100000] g, got 'inf'"),
    ("weighed_g\n1e308\n", "line 2: weighed_g must be a number within (0, 100000] g, "
                           "got '1e308'"),
    ("weighed_g\nnan\n", "line 2: weighed_g must be a number within (0, 100000] g, got 'nan'"),
    ("point_key,repetition,weighed_g\nk,two,60\n",
     "line 2: repetition must be a whole number within [1, 100], got 'two'"),
    ("weighed_g,mass\n1,2\n", "line 1: column 'mass' is unknown or repeated"),
    ("point_key,weighed_g\nk\n", "line 2: 1 field(s), the header has 2 (point_key,weighed_g)"),
    ("", "empty; it needs a header with a weighed_g column"),
])
def test_bad_weights_lines_are_named(text, message):
    with pytest.raises(ValueError) as info:
        parse_weights(text)
    assert str(info.value).startswith(f"--weights: {message}"), info.value


def test_weights_file_with_a_bom_and_decimal_points_is_read(tmp_path):
    path = tmp_path / "w.csv"
    path.write_bytes(b"\xef\xbb\xbfpoint_key,repetition,weighed_g\r\nk1,1,60.5\r\n\r\n,,240\r\n")
    assert read_weights(str(path)) == [
        {"point_key": "k1", "repetition": 1, "weighed_g": 60.5, "line": 2},
        {"point_key": None, "repetition": None, "weighed_g": 240.0, "line": 4}]


def test_weights_cli_error_is_one_line_naming_the_file(capsys, env, tmp_path):
    path = tmp_path / "w.csv"
    path.write_text("weighed_g\n60,5\n")
    line = one_line_error(capsys, "procedure", "constant-speed", "--weights", str(path))
    assert line == (f"fertibench procedure: error: --weights {path}: line 2: '60,5' is not a "
                    "number (use a decimal point)")


def _request(expected_g: float | None) -> dict:
    return {"accepts": ["weight"], "prompt": "type the catch mass", "required": True,
            "point_key": "cs:v3:q1110", "repetition": 1, "expected_g": expected_g,
            "proposed": None}


def _responder(mass: float, *, allow: bool = False) -> Responder:
    args = SimpleNamespace(allow_implausible=allow, override_reason=None, activate=False,
                           yes=True)
    return Responder(args, [{"point_key": None, "repetition": None, "weighed_g": mass,
                             "line": 2}])


def test_implausible_file_weight_is_refused_naming_the_point_and_range():
    r = _responder(3000.0)
    assert r.answer(_request(240.0)) is None  # nothing sent: nothing stored
    assert r.refused
    assert r.problem == ("--weights line 2: point cs:v3:q1110 repetition 1: weighed_g 3000 g "
                         "is outside [0, 1200] g (5 x the expected 240 g); correct the file or "
                         "give --allow-implausible")


@pytest.mark.parametrize(("mass", "allow", "sent"), [
    (1200.0, False, True),  # exactly 5 x: the procedure's own +-50 % check confirms it
    (1200.5, False, False),
    (3000.0, True, True),  # the documented override
])
def test_plausibility_bound_and_its_override(mass, allow, sent):
    r = _responder(mass, allow=allow)
    reply = r.answer(_request(240.0))
    assert (reply == ("weight", {"value": mass, "unit": "g", "point_key": "cs:v3:q1110",
                                 "repetition": 1})) is sent
    assert r.refused is not sent


def test_weight_without_an_expected_mass_is_only_range_checked():
    assert _responder(3000.0).answer(_request(None))[1]["value"] == 3000.0


# ------------------------------------------------------------------ property tests
@FAST
@given(st.floats(allow_nan=True, allow_infinity=True) | st.integers(-10**20, 10**20)
       | st.text(max_size=12))
def test_number_type_returns_only_finite_values_inside_its_range(value):
    parse = _args.number(0.0, 3600.0, "s", lo_open=True)
    text = value if isinstance(value, str) else repr(value)
    try:
        x = parse(text)
    except argparse.ArgumentTypeError as exc:
        assert str(exc) == f"must be within (0, 3600] s, got {text!r}"
        return
    assert math.isfinite(x) and 0.0 < x <= 3600.0 and x == float(text)


@FAST
@given(st.integers(-10**20, 10**20) | st.text(max_size=12) | st.floats())
def test_whole_type_returns_only_integers_inside_its_range(value):
    parse = _args.whole(1, 100)
    text = value if isinstance(value, str) else repr(value)
    try:
        n = parse(text)
    except argparse.ArgumentTypeError as exc:
        assert str(exc) == f"must be a whole number within [1, 100], got {text!r}"
        return
    assert isinstance(n, int) and 1 <= n <= 100


@FAST
@given(st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8))
def test_time_scale_type_is_max_or_inside_its_range(value):
    text = value if isinstance(value, str) else repr(value)
    try:
        x = _args.time_scale(text)
    except argparse.ArgumentTypeError as exc:
        assert str(exc).startswith("must be 'max' or a number within [0.1, 10]")
        return
    assert x == "max" or (math.isfinite(x) and 0.1 <= x <= 10.0)


@FAST
@given(st.lists(st.floats(min_value=1e-3, max_value=MAX_WEIGHT_G), min_size=1, max_size=8))
def test_weights_round_trip_exactly(masses):
    text = "weighed_g\n" + "".join(f"{m!r}\n" for m in masses)
    assert [w["weighed_g"] for w in parse_weights(text)] == masses


@FAST
@given(st.integers(0, 99999), st.integers(1, 999))
def test_a_decimal_comma_is_never_read_as_another_number(whole, fraction):
    for header in ("weighed_g", "point_key,repetition,weighed_g"):
        prefix = "" if header == "weighed_g" else "k,1,"
        with pytest.raises(ValueError, match=r"line 2: '\d+,\d+' is not a number \(use a "
                                             r"decimal point\)"):
            parse_weights(f"{header}\n{prefix}{whole},{fraction}\n")


@FAST
@given(st.text(alphabet="weighd_g,.0123456789-+einfa\n\"\ufeff ", max_size=40))
def test_weights_parser_refuses_by_line_or_returns_valid_weights(text):
    try:
        rows = parse_weights(text)
    except ValueError as exc:
        assert str(exc).startswith("--weights: ") and "\n" not in str(exc)
        return
    lines = text.removeprefix("\ufeff").splitlines()
    for row in rows:
        assert 0.0 < row["weighed_g"] <= MAX_WEIGHT_G and math.isfinite(row["weighed_g"])
        assert 2 <= row["line"] <= len(lines) and lines[row["line"] - 1].strip()
