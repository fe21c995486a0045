"""Config files are read strictly: unknown keys, wrong types, out-of-range values."""

import pytest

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
