"""The simulated bench's noise (devices/sim/noise.py, docs/simulator.md): seeded and
repeatable, each term at its documented magnitude, 0 turns it off, bounded settings; a
speed calibration on the noisy bench fits like a real one (R² below 1, above 0.99)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from app.config import Config, ConfigError, SimulatorSection, loads
from app.engine.device_setup import make_simulator
from control.calibration import fit_speed_voltage
from devices.sim import noise
from devices.sim.noise import NOISE_SETTINGS, OrnsteinUhlenbeck
from devices.sim.physics import GranularBench, GranularBenchSettings
from devices.sim.scale_sim import ScaleSim

DT_S = 0.02  # the simulated bench's scan (devices.sim.bench.SCAN_S)


def bench(seed: int = 1, **settings) -> GranularBench:
    return GranularBench(settings=GranularBenchSettings(**settings),
                         rng=np.random.default_rng(seed))


def speeds(b: GranularBench, voltage_v: float, seconds: float, dt_s: float = DT_S,
           warmup_s: float = 10.0) -> np.ndarray:
    """The shaft speed [r/min] after each tick of ``seconds`` at ``voltage_v``."""
    for _ in range(round(warmup_s / dt_s)):
        b.tick(dt_s, voltage_v)
    out = np.empty(round(seconds / dt_s))
    for i in range(out.size):
        b.tick(dt_s, voltage_v)
        out[i] = b.speed_rpm
    return out


def edge_stamps_s(b: GranularBench, voltage_v: float, seconds: float) -> np.ndarray:
    """The shaft's edge stamps [s] (0.1 ms ticks) over ``seconds``; one edge per tick at
    most (an edge every 0.26 s at 5 V, ticks of 20 ms)."""
    stamps, count = [], b.shaft.count
    for _ in range(round(seconds / DT_S)):
        b.tick(DT_S, voltage_v)
        assert b.shaft.count - count <= 1
        if b.shaft.count != count:
            count = b.shaft.count
            stamps.append(b.shaft.edge_raw * 1e-4)
    return np.array(stamps)


def trace(seed: int, **settings) -> tuple[list[float], list[int], float]:
    """Speed after each tick, edge stamps and catch over 10 s at 3.5 V."""
    b = bench(seed, **settings)
    n, raw = [], []
    for _ in range(500):
        b.tick(DT_S, 3.5)
        n.append(b.speed_rpm)
        raw.append(b.shaft.edge_raw)
    return n, raw, b.catch_g


# ------------------------------------------------------------------ seeds and streams
def test_the_noise_repeats_for_a_seed_and_differs_across_seeds():
    assert trace(7) == trace(7)
    a, b = trace(7), trace(8)
    assert a[0] != b[0] and a[1] != b[1] and a[2] != b[2]


def test_each_term_has_its_own_stream():
    """Switching one term off leaves the others' draws as they were."""
    base = trace(3)
    no_pulsation = trace(3, pulsation=0.0)
    assert no_pulsation[:2] == base[:2] and no_pulsation[2] != base[2]
    no_edges = trace(3, edge_noise_ms=0.0)
    assert no_edges[0] == base[0] and no_edges[1] != base[1]


def test_with_every_term_off_the_speed_is_the_plants_exactly():
    b = bench(**noise.OFF, discharge_noise=0.0)
    n = speeds(b, 3.5, 5.0, warmup_s=30.0)  # the lag's transient down to 1e-13
    assert n == pytest.approx(b.motor.static_speed_rpm(3.5), rel=1e-9)


# --------------------------------------------------------------------------- speed
def test_speed_ripple_has_its_rms_and_correlation_time():
    """0.5 % rms ripple at a 1 s correlation time through the 1 s lag: the speed's
    autocorrelation is (1 + t/T) exp(-t/T) for equal times, 2/e = 0.736 at 1 s. (Within
    15 %: 600 s hold ~150 correlation times, a 6 % standard error; without the lag's
    correction of the drive the rms would be 29 % low.)"""
    n = speeds(bench(speed_noise=0.005, speed_drift=0.0), 3.5, 600.0)
    x = n / n.mean() - 1.0
    assert x.std() == pytest.approx(0.005, rel=0.15)
    k = round(1.0 / DT_S)
    r1 = float(np.corrcoef(x[:-k], x[k:])[0, 1])
    assert r1 == pytest.approx(2.0 / math.e, abs=0.1)


def test_speed_drift_has_its_rms():
    n = speeds(bench(speed_noise=0.0, speed_drift=0.004), 3.5, 6000.0, dt_s=0.1)
    assert (n / n.mean()).std() == pytest.approx(0.004, rel=0.15)


def test_the_default_bench_wanders_by_half_a_percent():
    """Defaults: ripple 0.3 % and drift 0.4 % rms, together 0.5 % rms of the speed."""
    assert noise.default("speed_noise") == 0.003 and noise.default("speed_drift") == 0.004
    n = speeds(bench(seed=5), 3.5, 3000.0, dt_s=0.05)
    assert (n / n.mean()).std() == pytest.approx(0.005, rel=0.15)


def test_ornstein_uhlenbeck_is_exact_over_any_step():
    """One step of 2 s has the same statistics as 100 steps of 20 ms (exact update)."""
    def end_values(steps: int, dt_s: float) -> np.ndarray:
        out = []
        for seed in range(400):
            p = OrnsteinUhlenbeck(1.0, 1.0, np.random.default_rng(seed))
            p.value = 1.0
            for _ in range(steps):
                p.step(dt_s)
            out.append(p.value)
        return np.array(out)

    for x in (end_values(1, 2.0), end_values(100, 0.02)):
        assert x.mean() == pytest.approx(math.exp(-2.0), abs=0.1)  # 3 standard errors
        assert x.std() == pytest.approx(math.sqrt(1.0 - math.exp(-4.0)), rel=0.12)


# --------------------------------------------------------------------------- edges
@pytest.mark.parametrize("edge_noise_ms", [0.1, 0.3])
def test_edge_stamps_jitter_by_the_configured_std(edge_noise_ms):
    """At a constant speed the stamps lie on a line; their scatter is the jitter plus
    the 0.1 ms stamp's rounding (std 0.1 / sqrt(12) ms)."""
    b = bench(**{**noise.OFF, "edge_noise_ms": edge_noise_ms})
    speeds(b, 5.0, 0.0)  # 10 s warm-up
    t = edge_stamps_s(b, 5.0, 400.0)
    k = np.arange(t.size)
    resid_ms = (t - np.polyval(np.polyfit(k, t, 1), k)) * 1e3
    expected = math.sqrt(edge_noise_ms**2 + 0.1**2 / 12)
    assert resid_ms.std() == pytest.approx(expected, rel=0.1)
    assert np.abs(resid_ms).max() <= 3 * edge_noise_ms + 0.1  # clipped at 3 std
    assert b.shaft.period_raw == round((t[-1] - t[-2]) * 1e4)  # still 0.1 ms ticks


def test_without_edge_noise_only_the_stamps_rounding_remains():
    b = bench(**noise.OFF)
    speeds(b, 5.0, 0.0, warmup_s=30.0)
    t = edge_stamps_s(b, 5.0, 100.0)
    k = np.arange(t.size)
    resid_ms = (t - np.polyval(np.polyfit(k, t, 1), k)) * 1e3
    assert resid_ms.std() == pytest.approx(0.1 / math.sqrt(12), rel=0.1)
    assert np.abs(resid_ms).max() <= 0.051  # half a 0.1 ms tick (+ the fitted line's error)


# ------------------------------------------------------------------------ discharge
def per_tick_flow(b: GranularBench, voltage_v: float, seconds: float, dt_s: float
                  ) -> np.ndarray:
    out = np.empty(round(seconds / dt_s))
    for i in range(out.size):
        before = b.catch_g
        b.tick(dt_s, voltage_v)
        out[i] = (b.catch_g - before) / dt_s * 60.0  # g/min
    return out


def test_flute_pulsation_shows_in_short_windows_and_averages_out_over_a_catch():
    """12 flutes at 34 r/min pulse at 6.8 Hz; in 5 ms ticks the flow swings by the
    amplitude (a sine's std is A / sqrt 2); over 60 s the catch is the steady flow's."""
    quiet = {**noise.OFF, "discharge_noise": 0.0}
    pulsing = bench(**{**quiet, "pulsation": 0.1, "flutes": 12})
    steady = bench(**quiet)
    for b in (pulsing, steady):
        speeds(b, 3.5, 0.0, warmup_s=30.0)
    q = per_tick_flow(pulsing, 3.5, 2.0, 0.005)
    q0 = per_tick_flow(steady, 3.5, 2.0, 0.005)
    assert q0.std() / q0.mean() < 1e-9
    assert q.std() / q.mean() == pytest.approx(0.1 / math.sqrt(2), rel=0.05)
    spectrum = np.abs(np.fft.rfft(q - q.mean()))
    freq_hz = np.fft.rfftfreq(q.size, 0.005)[int(np.argmax(spectrum))]
    assert freq_hz == pytest.approx(12 * pulsing.speed_rpm / 60.0, abs=0.5)
    c1, c0 = pulsing.catch_g, steady.catch_g
    per_tick_flow(pulsing, 3.5, 60.0, DT_S)
    per_tick_flow(steady, 3.5, 60.0, DT_S)
    # whole flute passages cancel; what is left is under one passage's swing, at most
    # 2 A / (2 pi F revolutions) = 2 * 0.1 / (2 pi * 12 * 34) = 7.8e-5 of the catch
    assert (pulsing.catch_g - c1) == pytest.approx(steady.catch_g - c0, rel=1e-4)


def test_without_pulsation_the_flow_is_steady():
    b = bench(**noise.OFF, discharge_noise=0.0)
    speeds(b, 3.5, 0.0, warmup_s=30.0)
    q = per_tick_flow(b, 3.5, 1.0, 0.005)
    assert q == pytest.approx(b.true_flow_g_min(b.speed_rpm), rel=1e-9)


# ---------------------------------------------------------------------------- scale
def scale_readings(stable_noise_g: float, mass_g: float, count: int) -> np.ndarray:
    sim = ScaleSim("mt-sics", mass_source=lambda: mass_g, clock=lambda: 0.0,
                   rng=np.random.default_rng(2), stable_noise_g=stable_noise_g)
    replies = [sim._handle("S").decode() for _ in range(count)]
    assert all(r.startswith("S S ") for r in replies)  # stable, every one
    return np.array([float(r.split()[2]) for r in replies])


def test_a_stable_reading_flickers_by_a_digit():
    r = scale_readings(0.005, 87.254, 400)
    assert set(np.round((r - 87.25) / 0.01).astype(int)) <= {-2, -1, 0, 1, 2}
    assert 0.3 < np.mean(r != 87.25) < 0.8  # most often the true digit, often not
    assert r.mean() == pytest.approx(87.254, abs=0.002)
    assert set(scale_readings(0.0, 87.254, 50)) == {87.25}


# --------------------------------------------------------------------- calibration
def speed_calibration_r2(seed: int, **settings) -> float:
    """G3 on the bench as an operator would do it: hold each voltage, wait 5 s, take the
    mean speed from the Hall edges over 20 s (edges x 15 / their time span)."""
    b = bench(seed, **settings)
    volts, rpm = [], []
    for vc in (5.0, 4.5, 4.0, 3.5, 3.0, 2.5, 2.0):
        speeds(b, vc, 0.0, warmup_s=5.0)
        c0, t0 = b.shaft.count, b.shaft.last_edge_s
        speeds(b, vc, 0.0, warmup_s=20.0)
        volts.append(vc)
        rpm.append(15.0 * (b.shaft.count - c0) / (b.shaft.last_edge_s - t0))
    return fit_speed_voltage(volts, rpm).r2


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_a_speed_calibration_fits_like_a_real_benchs(seed):
    """R² between 0.99 and 0.99999 (the paper's G3: 0.9998); without noise only the
    lag's transient left after 5 s remains (1 - R² = 1.5e-7)."""
    assert 0.99 < speed_calibration_r2(seed) < 0.99999
    assert speed_calibration_r2(seed, **noise.OFF) > 1.0 - 1e-6


# ------------------------------------------------------------------------- settings
@pytest.mark.parametrize("name", sorted(NOISE_SETTINGS))
def test_noise_settings_out_of_range_are_refused_by_name(name):
    _, lo, hi, unit = NOISE_SETTINGS[name]
    u = f" {unit}" if unit else ""
    for bad in (lo - 1, hi * 2):
        bad = int(bad) if name == "flutes" else float(bad)
        message = rf"^{name} must be within \[{lo:g}, {hi:g}\]{u}, got "
        with pytest.raises(ValueError, match=message):
            GranularBenchSettings(**{name: bad})
        with pytest.raises(ValueError, match=message):
            SimulatorSection(**{name: bad})
        with pytest.raises(ConfigError, match=rf"^simulator\.{name}: must be within "
                                              rf"\[{lo:g}, {hi:g}\]{u}, got "):
            loads(f"[simulator]\n{name} = {bad}\n")


def test_scale_stable_noise_is_bounded():
    with pytest.raises(ValueError, match=r"scale_stable_noise_g must be within \[0, 100\] g"):
        SimulatorSection(scale_stable_noise_g=-0.01)


def test_the_configured_noise_reaches_the_simulated_bench():
    sim_cfg = SimulatorSection(speed_noise=0.01, speed_noise_tau_s=2.0, speed_drift=0.0,
                               speed_drift_tau_s=50.0, edge_noise_ms=0.3, pulsation=0.05,
                               flutes=10, scale_stable_noise_g=0.02)
    sim = make_simulator(dataclasses.replace(Config(), simulator=sim_cfg), lambda: 0.0)
    s = sim.physics.settings
    for name in NOISE_SETTINGS:
        assert getattr(s, name) == getattr(sim_cfg, name), name
    assert sim.scale is not None and sim.scale.stable_noise_g == 0.02
    # the embedded default is the documented one
    default = make_simulator(Config(), lambda: 0.0).physics.settings
    assert {n: getattr(default, n) for n in NOISE_SETTINGS} == \
        {n: noise.default(n) for n in NOISE_SETTINGS}
