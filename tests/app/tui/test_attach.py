"""``fertibench attach``: finds the running engine of a bench, or says how to start one."""

from __future__ import annotations

import pytest

from app.cli import main
from app.commands.attach import engine_socket


def test_attach_without_an_engine_exits_2_with_one_line(short_dir, capsys):
    assert main(["attach"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert "no engine is running for bench 'default'" in err and "`fertibench`" in err


def test_attach_finds_the_socket_of_the_running_engine(start_engine):
    engine = start_engine()
    assert engine_socket("default") == str(engine.socket_path)
    with pytest.raises(ValueError, match="bench 'other'"):
        engine_socket("other")
