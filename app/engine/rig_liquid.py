"""The liquid rig's per-cycle I/O and control: flowmeter in, VFD frequency out.

Same contract as :class:`app.engine.rigs.GranularRig` (read / compute / write / safe /
telemetry); targets are a flow [m^3/h] below the pump limit or a direct frequency.

The VFD's own comms-loss stop (devices.vfd) is written and read back before each run
starts: a drive that does not take it refuses the run (the pump would keep running on a
pulled cable); a drive without the parameter runs with a warning in the telemetry. The
first exchange of every cycle reads the drive's output frequency, so its time-out only
runs out when the link is gone.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.config import Config, controller_kind
from app.engine.alarms import message_for
from app.engine.ipc_schema import LiquidTargetKind, LiquidTelemetry
from app.engine.rigs import CommandRefused
from control.bppid import BPPIDController, random_weights
from control.calibration import Calibration
from control.cohen_coon import cohen_coon_for
from control.pid import PID, IncrementalPID
from control.plants import LiquidLine
from control.schedule import GainSchedule
from control.text import Msg
from devices.errors import DeviceConfigError
from devices.factory import DeviceSet
from devices.vfd import CommsLossStop


@dataclass
class LiquidState:
    flow_m3_h: float = 0.0
    target_flow_m3_h: float = 0.0
    frequency_hz: float = 0.0
    command_m3_h: float = 0.0
    vfd_output_hz: float | None = None
    comms_loss_stop: Msg = Msg("not checked yet")
    true_flow_m3_h: float | None = None  # the simulated line's truth (None: real devices)


def comms_loss_text(got: CommsLossStop) -> Msg:
    """What the drive's comms-loss stop does (telemetry's ``comms_loss_stop``), the
    English of ``CommsLossStop.describe`` with its code."""
    if not got.supported:
        return Msg("no comms-loss stop on this drive: only the PC can stop the pump")
    if not got.stops:
        return Msg("comms-loss stop OFF (treatment {treatment}, time-out {timeout_s:g} s): a "
                   "pulled cable leaves the pump running",
                   treatment=got.treatment, timeout_s=got.timeout_s)
    return Msg("comms-loss stop on: stops {timeout_s:g} s after the link goes quiet",
               timeout_s=got.timeout_s)


class ControllerPreparing(CommandRefused):
    """The requested controller needs a computation still running off the loop; the
    same request succeeds once it has finished."""


class LiquidRig:
    """Flowmeter + VFD-driven hose pump; PID (Cohen-Coon from L9), BP-PID or BA-BP-PID.

    Controller decisions: ``pid`` uses the Cohen-Coon gains from the formula (the
    printed ones are unstable, DOMAIN §2) as an incremental PID, ``pid-positional`` the
    same gains as a positional PID with derivative on the measurement; ``bp-pid`` starts from
    random weights drawn with the simulator seed; ``ba-bp-pid`` from the weights the bat
    algorithm finds for this seed -- at start-up when configured (a few seconds at paper
    scale, before the loop runs), else the first time it is selected, off the loop
    (:meth:`_bat_weights`: a control cycle is never late for it).
    """

    rig = "liquid"
    rebased = False  # no counters to re-base (the granular rig's control.sanity)

    def __init__(self, cfg: Config, devices: DeviceSet, *,
                 plant_model: dict[str, Any] | None = None,
                 blocking_compute: bool = False) -> None:
        assert devices.flowmeter is not None and devices.vfd is not None
        self.cfg = cfg
        self.sim = devices.sim
        self.flowmeter = devices.flowmeter
        self.vfd = devices.vfd
        #: The active identified model (app.engine.plant_models) or None: the line the
        #: Cohen-Coon gains are computed for (the paper's without one).
        self.plant_model = plant_model
        self.line = self._line()
        self.max_hz = devices.vfd.settings.max_frequency_hz
        self.target_kind = "none"
        self.target_value = 0.0
        self.state = LiquidState()
        self._running = False
        self.program_ok = True  # no PLC program on this rig (app.engine.core checks it)
        self.expect: set[str] = set()
        self._bp_weights: np.ndarray | None = None  # BP-PID's random initial weights
        self._ba_weights: np.ndarray | None = None  # the bat algorithm's (tuned once)
        #: Engine time stands still while a computation runs (the stepped clock): the bat
        #: algorithm may then run in the loop. Otherwise, after start-up, it runs on its
        #: own worker thread and ba-bp-pid is refused until its weights exist.
        self.blocking_compute = blocking_compute
        self._ba_future: Future | None = None
        self._ba_pool: ThreadPoolExecutor | None = None
        self._started = False
        self.controller = self._make_controller()
        self._started = True

    def _line(self) -> LiquidLine:
        m = self.plant_model
        if not m or m.get("rig") != "liquid":
            return LiquidLine()
        return LiquidLine(gain=float(m["gain"]), delay_s=float(m["delay_s"]),
                          lag_s=float(m["lag_s"]))

    def _make_controller(self) -> Any:
        ts = self.cfg.controller.sample_time_s
        kind = controller_kind(self.cfg)
        limits = (0.0, self.line.pump_max_m3_h)
        if kind == "pid":
            kp, ki, kd = cohen_coon_for(self.line).gains.to_per_sample(ts)
            return IncrementalPID(kp, ki, kd, output_limits=limits)
        if kind == "pid-positional":
            # The fair baseline (control.liquid_loop.simulate_positional_pid): no
            # derivative kick, no clamp cancelling the proportional action.
            return PID(cohen_coon_for(self.line).gains, output_limits=limits,
                       derivative_on="measurement", anti_windup="conditional")
        if kind == "bp-pid":
            if self._bp_weights is None:
                self._bp_weights = random_weights(np.random.default_rng(self.cfg.simulator.seed))
            return BPPIDController(self._bp_weights, sample_time_s=ts, output_limits=limits)
        if kind == "ba-bp-pid":
            return BPPIDController(self._bat_weights(ts), sample_time_s=ts,
                                   output_limits=limits)
        raise CommandRefused(Msg("controller.kind: {kind!r} runs on the granular rig only; the "
                                 "liquid rig takes 'pid', 'pid-positional', 'bp-pid' or "
                                 "'ba-bp-pid'",
                                 kind=kind))

    def _bat_weights(self, ts: float) -> np.ndarray:
        """The bat algorithm's initial weights (seed: the simulator's), tuned once: in the
        caller at start-up or on the stepped clock; otherwise off the control loop (about
        8 s of both CPUs), :class:`ControllerPreparing` until they exist."""
        from control.bat import tune_ba_bp_pid

        if self._ba_weights is not None:
            return self._ba_weights
        seed = self.cfg.simulator.seed
        if not self._started or self.blocking_compute:
            self._ba_weights = tune_ba_bp_pid(seed, sample_time_s=ts).weights
            return self._ba_weights
        self.prepare("ba-bp-pid")
        assert self._ba_future is not None
        if not self._ba_future.done():
            raise ControllerPreparing(
                Msg("controller.kind: 'ba-bp-pid' needs the bat algorithm's initial weights, "
                    "now being computed off the control loop (about 10 s): select it again then"))
        future, self._ba_future = self._ba_future, None
        self.close()
        self._ba_weights = future.result().weights  # a failed tuning raises here
        return self._ba_weights

    def prepare(self, kind: str) -> None:
        """Start what controller ``kind`` needs off the loop, if anything (the bat
        algorithm's weights for ``ba-bp-pid``), so that selecting it later is quick."""
        if kind != "ba-bp-pid" or self._ba_weights is not None or self.blocking_compute \
                or self._ba_future is not None:
            return
        from control.bat import tune_ba_bp_pid

        self._ba_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="bat")
        self._ba_future = self._ba_pool.submit(tune_ba_bp_pid, self.cfg.simulator.seed,
                                               sample_time_s=self.cfg.controller.sample_time_s)

    def close(self) -> None:
        """Wait for a bat-algorithm tuning still running (engine teardown)."""
        if self._ba_pool is not None:
            self._ba_pool.shutdown(wait=True, cancel_futures=True)
            self._ba_pool = None

    def reconfigure(self, cfg: Config, calibration: Calibration | None,
                    schedule: GainSchedule | None) -> None:
        """New parameters: a fresh controller (``calibration`` and ``schedule`` are the
        granular rig's; unused here) on the line of :attr:`plant_model`."""
        self.cfg = cfg
        self.line = self._line()
        self.controller = self._make_controller()

    def reset(self) -> None:
        """A fresh controller for a new run (BP networks restart from their initial
        weights; the bat algorithm is not run again)."""
        self.controller = self._make_controller()

    def set_target(self, kind: LiquidTargetKind, value: float) -> None:
        if kind == "flow_m3_h":
            hi = self.line.pump_max_m3_h
            if not 0.0 < value < hi:
                raise CommandRefused(Msg("flow_m3_h must be within (0, {hi:g}) m^3/h (pump "
                                         "limit), got {value:g}",
                                         hi=hi, value=value))
        elif kind == "frequency_hz":
            if not 0.0 <= value <= self.max_hz:
                raise CommandRefused(Msg("frequency_hz must be within [0, {max_hz:g}] Hz, got "
                                         "{value:g}",
                                         max_hz=self.max_hz, value=value))
        else:
            raise CommandRefused(Msg("unknown target kind {kind!r}", kind=kind))
        self.target_kind, self.target_value = kind, value

    def read(self, now_s: float = 0.0) -> None:
        """Read the flowmeter (``now_s``: engine time, unused here)."""
        self.state.flow_m3_h = self.flowmeter.read_flow_m3_h()
        self.state.true_flow_m3_h = None if self.sim is None else self.sim.true_flow_m3_h()

    def keepalive(self) -> None:
        """First exchange of every cycle: the drive's output frequency (the VFD's
        comms-loss stop sees its master alive; the telemetry its real state)."""
        if self.vfd.settings.output_frequency_register is not None:
            self.state.vfd_output_hz = self.vfd.read_output_frequency_hz()

    def held_output(self) -> float:
        """The frequency the VFD was last commanded [Hz]."""
        return self.state.frequency_hz

    def compute(self, dt_s: float) -> float:
        """Pump command as a frequency [Hz]."""
        s = self.state
        if self.target_kind == "frequency_hz":
            s.target_flow_m3_h = 0.0
            return self.target_value
        s.target_flow_m3_h = self.target_value
        if isinstance(self.controller, PID):  # per-second gains: the cycle's own period
            u = self.controller.update(self.target_value, s.flow_m3_h, dt_s)
        else:
            u = self.controller.update(self.target_value, s.flow_m3_h)
        s.command_m3_h = u
        return u / self.line.pump_max_m3_h * self.max_hz

    def write(self, frequency_hz: float, driving: bool) -> None:
        if driving:
            self.vfd.set_frequency_hz(min(max(frequency_hz, 0.0), self.max_hz))
            # RUN goes out with the first non-zero command (a procedure starts at 0 Hz
            # and commissioning checks the drive's run and stop one by one)
            if not self._running and (frequency_hz > 0.0 or self.target_kind != "frequency_hz"):
                self._arm_comms_loss_stop()
                self.vfd.run()
                self._running = True
            self.state.frequency_hz = frequency_hz
        elif self._running or self.state.frequency_hz:
            self.safe()

    def _arm_comms_loss_stop(self) -> None:
        try:
            got = self.vfd.configure_comms_loss_stop()
        except DeviceConfigError as exc:
            self.state.comms_loss_stop = message_for(exc)
            raise CommandRefused(Msg("{exc}; the run is refused (a pulled cable would leave "
                                     "the pump running)",
                                     exc=message_for(exc))) from None
        self.state.comms_loss_stop = comms_loss_text(got)

    def verify_program(self) -> None:
        """Nothing to check: no PLC program on this rig (the engine asks after every
        reconnection, app.engine.core)."""
        self.program_ok = True

    def stop_drive(self) -> None:
        """STOP to the drive and 0 Hz, staying in the run (commissioning's stop check);
        the next non-zero frequency sends RUN again."""
        self.set_target("frequency_hz", 0.0)
        self.safe()

    def safe(self) -> None:
        self._running = False
        self.state.frequency_hz = 0.0
        self.vfd.stop()
        self.vfd.set_frequency_hz(0.0)

    def telemetry(self) -> LiquidTelemetry:
        """This rig's telemetry keys (declared in app.engine.ipc_schema)."""
        s = self.state
        return {"target_flow_m3_h": s.target_flow_m3_h, "flow_m3_h": s.flow_m3_h,
                "frequency_hz": s.frequency_hz, "error_m3_h": s.target_flow_m3_h - s.flow_m3_h,
                "vfd_output_hz": s.vfd_output_hz, "comms_loss_stop": s.comms_loss_stop,
                "true_flow_m3_h": s.true_flow_m3_h}
