"""Repository-wide pytest options.

``--device-port URL`` enables the optional hardware tests (tests/devices/test_hardware.py)
against a real device: ``tcp://HOST:PORT`` for an FX3U-ENET-P502, or a pyserial port
(``/dev/ttyUSB0``, ``socket://...``) with ``--device-kind plc|scale|flowmeter``. Without
it they are skipped: CI and the developers' machines have no hardware.
"""

from __future__ import annotations

import pytest


def pytest_addoption(parser) -> None:
    parser.addoption("--device-port", default=None,
                     help="run the hardware tests against this port (tcp://host:port or a "
                          "pyserial port URL)")
    parser.addoption("--device-kind", default="plc", choices=("plc", "scale", "flowmeter"),
                     help="what is on --device-port (default plc)")
    parser.addoption("--scale-protocol", default="mt-sics", choices=("mt-sics", "ohaus"),
                     help="protocol of the scale on --device-port")


def pytest_configure(config) -> None:
    """Each test session gets its own runtime and data directories (engine locks,
    sockets, the bench database) unless the caller set them: two suites on one machine
    (a developer's run beside CI) took each other's bench lock ("engine for bench
    'default' is running") when engines were built with only their socket path moved.
    Tests that need other directories still set them with monkeypatch."""
    import atexit
    import os
    import shutil
    import tempfile

    for name, prefix in (("FERTIBENCH_RUNTIME_DIR", "fbrt-"), ("FERTIBENCH_DATA_DIR", "fbdt-")):
        if name not in os.environ:
            path = tempfile.mkdtemp(prefix=prefix, dir="/tmp")  # short: socket paths
            os.environ[name] = path
            atexit.register(shutil.rmtree, path, True)

    # The suite's texts are English whatever the machine's locale (the language tests set
    # theirs): a zh_CN LANG on a developer's machine must not turn every message Chinese.
    from app.i18n import normalize

    for name in ("LC_ALL", "LC_MESSAGES", "LANG"):
        if os.environ.get(name) and normalize(os.environ[name]) != "en":
            os.environ[name] = "C.UTF-8"


@pytest.fixture(autouse=True)
def _english_after_each_test():
    """A test that switches the process's language (a TUI in 中文) leaves it English."""
    yield
    from app.i18n import set_language

    set_language("en")
