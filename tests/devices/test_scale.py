"""Scale driver: parsers against the manuals' byte layouts, driver against the pty simulator.

Parser cases follow the OHAUS RS232 examples (``"*******0.01_g_?"``: weight right-justified,
unit, ``?`` when unstable, optional legend/time) and the MT-SICS reference (``S S     100.00
g``, ``S D`` dynamic, ``S I``/``S +``/``S -``, ``ES``/``ET``/``EL``, ``T S``, ``Z A``). The
end-to-end tests run the real driver over a real pty (and a loopback TCP socket).
"""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from devices.errors import (
    DeviceConfigError,
    DeviceDisconnected,
    DeviceError,
    DeviceProtocolError,
    DeviceTimeout,
    ScaleOverload,
    ScaleUnstable,
)
from devices.scale import (
    GRAMS_PER_UNIT,
    Scale,
    ScaleReading,
    ScaleSettings,
    parse_mtsics_line,
    parse_ohaus_line,
)
from devices.sim.scale_sim import ScaleSim

PROTOCOLS = ("ohaus", "mt-sics")
LINK_TIMEOUT_S = 0.2

# ---------------------------------------------------------------------------------------
# OHAUS parser


@pytest.mark.parametrize(
    ("line", "mass_g", "unit", "stable"),
    [
        (b"    192.21 g\r\n", 192.21, "g", True),  # manual: "*****192.21_g"
        (b"      0.01 g ?\r\n", 0.01, "g", False),  # manual: "*******0.01_g_?"
        (b"     12.73 g    ?\r\n", 12.73, "g", False),  # fixed-width unit field
        (b"   1234.50 g      \r\n", 1234.5, "g", True),  # trailing blanks of fixed width
        (b"    -12.34 g\r\n", -12.34, "g", True),
        (b"-    12.34 g  \r\n", -12.34, "g", True),  # sign at the start of the field
        (b"     1.234 kg\r\n", 1234.0, "kg", True),
        (b"    2.0000 lb ?\r\n", 2.0 * 453.59237, "lb", False),
        (b"    0.4500 oz\r\n", 0.45 * 28.349523125, "oz", True),  # manual: "0.4500*oz"
        (b"     250.0 mg\r\n", 0.25, "mg", True),
        (b"      5.00 ct\r\n", 1.0, "ct", True),
        (b"    176.30 g ? 00:00:15\r\n", 176.3, "g", False),  # interval printing
        (b"    207.80 g TOTAL\r\n", 207.8, "g", True),  # accumulate mode
        (b"     12.73 g   NET\r\n", 12.73, "g", True),
        (b"    192.21 g\n", 192.21, "g", True),  # LF alone is accepted
        (b"    192.21 g", 192.21, "g", True),  # terminator already stripped
        (b"       200 g  \r\n", 200.0, "g", True),  # no decimal point
    ],
)
def test_ohaus_lines(line: bytes, mass_g: float, unit: str, stable: bool) -> None:
    reading = parse_ohaus_line(line)
    assert reading.mass_g == pytest.approx(mass_g, rel=1e-12)
    assert (reading.unit, reading.stable, reading.raw_line) == (unit, stable, line)


def test_ohaus_keeps_raw_value_in_reported_unit() -> None:
    reading = parse_ohaus_line(b"     1.234 kg ?\r\n")
    assert reading.raw_value == 1.234 and reading.mass_g == pytest.approx(1234.0)


def test_ohaus_es_is_a_refusal_naming_command_and_device() -> None:
    with pytest.raises(DeviceProtocolError, match=r"^bench-scale: SP: .*ES") as info:
        parse_ohaus_line(b"ES\r\n", command="SP", device="bench-scale")
    assert info.value.device == "bench-scale"


@pytest.mark.parametrize(
    "line",
    [
        b"",
        b"\r\n",
        b"    192.21\r\n",  # "numeric only" output: no unit, grams must not be assumed
        b"        3 PCS\r\n",  # parts counting is not a mass
        b"     12.5 %\r\n",
        b"   12.3.4 g\r\n",
        b"    12.34 g X\r\n",
        b"    12.34 g ? ?\r\n",
        b"  1 lb 3.5 oz\r\n",  # lb:oz display
        b"\xff   12.34 g\r\n",
        b"    12.34\tg\r\n",
        b"  12.34 g\r5.00 g\r\n",
        b"    12.34 g\r",  # CR alone does not end a line
        b"Err 4\r\n",
    ],
)
def test_ohaus_malformed(line: bytes) -> None:
    with pytest.raises(DeviceProtocolError, match="IP"):
        parse_ohaus_line(line)


def test_parsers_take_bytes_only() -> None:
    with pytest.raises(TypeError):
        parse_ohaus_line("    1.00 g")  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        parse_mtsics_line("S S 1.00 g")  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------
# MT-SICS parser


@pytest.mark.parametrize(
    ("line", "command", "mass_g", "unit", "stable"),
    [
        (b"S S     100.00 g\r\n", "S", 100.0, "g", True),  # the manual's example
        (b"S S     100.00 g\r\n", "SI", 100.0, "g", True),
        (b"S D     100.02 g\r\n", "SI", 100.02, "g", False),
        (b"S S    -12.30 g\r\n", "SI", -12.3, "g", True),
        (b"S S      0.150 kg\r\n", "SI", 150.0, "kg", True),
        (b"S D     1.5000 lb\r\n", "SI", 1.5 * 453.59237, "lb", False),
        (b"S S     2500.0 mg\n", "SI", 2.5, "mg", True),
        (b"T S     250.00 g\r\n", "T", 250.0, "g", True),
    ],
)
def test_mtsics_weight_lines(
    line: bytes, command: str, mass_g: float, unit: str, stable: bool
) -> None:
    reading = parse_mtsics_line(line, command=command)
    assert isinstance(reading, ScaleReading)
    assert reading.mass_g == pytest.approx(mass_g, rel=1e-12)
    assert (reading.unit, reading.stable, reading.raw_line) == (unit, stable, line)


def test_mtsics_zero_ack() -> None:
    assert parse_mtsics_line(b"Z A\r\n", command="Z") is None


@pytest.mark.parametrize(
    ("line", "command", "error", "text"),
    [
        (b"S I\r\n", "S", ScaleUnstable, "S: not executable"),
        (b"S I\r\n", "SI", ScaleUnstable, "SI: not executable"),
        (b"S +\r\n", "SI", ScaleOverload, "SI: .*overload"),
        (b"S -\r\n", "S", ScaleOverload, "S: .*underload"),
        (b"T I\r\n", "T", ScaleUnstable, "T: "),
        (b"Z I\r\n", "Z", ScaleUnstable, "Z: "),
        (b"T +\r\n", "T", DeviceProtocolError, "T: upper limit"),
        (b"Z -\r\n", "Z", DeviceProtocolError, "Z: lower limit"),
        (b"ES\r\n", "SI", DeviceProtocolError, "SI: ES .syntax error"),
        (b"ET\r\n", "S", DeviceProtocolError, "S: ET .transmission error"),
        (b"EL\r\n", "T", DeviceProtocolError, "T: EL .logical error"),
        (b"S L\r\n", "S", DeviceProtocolError, "S: logical error"),
    ],
)
def test_mtsics_status_replies(line: bytes, command: str, error: type, text: str) -> None:
    with pytest.raises(error, match=f"^scale: {text}"):
        parse_mtsics_line(line, command=command)


@pytest.mark.parametrize(
    ("line", "command"),
    [
        (b"Z A\r\n", "SI"),  # answer to another command
        (b"S S     100.00 g\r\n", "T"),
        (b"T S     100.00 g\r\n", "S"),
        (b"S D     100.00 g\r\n", "T"),
        (b"Z S     100.00 g\r\n", "Z"),
        (b"S S     100.00\r\n", "SI"),
        (b"S S     100.00 g extra\r\n", "SI"),
        (b"S X     100.00 g\r\n", "SI"),
        (b"S S     1.0.0 g\r\n", "SI"),
        (b"S S      3.00 PCS\r\n", "SI"),
        (b"S S     100.00 G\r\n", "SI"),  # MT-SICS units are case sensitive
        (b"S\r\n", "SI"),
        (b"\r\n", "SI"),
        (b"S S \xb5100.00 g\r\n", "SI"),
        (b"ES ES\r\n", "SI"),
    ],
)
def test_mtsics_malformed(line: bytes, command: str) -> None:
    with pytest.raises(DeviceProtocolError, match=f"^scale: {command}: "):
        parse_mtsics_line(line, command=command)


def test_mtsics_unknown_command_is_a_programming_error() -> None:
    with pytest.raises(ValueError, match="command"):
        parse_mtsics_line(b"S S 1.00 g\r\n", command="SIR")


def test_conversion_factors_are_the_definitions() -> None:
    exact = {"g": 1.0, "kg": 1e3, "mg": 1e-3, "lb": 453.59237, "oz": 453.59237 / 16, "ct": 0.2}
    assert dict(GRAMS_PER_UNIT) == exact


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=40))
def test_parsers_raise_only_device_errors_on_any_bytes(line: bytes) -> None:
    for parse, command in ((parse_ohaus_line, "IP"), (parse_mtsics_line, "SI")):
        try:
            reading = parse(line, command=command)
        except DeviceError:
            continue
        assert reading is not None and np.isfinite(reading.mass_g)


@settings(max_examples=200, deadline=None)
@given(
    st.integers(min_value=-999_999, max_value=99_999_999),
    st.sampled_from(sorted(GRAMS_PER_UNIT)),
    st.booleans(),
)
def test_fixed_width_round_trip(hundredths: int, unit: str, stable: bool) -> None:
    text = f"{hundredths / 100:.2f}"
    ohaus = f"{text:>10} {unit:<5} {' ' if stable else '?'}\r\n".encode()
    mtsics = f"S {'S' if stable else 'D'} {text:>10} {unit}\r\n".encode()
    expected_g = float(text) * GRAMS_PER_UNIT[unit]
    for reading in (parse_ohaus_line(ohaus), parse_mtsics_line(mtsics)):
        assert reading is not None
        assert reading.mass_g == pytest.approx(expected_g, rel=1e-12, abs=1e-12)
        assert (reading.unit, reading.stable) == (unit, stable)


# ---------------------------------------------------------------------------------------
# settings


@pytest.mark.parametrize(
    "bad",
    [{"port": ""}, {"port": None}, {"protocol": "sartorius"}, {"capacity_g": 0},
     {"capacity_g": float("nan")}, {"capacity_g": True}, {"baudrate": 9601},
     {"baudrate": 9600.0}, {"bytesize": 6}, {"parity": "X"}, {"stopbits": 1.5},
     {"stopbits": True}, {"timeout_s": 0}, {"timeout_s": 61}, {"timeout_s": float("inf")},
     {"name": " "}],
)
def test_settings_are_validated(bad: dict) -> None:
    kwargs = {"port": "/dev/ttyUSB0", "protocol": "ohaus", "capacity_g": 6200} | bad
    with pytest.raises(DeviceConfigError):
        ScaleSettings(**kwargs)


# ---------------------------------------------------------------------------------------
# driver against the simulator


class Bench:
    """What the simulated bench feeds the scale: the gross mass on the pan, in grams."""

    def __init__(self, mass_g: float = 0.0) -> None:
        self.mass_g = mass_g

    def __call__(self) -> float:
        return self.mass_g


class FakeClock:
    def __init__(self) -> None:
        self.now_s = 1000.0

    def __call__(self) -> float:
        return self.now_s


@pytest.fixture(autouse=True)
def no_leaks():
    """Every test must give back its threads and file descriptors."""
    threads = set(threading.enumerate())
    fds = set(os.listdir("/proc/self/fd"))
    yield
    assert set(threading.enumerate()) - threads == set()
    assert set(os.listdir("/proc/self/fd")) - fds == set()


@pytest.fixture
def rig():
    """Factory: ``rig(protocol, **sim_kwargs) -> (sim, scale, bench)``, all torn down."""
    made: list[tuple[ScaleSim, Scale]] = []

    def build(protocol: str, *, timeout_s: float = LINK_TIMEOUT_S, **sim_kwargs):
        bench = Bench(sim_kwargs.pop("mass_g", 0.0))
        options = {"settle_s": 0.2, "stable_wait_s": 0.1, "rng": np.random.default_rng(7)}
        sim = ScaleSim(protocol, mass_source=bench, **(options | sim_kwargs)).start()
        scale = Scale(
            ScaleSettings(sim.port, protocol, 6200.0, timeout_s=timeout_s, name="catch-scale")
        )
        made.append((sim, scale))
        scale.connect()
        return sim, scale, bench

    yield build
    for sim, scale in made:
        scale.close()
        sim.stop()


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_stable_read(rig, protocol: str) -> None:
    _, scale, _ = rig(protocol, mass_g=1234.567)
    reading = scale.read()
    assert reading.stable and reading.unit == "g"
    assert reading.mass_g == pytest.approx(1234.57)  # display resolution 0.01 g
    assert scale.read_stable(timeout_s=1.0).mass_g == pytest.approx(1234.57)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_reading_settles_after_a_change(rig, protocol: str) -> None:
    _, scale, bench = rig(protocol, mass_g=100.0, settle_s=0.3, noise_g=0.5)
    bench.mass_g = 350.0
    time.sleep(0.05)
    moving = scale.read()
    assert not moving.stable
    assert moving.mass_g == pytest.approx(350.0, abs=3.0)  # noise of 0.5 g sigma
    started = time.monotonic()
    settled = scale.read_stable(timeout_s=2.0)
    assert settled.stable and settled.mass_g == pytest.approx(350.0)
    assert time.monotonic() - started < 1.0


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_forced_unstable(rig, protocol: str) -> None:
    sim, scale, _ = rig(protocol, mass_g=500.0)
    sim.set_faults(unstable=True)
    assert scale.read().stable is False
    started = time.monotonic()
    with pytest.raises(ScaleUnstable, match="catch-scale: .*no stable reading within 0.3 s"):
        scale.read_stable(timeout_s=0.3)
    assert 0.3 <= time.monotonic() - started < 0.3 + 2 * LINK_TIMEOUT_S + 0.2
    sim.set_faults()
    assert scale.read_stable(timeout_s=1.0).mass_g == pytest.approx(500.0)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_tare_then_net_and_zero(rig, protocol: str) -> None:
    sim, scale, bench = rig(protocol, mass_g=212.5)  # empty catch tray on the pan
    tare_g = scale.tare(timeout_s=1.0)
    assert tare_g == (pytest.approx(212.5) if protocol == "mt-sics" else None)
    assert sim.tare_g == pytest.approx(212.5)
    assert scale.read().mass_g == pytest.approx(0.0)
    bench.mass_g = 212.5 + 87.25  # the 1-minute catch
    assert scale.read_stable(timeout_s=2.0).mass_g == pytest.approx(87.25)
    scale.zero(timeout_s=1.0)
    assert sim.tare_g == 0.0 and sim.zero_offset_g == pytest.approx(299.75)
    assert scale.read().mass_g == pytest.approx(0.0)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_over_capacity_is_overload(rig, protocol: str) -> None:
    _, scale, _ = rig(protocol, mass_g=7000.0)
    with pytest.raises(ScaleOverload, match="catch-scale: (SI|IP): "):
        scale.read()
    with pytest.raises(ScaleOverload):
        scale.read_stable(timeout_s=0.5)


def test_underload_when_pan_is_lifted(rig) -> None:
    _, scale, _ = rig("mt-sics", mass_g=-50.0)
    with pytest.raises(ScaleOverload, match="underload"):
        scale.read()


@pytest.mark.parametrize(
    ("protocol", "code"), [("ohaus", "ES"), ("mt-sics", "ES"), ("mt-sics", "ET"), ("mt-sics", "EL")]
)
def test_error_replies(rig, protocol: str, code: str) -> None:
    sim, scale, _ = rig(protocol, mass_g=10.0)
    sim.set_faults(error_reply=code)
    with pytest.raises(DeviceProtocolError, match=f"catch-scale: (SI|IP): .*{code}"):
        scale.read()
    with pytest.raises(DeviceProtocolError, match="catch-scale: T: .*E"):
        scale.tare(timeout_s=0.5)
    with pytest.raises(DeviceProtocolError, match="catch-scale: Z: .*E"):
        scale.zero(timeout_s=0.5)
    sim.set_faults()
    assert scale.read().mass_g == pytest.approx(10.0)  # no stale error answers the next one


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_garbage_is_a_protocol_error(rig, protocol: str) -> None:
    sim, scale, _ = rig(protocol, mass_g=10.0)
    sim.set_faults(garbage=True)
    with pytest.raises(DeviceProtocolError, match="malformed"):
        scale.read()
    sim.set_faults()
    assert scale.read().stable


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_no_reply_times_out(rig, protocol: str) -> None:
    sim, scale, _ = rig(protocol, mass_g=10.0)
    sim.set_faults(no_reply=True)
    started = time.monotonic()
    with pytest.raises(DeviceTimeout, match="catch-scale: (SI|IP): no reply within 0.2 s"):
        scale.read()
    assert LINK_TIMEOUT_S <= time.monotonic() - started < LINK_TIMEOUT_S + 0.3
    with pytest.raises(DeviceTimeout):
        scale.read_stable(timeout_s=0.2)
    with pytest.raises(DeviceTimeout, match="Z: "):
        scale.zero(timeout_s=0.2)
    sim.set_faults()
    assert scale.read().mass_g == pytest.approx(10.0)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_recovers_after_simulator_restart(rig, tmp_path, protocol: str) -> None:
    # a stable device name, like /dev/serial/by-id/... for a replugged adapter
    sim, scale, _ = rig(protocol, mass_g=42.0, link_path=tmp_path / "ttyScale")
    assert scale.read().mass_g == pytest.approx(42.0)
    sim.stop()
    with pytest.raises(DeviceDisconnected, match="catch-scale: "):
        scale.read()
    assert not scale.is_connected
    sim.start()
    assert scale.read().mass_g == pytest.approx(42.0)  # the very next call reconnects
    assert scale.is_connected


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_socket_url(rig, protocol: str) -> None:
    sim, scale, bench = rig(protocol, mass_g=300.0, transport="tcp")
    assert sim.port.startswith("socket://127.0.0.1:")
    assert scale.read().mass_g == pytest.approx(300.0)
    scale.tare(timeout_s=1.0)
    bench.mass_g = 333.33
    assert scale.read_stable(timeout_s=2.0).mass_g == pytest.approx(33.33)
    sim.stop()
    with pytest.raises(DeviceDisconnected):
        scale.read()
    sim.start()  # same TCP port again: the next call reconnects
    assert scale.read().mass_g == pytest.approx(333.33)  # restarted scale: tare memory cleared


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_units_are_converted_to_grams(rig, protocol: str) -> None:
    _, scale, _ = rig(protocol, mass_g=1234.0, unit="kg", resolution_g=1.0)
    reading = scale.read()
    assert (reading.unit, reading.raw_value, reading.mass_g) == ("kg", 1.234, 1234.0)


def test_simulated_clock_drives_settling(rig) -> None:
    clock = FakeClock()
    sim, scale, bench = rig("mt-sics", mass_g=0.0, clock=clock, settle_s=5.0)
    bench.mass_g = 80.0
    time.sleep(0.05)  # let the simulator see the change at simulated t = 1000 s
    assert scale.read().stable is False
    clock.now_s += 4.9
    assert scale.read().stable is False
    clock.now_s += 0.2
    reading = scale.read()
    assert reading.stable and reading.mass_g == pytest.approx(80.0)


def test_read_before_connect_and_after_close(tmp_path) -> None:
    scale = Scale(ScaleSettings(str(tmp_path / "none"), "ohaus", 6200.0, name="s1"))
    with pytest.raises(DeviceDisconnected, match="s1: IP: not connected"):
        scale.read()
    with pytest.raises(DeviceDisconnected, match="s1: cannot open"):
        scale.connect()
    scale.close()
    with pytest.raises(DeviceDisconnected, match="not connected"):
        scale.read()


def test_bad_url_scheme_is_a_config_error() -> None:
    scale = Scale(ScaleSettings("nosuchscheme://x", "mt-sics", 6200.0))
    with pytest.raises(DeviceConfigError, match="scale: cannot use port"):
        scale.connect()
    scale.close()


def test_refused_tcp_connection_is_disconnected() -> None:
    with ScaleSim("mt-sics", transport="tcp") as sim:
        port = sim.port
    with pytest.raises(DeviceDisconnected), Scale(ScaleSettings(port, "mt-sics", 6200.0)):
        pass


def test_call_arguments_are_validated(rig) -> None:
    _, scale, _ = rig("mt-sics")
    for bad in (0, -1.0, float("inf"), "1"):
        with pytest.raises(ValueError, match="timeout_s"):
            scale.read_stable(timeout_s=bad)
    with pytest.raises(TypeError):
        Scale({"port": "x"})  # type: ignore[arg-type]


def test_simulator_validates_its_options() -> None:
    with pytest.raises(ValueError):
        ScaleSim("ohaus").set_faults(error_reply="EL")  # OHAUS documents only ES
    with pytest.raises(ValueError):
        ScaleSim("mt-sics", resolution_g=0)
    with pytest.raises(ValueError):
        ScaleSim("mt-sics", unit="PCS")
    with pytest.raises(ValueError):
        ScaleSim("mt-sics", transport="tcp", link_path="/tmp/x")
    with pytest.raises(RuntimeError):
        _ = ScaleSim("mt-sics").port


def test_simulator_surfaces_a_broken_mass_source() -> None:
    bench = Bench(float("nan"))
    with pytest.raises(ValueError, match="mass_source returned nan"):
        ScaleSim("mt-sics", mass_source=bench).start()  # fails at switch-on, nothing left open
    bench.mass_g = 1.0
    sim = ScaleSim("mt-sics", mass_source=bench).start()
    bench.mass_g = float("nan")  # breaks while running: the thread dies, stop() reports it
    time.sleep(0.1)
    with pytest.raises(RuntimeError, match="mass_source returned nan"):
        sim.stop()
