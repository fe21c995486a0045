"""LDG-type electromagnetic flowmeter (liquid rig) over Modbus RTU.

Common LDG/MIK converter layout (check against the meter's display once on the bench):
instantaneous flow FLOAT32 at 0x1010, word-swapped (low word first, CDAB); totalizer
integer part UINT32 at 0x1018 and fraction FLOAT32 at 0x101A, both in the meter's volume
unit; 9600 8N1, station 1. Everything is configurable in :class:`FlowmeterSettings`;
``flow_scale_m3_h`` / ``total_scale_m3`` convert a meter set to other units (e.g.
0.001 for L/h, L).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from control.text import Msg
from devices.errors import DeviceConfigError, DeviceProtocolError
from devices.modbus import ModbusLink, WordOrder, decode_float32, decode_uint32


@dataclass(frozen=True)
class FlowmeterSettings:
    """Register layout of the meter (protocol addresses, 0-based)."""

    device_id: int = 1
    flow_register: int = 0x1010
    flow_word_order: WordOrder = "little"
    total_int_register: int = 0x1018
    total_int_word_order: WordOrder = "little"
    total_frac_register: int = 0x101A
    total_frac_word_order: WordOrder = "little"
    register_kind: Literal["holding", "input"] = "holding"
    flow_scale_m3_h: float = 1.0
    total_scale_m3: float = 1.0

    def __post_init__(self) -> None:
        def bad(message: str) -> DeviceConfigError:
            return DeviceConfigError("flowmeter settings", message)

        if isinstance(self.device_id, bool) or not isinstance(self.device_id, int) or not (
                1 <= self.device_id <= 247):
            raise bad(Msg("{field} must be in [1, 247], got {value!r}",
                          field="device_id", value=self.device_id))
        regs = {"flow_register": self.flow_register,
                "total_int_register": self.total_int_register,
                "total_frac_register": self.total_frac_register}
        for name, reg in regs.items():
            if isinstance(reg, bool) or not isinstance(reg, int) or not 0 <= reg <= 65534:
                raise bad(Msg("{name} must be in [0, 65534] (2 registers), got {value!r}",
                              name=name, value=reg))
        ordered = sorted((reg, name) for name, reg in regs.items())
        for (a, name_a), (b, name_b) in zip(ordered, ordered[1:], strict=False):
            if b - a < 2:
                raise bad(Msg("{name_b} (0x{b:04X}) overlaps {name_a} (0x{a:04X}, 2 registers)",
                              name_b=name_b, b=b, name_a=name_a, a=a))
        for name in ("flow_word_order", "total_int_word_order", "total_frac_word_order"):
            if getattr(self, name) not in ("big", "little"):
                raise bad(Msg("{name} must be 'big' or 'little', got {value!r}",
                              name=name, value=getattr(self, name)))
        if self.register_kind not in ("holding", "input"):
            raise bad(Msg("{field} must be 'holding' or 'input', got {value!r}",
                          field="register_kind", value=self.register_kind))
        for name in ("flow_scale_m3_h", "total_scale_m3"):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
                raise bad(Msg("{name} must be a finite number > 0, got {value!r}",
                              name=name, value=value))


class Flowmeter:
    """Reads flow [m³/h] and totalized volume [m³]; link errors pass through as
    :mod:`devices.errors`, a non-finite value is a :class:`DeviceProtocolError`."""

    def __init__(self, link: ModbusLink, settings: FlowmeterSettings | None = None,
                 name: str = "flowmeter") -> None:
        self.link = link
        self.settings = settings if settings is not None else FlowmeterSettings()
        self.name = name

    def _read(self, address: int, count: int) -> list[int]:
        s = self.settings
        read = self.link.read_input if s.register_kind == "input" else self.link.read_holding
        return read(address, count, s.device_id)

    def _finite(self, what: str, value: float) -> float:
        if not math.isfinite(value):
            raise DeviceProtocolError(self.name, Msg("{what} is not a finite number ({value!r})",
                                                     what=what, value=value))
        return value

    def read_flow_m3_h(self) -> float:
        """Instantaneous flow in m³/h (negative if the meter reports reverse flow)."""
        s = self.settings
        raw = decode_float32(self._read(s.flow_register, 2), s.flow_word_order)
        return self._finite("flow", raw) * s.flow_scale_m3_h

    def read_total_m3(self) -> float:
        """Totalized volume in m³: integer part + fraction (one read when adjacent)."""
        s = self.settings
        if s.total_frac_register == s.total_int_register + 2:
            regs = self._read(s.total_int_register, 4)
            int_regs, frac_regs = regs[:2], regs[2:]
        else:
            int_regs = self._read(s.total_int_register, 2)
            frac_regs = self._read(s.total_frac_register, 2)
        whole = decode_uint32(int_regs, s.total_int_word_order)
        frac = self._finite("totalizer fraction",
                            decode_float32(frac_regs, s.total_frac_word_order))
        return (whole + frac) * s.total_scale_m3
