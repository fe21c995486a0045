"""How fast the engine's loop runs on the stepped clock (``--time-scale max``).

As fast as it computes while there is work; otherwise in real time:

* idle (stop mode, no procedure, no command waiting): one period of real time per
  cycle instead of spinning a core;
* a procedure waits for a person (a required input: a typed weight, a gate to set, a
  confirmation): the bench clock stands still (decision: the motor's state is frozen
  with it and nothing is recorded), while commands (the input itself, a stop, an abort)
  still run and telemetry still goes out every period of real time. Without this a
  technician reading the weigh form ran the bench on for hours of simulated time (18
  simulated hours in a 9-minute test, logs of hundreds of MB).

No Textual, no I/O of its own: functions of the :class:`app.engine.core.Engine`.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from app.engine.clock import Clock, SteppedClock

if TYPE_CHECKING:
    from app.engine.core import Engine

__all__ = ["held_for_operator", "hold_for_operator", "pace_idle", "time_scale"]


def time_scale(clock: Clock) -> float | str:
    """Bench time per real time: ``1.0``, a scaled clock's factor, or ``"max"``."""
    if isinstance(clock, SteppedClock):
        return "max"
    return float(getattr(clock, "scale", 1.0))


def held_for_operator(engine: Engine) -> bool:
    """True while the bench clock stands still for a person (see the module doc)."""
    if not isinstance(engine.clock, SteppedClock) or engine.procedure is None:
        return False
    request = engine.procedure.awaiting
    return request is not None and request.required


def hold_for_operator(engine: Engine) -> None:
    """One paused period: real time passes, engine time does not; commands run and
    telemetry goes out as in a cycle."""
    time.sleep(engine.cfg.controller.sample_time_s)
    engine.run_commands()
    engine.publish_telemetry()


def pace_idle(engine: Engine) -> None:
    """After a cycle of an idle engine on the stepped clock: wait one period."""
    if (isinstance(engine.clock, SteppedClock) and engine.mode == "stop"
            and engine.procedure is None and engine.commands_waiting == 0):
        time.sleep(engine.cfg.controller.sample_time_s)
