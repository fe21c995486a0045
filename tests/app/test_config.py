"""Config files are read strictly: unknown keys, wrong types, out-of-range values."""

import dataclasses
import math
import typing

import pytest
import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from app.config import Config, ConfigError, load, loads


def test_embedded_default_needs_no_file():
    cfg = load(None)
    assert cfg == Config()
    assert cfg.bench.rig == "granular" and cfg.bench.simulated
    assert len(cfg.hash) == 12


def test_values_are_read_and_hash_changes():
    cfg = loads('[machine]\ngate_mm = 20\n[controller]\nkp = 0.4\nkind = "segmented"\n'
                'schedule_preset = "paper-table2"\n')
    assert cfg.machine.gate_mm == 20.0 and cfg.controller.kp == 0.4
    assert cfg.hash != Config().hash


@pytest.mark.parametrize(("text", "message"), [
    ("[machine]\ngate = 10\n", r"machine\.gate: unknown key; allowed keys here: motors"),
    ("[colour]\n", r"colour: unknown key"),
    ("[controller]\nkp = -1\n", r"controller\.kp: must be within \[0, 100\], got -1"),
    ("[controller]\nkind = \"fuzzy\"\n", r"controller\.kind: must be one of 'default', 'predictive'"),
    ("[controller]\nkind = \"segmented\"\n",
     r"controller\.schedule_file: must name a schedule for kind 'segmented'"),
    ("[controller]\nkind = \"predictive\"\nside = \"plc\"\n",
     r"controller\.side: must be 'pc' for kind 'predictive'"),
    ("[simulator]\ndead_zone_v = 2\n", r"simulator\.dead_zone_v: must be within \[-1, 1\] V"),
    ("[simulator]\nedge_jitter = -0.1\n", r"simulator\.edge_jitter: must be within \[0, 0\.1\]"),
    ("[machine]\nmotors = 2.5\n", r"machine\.motors: must be a whole number, got 2.5"),
    ("[bench]\nsimulated = \"yes\"\n", r"bench\.simulated: must be true or false"),
    ("[machine]\ngate_mm = 500\n", r"machine\.gate_mm: must be within \[1, 100\] mm, got 500"),
    ("machine = 3\n", r"machine: must be a table"),
    ("[bench\n", r"not valid TOML"),
])
def test_errors_name_the_key_and_the_allowed_values(text, message):
    with pytest.raises(ConfigError, match=message):
        loads(text)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load(tmp_path / "nope.toml")


# ------------------------------------------------------------------ numbers (issue 11)
def _numeric_fields() -> list[tuple[str, str, type]]:
    sections = typing.get_type_hints(Config)
    out = []
    for section in ("machine", "controller", "calibration", "alarms", "simulator"):
        hints = typing.get_type_hints(sections[section])
        out += [(section, f.name, hints[f.name]) for f in dataclasses.fields(sections[section])
                if hints[f.name] in (int, float)]
    return out


NUMERIC_FIELDS = _numeric_fields()


def test_every_numeric_field_is_covered():
    # machine 8, controller 6, calibration 7, alarms 6, simulator 18 (plc_program_version)
    assert len(NUMERIC_FIELDS) == 45
    assert ("calibration", "intercept_rpm", float) in NUMERIC_FIELDS


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(NUMERIC_FIELDS),
       st.floats(allow_nan=True, allow_infinity=True) | st.integers(-10**12, 10**12))
def test_config_numbers_are_finite_and_in_range_or_refused_by_name(field, value):
    section, key, tp = field
    try:
        cfg = loads(tomli_w.dumps({section: {key: value}}))
    except ConfigError as exc:
        message = str(exc)
        assert message.startswith(f"{section}.{key}: must be ") and "\n" not in message
        return
    got = getattr(getattr(cfg, section), key)
    assert math.isfinite(got) and got == value and type(got) is tp


@pytest.mark.parametrize(("key", "value"), [
    ("calibration.intercept_rpm", "nan"), ("calibration.c0_g_min", "inf"),
    ("machine.gate_mm", "-inf"), ("calibration.cn_g_min_per_rpm", "1e308")])
def test_non_finite_and_huge_numbers_name_the_key(key, value):
    section, name = key.split(".")
    with pytest.raises(ConfigError, match=rf"^{section}\.{name}: must be (a finite number|"
                                          r"within \[)"):
        loads(f"[{section}]\n{name} = {value}\n")
