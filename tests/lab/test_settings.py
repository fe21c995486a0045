"""The ``[lab]`` section: strict, bounded, no password in the config; the password from a
private file or the environment; where a result is replicated is not part of its
config hash."""

from __future__ import annotations

import pytest

from app import config as config_mod
from app.config import ConfigError
from app.lab.settings import LabSection, password, url_without_secrets

URL = "postgresql://fertibench@lab.example:5433/lab"


def _lab(body: str):
    return config_mod.loads(f"[lab]\n{body}\n").lab


@pytest.mark.parametrize(("body", "message"), [
    ('database_url = "postgresql://u:pw@h/db"',
     "lab.database_url: must not hold the password"),
    ('database_url = "postgresql://u@h/db?password=pw"',
     "lab.database_url: must not hold the password"),
    ('database_url = "mysql://u@h/db"', "lab.database_url: must start with postgresql://"),
    ('database_url = "postgresql://u@h"', "lab.database_url: must name the database"),
    ('database_url = "postgresql://u@h:99999/db"', "lab.database_url: is not a valid URL"),
    ('password_file = "/x"', "lab.password_file: is set but database_url is empty"),
    ("sync_interval_s = 0", "lab.sync_interval_s: must be within [0.1, 600] s, got 0"),
    ("sync_interval_s = nan", "lab.sync_interval_s: must be a finite number"),
    ("batch_size = 10001", "lab.batch_size: must be within [1, 10000], got 10001"),
    ('database_url = "postgresql://u@/db?host=/run&port=abc"',
     "lab.database_url: must give its port as a whole number within [1, 65535], got 'abc'"),
    ("batch_size = 1.5", "lab.batch_size: must be a whole number"),
    ("connect_timeout_s = 0.5", "lab.connect_timeout_s: must be within [1, 120] s"),
    ("retry_max_s = 1e9", "lab.retry_max_s: must be within [1, 3600] s"),
    ("pasword = 1", "lab.pasword: unknown key"),
])
def test_bad_lab_settings_are_refused_by_name(body, message):
    with pytest.raises(ConfigError) as err:
        _lab(body)
    assert str(err.value).startswith(message), str(err.value)


def test_a_lab_is_configured_by_its_url_and_not_part_of_the_config_hash():
    assert not config_mod.Config().lab.configured
    lab = _lab(f'database_url = "{URL}"\nbatch_size = 50')
    assert lab.configured and lab.batch_size == 50
    with_lab = config_mod.loads(f'[lab]\ndatabase_url = "{URL}"\n')
    assert with_lab.hash == config_mod.Config().hash
    assert url_without_secrets(URL) == "lab.example:5433/lab"
    assert url_without_secrets("postgresql://u@/lab?host=/run/pg") == "/run/pg/lab"
    assert url_without_secrets("postgresql://u@/lab?host=/run/pg&port=5999") == \
        "/run/pg:5999/lab"


def test_the_password_comes_from_a_private_file_else_the_environment(tmp_path):
    secret = tmp_path / "lab.pw"
    secret.write_text("s3cret\nignored\n")
    secret.chmod(0o600)
    lab = LabSection(database_url=URL, password_file=str(secret))
    assert password(lab, {}) == "s3cret"
    assert password(LabSection(database_url=URL), {"FERTIBENCH_LAB_PASSWORD": "env"}) == "env"
    assert password(LabSection(database_url=URL), {}) is None  # libpq's own ways
    secret.chmod(0o644)
    with pytest.raises(ValueError, match="lab.password_file: .* is readable by others "
                                         r"\(mode 644\); chmod 600 it"):
        password(lab, {})
    secret.chmod(0o600)
    secret.write_text("")
    with pytest.raises(ValueError, match="is empty"):
        password(lab, {})
    with pytest.raises(ValueError, match="lab.password_file: cannot read"):
        password(LabSection(database_url=URL, password_file=str(tmp_path / "no")), {})


def test_the_password_never_appears_in_what_a_failed_sync_prints(tmp_path, monkeypatch,
                                                                  capsys):
    from app.cli import main

    secret = tmp_path / "lab.pw"
    secret.write_text("Very-Secret-9\n")
    secret.chmod(0o600)
    cfg = tmp_path / "bench.toml"
    cfg.write_text('[lab]\ndatabase_url = "postgresql://fb@/lab?host=/nonexistent&port=5999"\n'
                   f'password_file = "{secret}"\nconnect_timeout_s = 1\n')
    monkeypatch.setenv("FERTIBENCH_DATA_DIR", str(tmp_path / "data"))
    from app.engine.store import Store

    Store(tmp_path / "data" / "fertibench.sqlite").close()
    assert main(["lab", "sync", "--config", str(cfg)]) == 2
    out = capsys.readouterr()
    assert "/nonexistent:5999/lab is unreachable" in out.err
    assert "Very-Secret-9" not in out.err + out.out
