"""The device layer's own error types.

No pymodbus or pyserial exception escapes ``devices/``: drivers translate them into
these, with the device name (and register, where there is one) in the message, so the
engine can decide per type (retry, count towards the watchdog, alarm) without knowing
which library sits underneath.
"""

from __future__ import annotations

from control.text import Msg


class DeviceError(Exception):
    """Base class of every device failure. ``device`` names the configured device;
    ``message`` (its :attr:`detail`) is a :class:`~control.text.Msg` or plain text (a
    library's own), carried on as the nested message of ``<device>: <message>``."""

    def __init__(self, device: str, message: str) -> None:
        super().__init__(Msg("{device}: {message}", device=device, message=message))
        self.device = device
        self.detail = message


class DeviceTimeout(DeviceError):
    """No (valid) reply in time. A frame with a bad CRC ends here too."""


class DeviceProtocolError(DeviceError):
    """A reply arrived but says no: Modbus exception reply, malformed or error frame."""

    def __init__(self, device: str, message: str, code: int | None = None) -> None:
        super().__init__(device, message)
        self.code = code


class DeviceDisconnected(DeviceError):
    """The link is down (port missing, connection refused or dropped)."""


class DeviceConfigError(DeviceError):
    """The configuration cannot describe a working device (bad register map, port...)."""


class ScaleUnstable(DeviceError):
    """The scale has no stable reading yet; never reported as a final weight."""


class ScaleOverload(DeviceError):
    """The scale reports overload (``+``) or underload (``-``)."""
