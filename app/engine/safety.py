"""Per-cycle safety checks (see app.engine.core for the policy): the granular rig's,
and for both rigs the implausible reads and the simulator's supervision. A trip goes
through :meth:`app.engine.core.Engine.trip`.

* the PLC's own heartbeat watchdog tripped while driving -> DEVICE_ERROR, stop;
* stall: voltage clearly above the stop threshold (> stop + 0.5 V; near the threshold
  the motor may rightly not turn, and the n(Vc) stop search probes exactly there) but no
  shaft edge for ``max(stall_timeout_s, 3 expected edge periods + 1 s)`` since the
  motor's (re)start or its last edge -> STALL, stop;
* Hall health: shaft pulses keep arriving more than :data:`SPIN_DOWN_S` after the
  motor's voltage went to 0 -> SENSOR_FAULT (a loose magnet, a noisy sensor line, or a
  shaft turned by hand); implausible periods and counter jumps are rejected before
  they get here (control.sanity), no pulses above the stall voltage is STALL;
* warnings: the wheel sensors disagree by more than ``wheel_disagree_pct`` for 2 s; an
  auto target held at a calibration limit; the flow off its target by more than
  ``off_rate_pct`` for ``off_rate_time_s`` (not in procedures, which judge steadiness
  themselves), timed from the last target change.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from app.engine.alarms import message_for
from app.engine.rigs import GranularRig
from control.text import Msg

if TYPE_CHECKING:
    from app.engine.core import Engine


#: Time a coasting shaft may still give edges after the motor's voltage went to 0 [s]
#: (the drive's lag is ~1 s: 58 -> 0.4 r/min, below one edge per 30 s, in 5 lags).
SPIN_DOWN_S = 5.0
#: Edges after the spin-down that make a SENSOR_FAULT (one may be a shaft settling).
OFF_PULSES = 2


def _hall_while_off(engine: Engine, rig: GranularRig) -> None:
    """The Hall health check; ``rig`` is ``engine.rig``, a granular one."""
    s, now = rig.state, engine.now_s
    if (engine.driving and s.voltage_v > 0.0) or "hand_turn" in getattr(rig, "expect", ()):
        # (commissioning asks the technician to turn the shaft by hand)
        engine._off_since = None
        return
    if engine._off_since is None:
        engine._off_since, engine._off_pulses0 = now, s.shaft_pulses
        return
    if now - engine._off_since < SPIN_DOWN_S:
        engine._off_pulses0 = s.shaft_pulses
        return
    extra = s.shaft_pulses - engine._off_pulses0
    if extra >= OFF_PULSES:
        engine.alarms.raise_alarm(
            "SENSOR_FAULT", Msg("{pulses} shaft pulses with the motor off for {off_s:.0f} s "
                                "(Hall sensor or magnet fault, or the shaft turned by hand)",
                                pulses=extra, off_s=now - engine._off_since), now)
        engine._off_pulses0 = s.shaft_pulses


def check_granular_safety(engine: Engine) -> None:
    """Run the checks for this cycle; raises alarms and stops the engine as needed."""
    if not isinstance(engine.rig, GranularRig):
        return
    s, a, now = engine.rig.state, engine.cfg.alarms, engine.now_s
    if s.plc_watchdog and engine.driving and "watchdog_trip" not in getattr(
            engine.rig, "expect", ()):
        # A trip is stop-class whatever DEVICE_ERROR usually is (Engine.trip).
        engine.trip("DEVICE_ERROR", Msg("PLC heartbeat watchdog tripped: the PLC forced 0 V"))
        return
    _hall_while_off(engine, engine.rig)
    stop_v = engine.rig.calibration.stop_voltage_v
    # Near the stop threshold the motor may rightly not turn (the n(Vc) stop search
    # probes exactly there): stall is judged only clearly above it.
    motor_on = engine.driving and s.voltage_v > stop_v + 0.5
    if not motor_on:
        engine._motor_on_since = None
    else:
        if engine._motor_on_since is None:
            engine._motor_on_since = now  # a (re)start: the first edge takes a while
        expected = 60.0 / (4 * max(s.target_speed_rpm, 1.0))
        limit = max(a.stall_timeout_s, 3 * expected + 1.0)
        since = s.seconds_since_edge if s.seconds_since_edge is not None else 1e9
        no_edge = min(since, now - engine._motor_on_since)
        if no_edge > limit:
            engine.trip("STALL", Msg("motor commanded {voltage_v:.2f} V but no shaft pulse for "
                                     "{no_edge_s:.1f} s (stall or empty hopper)",
                                     voltage_v=s.voltage_v, no_edge_s=no_edge))
            return
    g = s
    if max(g.speed_1_kmh, g.speed_2_kmh) > 0.5 and "hand_turn" not in getattr(
            engine.rig, "expect", ()):  # commissioning turns one roller at a time
        hi = max(g.speed_1_kmh, g.speed_2_kmh)
        pct = abs(g.speed_1_kmh - g.speed_2_kmh) / hi * 100
        if pct > a.wheel_disagree_pct:
            engine._disagree_since = engine._disagree_since or now
            if now - engine._disagree_since > 2.0:
                engine.alarms.raise_alarm(
                    "WHEEL_DISAGREE",
                    Msg("wheel sensors disagree by {pct:.0f} % ({speed_1_kmh:.2f} vs "
                        "{speed_2_kmh:.2f} km/h)",
                        pct=pct, speed_1_kmh=g.speed_1_kmh, speed_2_kmh=g.speed_2_kmh),
                    now,
                )
        else:
            engine._disagree_since = None
    if s.target_limited and engine.driving:
        engine.alarms.raise_alarm("TARGET_LIMITED", message_for(s.target_limited), now)
    if abs(s.target_flow_g_min - engine._last_target_flow) > 0.01 * max(
        engine._last_target_flow, 1.0
    ):
        engine._target_since_s = now  # a new target: give the loop time to get there
    engine._last_target_flow = s.target_flow_g_min
    # In a procedure the procedure itself judges steadiness (and flags the point).
    if (
        engine.driving
        and engine.mode != "procedure"
        and s.target_flow_g_min > 0
        and now - engine._target_since_s > 3.0
    ):
        err = abs(s.flow_g_min - s.target_flow_g_min) / s.target_flow_g_min * 100
        if err > a.off_rate_pct:
            engine._off_rate_since = engine._off_rate_since or now
            if now - engine._off_rate_since > a.off_rate_time_s:
                engine.alarms.raise_alarm(
                    "OFF_RATE",
                    Msg("flow {flow_g_min:.0f} g/min is {error_pct:.0f} % off the target "
                        "{target_g_min:.0f} g/min",
                        flow_g_min=s.flow_g_min, error_pct=err,
                        target_g_min=s.target_flow_g_min),
                    now,
                )
        else:
            engine._off_rate_since = None


def sensor_sanity(engine: Engine, rejected: Msg | None) -> None:
    """A rejected read (``rejected``: why) is a SENSOR_FAULT (one alarm per episode, every
    cycle flagged in its row); so is a counter re-base. ``alarms.comms_fail_cycles`` in a
    row trip the run: the loop is blind."""
    if rejected is None:
        engine._rejected_cycles = 0
        if engine.rig.rebased:
            engine.alarms.raise_alarm("SENSOR_FAULT", Msg("PLC counters re-based after "
                                                          "implausible reads (a reset counter)"),
                                      engine.now_s)
        return
    engine.alarms.raise_alarm("SENSOR_FAULT", rejected, engine.now_s)
    engine._rejected_cycles += 1
    if engine._rejected_cycles >= engine.cfg.alarms.comms_fail_cycles and engine.driving:
        engine.trip("SENSOR_FAULT", Msg("{reads} implausible reads in a row, run stopped; the "
                                        "last: {rejected}",
                                        reads=engine._rejected_cycles, rejected=rejected))


def supervise_simulator(engine: Engine) -> None:
    """A dead simulator thread takes the bench to the safe state, latched: its devices
    have gone silent (devices.sim.bench), and DEVICE_ERROR says why (once)."""
    sim = engine.devices.sim
    if sim is None or sim.failure is None or engine._sim_failure_seen:
        return
    engine._sim_failure_seen = True
    engine.trip("DEVICE_ERROR", message_for(sim.failure))
