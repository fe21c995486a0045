"""The simulated bench through the real drivers: ladder, faults, liquid bus, probe."""

import pytest

from devices.errors import DeviceError
from devices.factory import DevicesSettings, build_device_set
from devices.fx3u import ControlMode, to_fx3u_pid
from devices.sim.bench import SimulatedBench
from tests.devices.device_fixtures import *  # noqa: F403 - leak check, quiet pymodbus


class Clock:
    """Manual clock: the test advances the simulated bench explicitly."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def run(sim, clock, plc, seconds, voltage=None, step=0.1):
    """Drive the PLC like the engine would: one write per 100 ms cycle."""
    for _ in range(round(seconds / step)):
        if voltage is None:
            plc.heartbeat()
        else:
            plc.write_cycle(voltage)
        clock.t += step
        sim.advance_to(clock.t)


@pytest.fixture
def granular():
    clock = Clock()
    sim = SimulatedBench("granular", now_s=clock).start()
    devices = build_device_set(DevicesSettings(), rig="granular", simulated=True, sim=sim)
    yield sim, clock, devices
    devices.close()


def test_pc_side_voltage_drives_the_motor_through_modbus(granular):
    sim, clock, dev = granular
    dev.plc.set_mode(ControlMode.PC_VOLTAGE)
    run(sim, clock, dev.plc, 5.0, voltage=4.0)
    r = dev.plc.read_inputs()
    assert r.da_applied_v == pytest.approx(4.0)
    expected = sim.physics.motor.static_speed_rpm(4.0)
    assert 60 / (4 * r.shaft_period_s) == pytest.approx(expected, rel=0.01)
    assert r.plc_clock_ms == pytest.approx(5000, abs=10)
    assert r.shaft_pulses > 0 and not r.watchdog_tripped


def test_watchdog_trips_without_heartbeat_and_rearms_only_in_stop(granular):
    sim, clock, dev = granular
    dev.plc.set_mode(ControlMode.PC_VOLTAGE)
    run(sim, clock, dev.plc, 1.0, voltage=4.0)
    clock.t += 0.3  # no heartbeat for 300 ms > the ladder's default 250 ms
    sim.advance_to(clock.t)
    r = dev.plc.read_inputs()
    assert r.watchdog_tripped and r.da_applied_v == 0.0
    run(sim, clock, dev.plc, 0.5, voltage=4.0)  # heartbeat back, still mode 1
    assert dev.plc.read_inputs().watchdog_tripped
    dev.plc.set_mode(ControlMode.STOP)
    run(sim, clock, dev.plc, 0.2)
    assert not dev.plc.read_inputs().watchdog_tripped


@pytest.mark.parametrize(("watchdog_ms", "silent_s", "trips"), [
    (150, 0.1, True), (150, 0.0, False), (1000, 0.6, False), (1000, 1.0, True)])
def test_the_watchdog_time_is_the_one_the_pc_wrote(granular, watchdog_ms, silent_s, trips):
    """D104 sets the ladder's watchdog (10 ms timer); the driver reads it back. The last
    heartbeat of run() is 0.1 s old when it returns, plus ``silent_s``."""
    sim, clock, dev = granular
    dev.plc.write_watchdog_ms(watchdog_ms)
    assert dev.plc.read_watchdog_ms() == watchdog_ms
    dev.plc.set_mode(ControlMode.PC_VOLTAGE)
    run(sim, clock, dev.plc, 0.5, voltage=3.0)
    clock.t += silent_s
    sim.advance_to(clock.t)
    assert dev.plc.read_inputs().watchdog_tripped is trips


def test_watchdog_time_is_validated(granular):
    _, _, dev = granular
    for bad in (0, 49, 2001, 250.0, True):
        with pytest.raises(ValueError, match=r"watchdog_ms must be an integer in \[50, 2000\]"):
            dev.plc.write_watchdog_ms(bad)
    assert dev.plc.read_watchdog_ms() == 250  # D104 unset: the ladder's default


def test_plc_side_pid_reaches_setpoint(granular):
    sim, clock, dev = granular
    # PV comes from the last edge period (~0.4 s old at 35 r/min): gentle PI gains.
    dev.plc.write_pid(35.0, to_fx3u_pid(0.05, 0.1, 0.0))
    dev.plc.set_mode(ControlMode.PLC_PID)
    run(sim, clock, dev.plc, 20.0)
    assert sim.physics.speed_rpm == pytest.approx(35.0, abs=1.0)
    assert 0 < dev.plc.read_pid_output_v() <= 5.0


def test_modbus_outage_gives_device_errors_and_recovers(granular):
    sim, clock, dev = granular
    sim.set_faults(outage_s=0.5)
    with pytest.raises(DeviceError):
        dev.plc.read_inputs()
    sim.clear_faults()
    assert dev.plc.read_inputs().plc_clock_ms >= 0


def test_stuck_shaft_sensor_and_catch_on_scale(granular):
    sim, clock, dev = granular
    sim.set_faults(shaft_stuck=True)
    dev.plc.set_mode(ControlMode.PC_VOLTAGE)
    run(sim, clock, dev.plc, 3.0, voltage=4.0)
    assert dev.plc.read_inputs().shaft_pulses == 0
    assert sim.physics.speed_rpm > 30  # the motor turns; only the sensor is dead
    dev.plc.set_mode(ControlMode.STOP)
    run(sim, clock, dev.plc, 8.0)  # motor coasts down, the scale settles on the catch
    for _ in range(20):  # the scale settles on the simulated clock: keep it moving
        reading = dev.scale.read()
        if reading.stable:
            break
        run(sim, clock, dev.plc, 0.5)
    assert reading.stable
    assert reading.mass_g == pytest.approx(sim.physics.catch_g, abs=0.5)
    with pytest.raises(ValueError, match="unknown fault"):
        sim.set_faults(gremlins=True)


def test_probe_reports_every_simulated_device_ok(granular):
    _, _, dev = granular
    results = dev.probe()
    assert [(r.name, r.transport, r.ok) for r in results] == [
        ("plc", "modbus-tcp", True), ("scale", "serial", True)]
    assert all(r.latency_ms >= 0 for r in results)


def test_liquid_bus_vfd_and_flowmeter_over_rtu():
    clock = Clock()
    sim = SimulatedBench("liquid", now_s=clock).start()
    with build_device_set(DevicesSettings(), rig="liquid", simulated=True, sim=sim) as dev:
        dev.vfd.set_frequency_hz(240.0)
        dev.vfd.run()
        for _ in range(300):
            clock.t += 0.1
            sim.advance_to(clock.t)
        assert dev.vfd.read_output_frequency_hz() == pytest.approx(240.0)
        assert dev.flowmeter.read_flow_m3_h() == pytest.approx(0.6, abs=0.02)
        assert dev.flowmeter.read_total_m3() > 0
        results = dev.probe()
        assert [r.ok for r in results] == [True, True]
        assert "warning" in results[1].reading  # the comms-loss stop was never set
        dev.vfd.configure_comms_loss_stop()
        assert "warning" not in dev.probe()[1].reading


def test_the_simulated_vfd_stops_on_comms_loss_in_bench_seconds():
    """09-03 = 0.2 s: with no request to the drive for 0.3 bench seconds it stops and
    stays stopped (the run command is cleared) until commanded again."""
    clock = Clock()
    sim = SimulatedBench("liquid", now_s=clock).start()
    with build_device_set(DevicesSettings(), rig="liquid", simulated=True, sim=sim) as dev:
        dev.vfd.configure_comms_loss_stop()
        dev.vfd.set_frequency_hz(100.0)
        dev.vfd.run()
        for _ in range(10):  # talked to every 100 ms: keeps running
            dev.vfd.read_output_frequency_hz()
            clock.t += 0.1
            sim.advance_to(clock.t)
        assert sim.physics.running
        clock.t += 0.3
        sim.advance_to(clock.t)
        assert not sim.physics.running and sim.bus.comms_loss_stops == 1
        dev.vfd.read_output_frequency_hz()
        clock.t += 0.1
        sim.advance_to(clock.t)
        assert not sim.physics.running
        dev.vfd.run()
        clock.t += 0.1
        sim.advance_to(clock.t)
        assert sim.physics.running


# --- the program version and the watchdog's stamps (commissioning) ----------------------

def test_the_simulated_plc_reports_its_program_and_stamps_the_trip(granular):
    from devices.fx3u import PROGRAM_VERSION

    sim, clock, dev = granular
    assert dev.plc.check_program() == PROGRAM_VERSION
    dev.plc.write_watchdog_ms(400)
    dev.plc.set_mode(ControlMode.PC_VOLTAGE)
    run(sim, clock, dev.plc, 1.0, voltage=1.0)
    last_beat_ms = round(clock.t * 1000) - 100  # the last write's tick
    for _ in range(10):  # no heartbeat: the PLC scans on for 1 s
        clock.t += 0.1
        sim.advance_to(clock.t)
    ident = dev.plc.read_identity()
    assert ident.watchdog_tripped and ident.watchdog_ms == 400
    assert ident.heartbeat_seen_ms == last_beat_ms
    # tripped in the first 20 ms scan past 400 ms of silence (the listing's rung 3)
    assert 400 <= ident.watchdog_trip_ms - ident.heartbeat_seen_ms <= 420
    assert dev.plc.read_inputs().da_applied_v == 0.0


def test_a_plc_with_another_program_is_named_with_both_versions():
    from devices.fx3u import ProgramMismatch

    clock = Clock()
    sim = SimulatedBench("granular", now_s=clock, plc_program_version=107).start()
    with build_device_set(DevicesSettings(), rig="granular", simulated=True, sim=sim) as dev:
        with pytest.raises(ProgramMismatch, match=r"program version 1\.07 .*needs 2\.00") \
                as err:
            dev.plc.check_program()
        assert "plc/fertibench-fx3u.il" in str(err.value)
        probe = {r.name: r for r in dev.probe()}
        assert not probe["plc"].ok and "1.07" in probe["plc"].error


def test_a_roller_turned_by_hand_gives_its_sixteen_pulses(granular):
    sim, clock, dev = granular
    before = dev.plc.read_inputs()
    sim.hand_turn("wheel_1", 1.0, 2.0)
    run(sim, clock, dev.plc, 2.5)
    after = dev.plc.read_inputs()
    assert after.wheel_pulses_1 - before.wheel_pulses_1 == 16
    assert after.wheel_pulses_2 == before.wheel_pulses_2
    with pytest.raises(ValueError, match="sensor must be one of"):
        sim.hand_turn("wheel_3")
    with pytest.raises(ValueError, match="mass_g must be within"):
        sim.set_test_mass_g(float("nan"))
