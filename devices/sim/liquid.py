"""The simulated liquid rig's RS-485 bus: flowmeter (station 1) and VFD (station 2)
served over Modbus RTU on a virtual null-modem, registers driven by :class:`LiquidBench`.

The real :class:`devices.flowmeter.Flowmeter` and :class:`devices.vfd.Vfd` drivers open
the null-modem's far end, so the simulator exercises the same RTU framing, CRC and
register decoding as the rig.
"""

from __future__ import annotations

from devices.flowmeter import FlowmeterSettings
from devices.modbus import encode_float32, encode_uint32
from devices.sim.faults import ModbusFaults
from devices.sim.modbus_server import ModbusSimServer, SimDeviceSpec
from devices.sim.nullmodem import NullModem
from devices.sim.physics import LiquidBench
from devices.vfd import VfdSettings


class SimulatedLiquidBus:
    """Flowmeter + VFD registers on an RTU server; :meth:`tick` couples them to physics."""

    def __init__(self, bench: LiquidBench, *, flowmeter: FlowmeterSettings | None = None,
                 vfd: VfdSettings | None = None, faults: ModbusFaults | None = None) -> None:
        self.bench = bench
        self.flowmeter = flowmeter or FlowmeterSettings()
        self.vfd = vfd or VfdSettings(max_frequency_hz=bench.settings.max_frequency_hz)
        self.faults = faults or ModbusFaults()
        self.modem = NullModem("sim-rs485")
        f, d = self.flowmeter, self.vfd
        fm_lo = min(f.flow_register, f.total_int_register, f.total_frac_register)
        fm_hi = max(f.flow_register, f.total_int_register, f.total_frac_register) + 2
        vfd_regs = [d.frequency_register, d.command_register]
        if d.comms_fault_register is not None and d.comms_timeout_register is not None:
            vfd_regs += [d.comms_fault_register, d.comms_timeout_register]
        if d.output_frequency_register is not None:
            vfd_regs.append(d.output_frequency_register)
        self._specs = [
            SimDeviceSpec(f.device_id, holding=((fm_lo, fm_hi - fm_lo),),
                          input=((fm_lo, fm_hi - fm_lo),)),
            SimDeviceSpec(d.device_id, holding=tuple((r, 1) for r in sorted(set(vfd_regs)))),
        ]
        self.server: ModbusSimServer | None = None
        self.comms_loss_stops = 0

    def _comms_lost(self) -> bool:
        """The drive's comms watchdog (09-02 / 09-03) ran out."""
        d = self.vfd
        if self.server is None or d.comms_fault_register is None \
                or d.comms_timeout_register is None:
            return False
        treatment = self.server.get_registers(d.comms_fault_register, 1, d.device_id)[0]
        raw = self.server.get_registers(d.comms_timeout_register, 1, d.device_id)[0]
        if treatment not in d.comms_fault_stop_values or raw == 0:
            return False
        last = self.server.last_request_s.get(d.device_id)
        return last is not None and self.server.request_clock() - last \
            > raw * d.comms_timeout_scale_s

    @property
    def port(self) -> str:
        """The serial port the drivers open (the null-modem's far end)."""
        return self.modem.port_b

    def start(self) -> SimulatedLiquidBus:
        self.modem.start()
        self.server = ModbusSimServer(self._specs, transport="rtu",
                                      serial_port=self.modem.port_a, faults=self.faults,
                                      name="sim-rs485")
        self.server.request_clock = lambda: self.bench.time_s  # bench seconds
        self.server.start()
        self.tick(0.0)
        return self

    def stop(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None
        self.modem.stop()

    def tick(self, dt_s: float) -> None:
        """Read the VFD's command registers, advance the line, publish meter registers."""
        assert self.server is not None, "start() first"
        d, f, b = self.vfd, self.flowmeter, self.bench
        command = self.server.get_registers(d.command_register, 1, d.device_id)[0]
        freq_raw = self.server.get_registers(d.frequency_register, 1, d.device_id)[0]
        if command == d.run_forward_value and self._comms_lost():
            # The drive's time-out detection: warn and stop; it stays stopped until it
            # is commanded to run again (the stale run command is cleared).
            command = d.stop_value
            self.server.set_registers(d.command_register, [command], d.device_id)
            self.comms_loss_stops += 1
        if command == d.run_forward_value:
            b.running = True
        elif command == d.stop_value:
            b.running = False
        b.frequency_hz = freq_raw * d.frequency_scale_hz
        if dt_s > 0:
            b.tick(dt_s)
        if d.output_frequency_register is not None:
            out = round((b.frequency_hz if b.running else 0.0) / d.output_frequency_scale_hz)
            self.server.set_registers(d.output_frequency_register, [min(out, 0xFFFF)],
                                      d.device_id)
        flow = b.read_flow_m3_h() / f.flow_scale_m3_h
        total = b.total_m3 / f.total_scale_m3
        whole = int(total)
        frac = total - whole
        words = {f.flow_register: encode_float32(flow, f.flow_word_order),
                 f.total_int_register: encode_uint32(whole, f.total_int_word_order),
                 f.total_frac_register: encode_float32(frac, f.total_frac_word_order)}
        for address, regs in words.items():
            self.server.set_registers(address, regs, f.device_id,
                                      input_registers=f.register_kind == "input")
