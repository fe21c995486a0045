"""Scheduling of the engine's loop thread and the garbage collector around its cycles.

With another busy process on the bench PC's 2 CPUs the loop's lateness went from 0.4 ms
p99 to ~50 ms (max 123 ms, one overrun). Two remedies, both only in the engine's own
process (``fertibench engine``), never in a process that embeds the engine (tests):

* :func:`acquire_realtime` -- SCHED_FIFO for the *calling thread* only (the loop), with
  SCHED_RESET_ON_FORK so no child process inherits it. Threads started later by this
  thread would inherit it, so it is called after every other thread of the engine is up,
  and the loop starts none. Never with the stepped clock (``--time-scale max``): that
  loop runs flat out, and a real-time thread that spins starves the machine. Where
  SCHED_FIFO is not permitted the thread asks for nice -10, else runs as it is; the
  answer says what was granted, for ``status``.
* :class:`GcPacer` -- the collector is frozen (everything alive at start-up is never
  scanned again) and disabled; the loop runs the young generations after a cycle's work,
  in its idle time, and a full collection every few minutes.
"""

from __future__ import annotations

import gc
import os
import threading

from control.text import Msg

NICE = -10


def acquire_realtime(priority: int) -> Msg:
    """Ask for SCHED_FIFO ``priority`` (1-99) for the calling thread; returns what was
    granted ("SCHED_FIFO 10", "nice -10", "normal (...why...)")."""
    if priority <= 0:
        return Msg("normal (controller.realtime_priority = 0)")
    why = Msg("SCHED_FIFO not available on this system")
    setsched = getattr(os, "sched_setscheduler", None)
    if setsched is not None:
        try:
            policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
            setsched(0, policy, os.sched_param(priority))
            return Msg("SCHED_FIFO {priority}", priority=priority)
        except OSError as exc:
            why = Msg("SCHED_FIFO not permitted ({error})", error=exc.strerror or str(exc))
    try:
        # Linux nice values are per thread: the native id names only the loop thread.
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), NICE)
        return Msg("nice {nice} ({why})", nice=NICE, why=why)
    except (OSError, AttributeError) as exc:
        return Msg("normal ({why}; nice {nice} not permitted: {exc})", why=why, nice=NICE,
                   exc=str(exc))


class GcPacer:
    """Garbage collection outside the cycles (module docstring). ``after_cycle`` is
    called once per cycle, after its work and before waiting for the next one."""

    YOUNG_EVERY = 10  # cycles between collections of generations 0 and 1
    FULL_EVERY = 3000  # cycles between full collections (5 min at 100 ms)

    def __init__(self) -> None:
        self._count = 0
        self.active = False

    def start(self) -> None:
        gc.collect()
        gc.freeze()
        gc.disable()
        self.active = True

    def after_cycle(self) -> None:
        if not self.active:
            return
        self._count += 1
        if self._count % self.FULL_EVERY == 0:
            gc.collect()
        elif self._count % self.YOUNG_EVERY == 0:
            gc.collect(1)

    def stop(self) -> None:
        if self.active:
            self.active = False
            gc.unfreeze()
            gc.enable()
