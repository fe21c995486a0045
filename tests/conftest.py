"""Repository-wide pytest options.

``--device-port URL`` enables the optional hardware tests (tests/devices/test_hardware.py)
against a real device: ``tcp://HOST:PORT`` for an FX3U-ENET-P502, or a pyserial port
(``/dev/ttyUSB0``, ``socket://...``) with ``--device-kind plc|scale|flowmeter``. Without
it they are skipped: CI and the developers' machines have no hardware.
"""

from __future__ import annotations


def pytest_addoption(parser) -> None:
    parser.addoption("--device-port", default=None,
                     help="run the hardware tests against this port (tcp://host:port or a "
                          "pyserial port URL)")
    parser.addoption("--device-kind", default="plc", choices=("plc", "scale", "flowmeter"),
                     help="what is on --device-port (default plc)")
    parser.addoption("--scale-protocol", default="mt-sics", choices=("mt-sics", "ohaus"),
                     help="protocol of the scale on --device-port")
