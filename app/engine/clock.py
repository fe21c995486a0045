"""Clocks shared by the engine schedule, the simulator physics and procedure timers.

All times are in seconds (``float``) on a monotonic axis; only differences are meaningful.
Three implementations of the ``Clock`` protocol:

* ``RealClock``  - ``time.monotonic``; ``sleep_until`` is plain ``time.sleep``. No busy
  spinning in the last millisecond: on the development machine ``time.sleep`` overshoots a
  5 ms wait by 0.16 ms (p50) / 0.23 ms (p99) / 0.6 ms (max), negligible against a 100 ms
  cycle, and spinning would burn a core for nothing.
* ``ScaledClock`` - simulated time running ``scale`` times faster than real time (``scale``
  < 1 runs slower); sleeping ``d`` simulated seconds sleeps ``d / scale`` real seconds.
* ``SteppedClock`` - for ``--time-scale max`` and for tests (``FakeClock`` is the same
  class): time stands still until someone sleeps; ``sleep_until(t)`` jumps to ``t`` at once
  and calls the registered ``on_advance(t_s)`` listeners so the simulator can step its
  physics in lockstep. ``advance(dt_s)`` moves time without a sleep, which is how tests
  model a stalled cycle.

``is_simulated`` is True when the clock does not run in real time (scaled or stepped):
wall-clock timeouts toward hardware then make no sense, and only the simulated bench may
be driven by such a clock (``make_clock`` enforces it).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

from app.engine._checks import finite, positive
from control.text import Msg

__all__ = [
    "Clock",
    "FakeClock",
    "RealClock",
    "ScaledClock",
    "SteppedClock",
    "TIME_SCALE_RANGE",
    "make_clock",
    "parse_time_scale",
]

#: Allowed numeric ``time_scale`` (times real time), besides ``"max"``. Decision: up to
#: 10x, where the simulated bench is still the bench. A scaled clock runs the devices'
#: exchanges in real time, so every millisecond of Modbus latency is ``scale`` ms of
#: bench time: measured on the development machine (one 719 g/min catch) 0 overruns at
#: 5x, 1 of 71 cycles at 10x, 7 of 65 at 20x and every cycle at 50x (the control
#: then differs from a real bench). ``"max"`` is exact at any speed (lockstep: time
#: stands still during an exchange). Below 0.1 a 20 s catch takes over 3 minutes.
TIME_SCALE_RANGE = (0.1, 10.0)


@runtime_checkable
class Clock(Protocol):
    """Monotonic time source in seconds with a sleep that targets an absolute time."""

    @property
    def is_simulated(self) -> bool:
        """True when this clock does not run at real time (scaled or stepped)."""
        ...

    def now_s(self) -> float:
        """Current time in seconds (monotonic; origin arbitrary)."""
        ...

    def sleep_until(self, t_s: float) -> None:
        """Return once ``now_s() >= t_s``; returns at once if ``t_s`` is already past."""
        ...


class RealClock:
    """Real time: ``time.monotonic`` seconds; ``sleep_until`` sleeps with ``time.sleep``."""

    is_simulated = False

    def now_s(self) -> float:
        """``time.monotonic()`` in seconds."""
        return time.monotonic()

    def sleep_until(self, t_s: float) -> None:
        """Sleep until ``time.monotonic() >= t_s`` (seconds)."""
        t_s = finite("t_s", t_s)
        # time.sleep may return early on some platforms (and did before PEP 475 on
        # signals), so loop until the deadline has really passed.
        while (remaining_s := t_s - time.monotonic()) > 0.0:
            time.sleep(remaining_s)

    def __repr__(self) -> str:
        return "RealClock()"


class ScaledClock:
    """Simulated time = ``start_s + scale * (real seconds since construction)``.

    ``scale`` > 1 runs faster than real time (2.0: one real second is two simulated
    seconds); ``scale`` < 1 runs slower. ``sleep_until`` sleeps the real interval
    ``(t_s - now_s()) / scale``.
    """

    is_simulated = True

    def __init__(self, scale: float, start_s: float = 0.0) -> None:
        self.scale = positive("scale", scale)
        self._start_s = finite("start_s", start_s)
        self._t0_real_s = time.monotonic()

    def now_s(self) -> float:
        """Simulated seconds."""
        return self._start_s + self.scale * (time.monotonic() - self._t0_real_s)

    def sleep_until(self, t_s: float) -> None:
        """Sleep until simulated time reaches ``t_s`` (seconds)."""
        t_s = finite("t_s", t_s)
        # Converting the target to the real axis once avoids accumulating rounding
        # from repeated scale multiplications.
        target_real_s = self._t0_real_s + (t_s - self._start_s) / self.scale
        while (remaining_s := target_real_s - time.monotonic()) > 0.0:
            time.sleep(remaining_s)

    def __repr__(self) -> str:
        return f"ScaledClock(scale={self.scale:g})"


class SteppedClock:
    """Time that advances only when the loop sleeps (``--time-scale max``) or by hand.

    ``sleep_until(t_s)`` sets the time to ``t_s`` immediately (never backwards) and then
    calls every listener registered with ``add_listener`` with the new time, in
    registration order, on the sleeping thread. A listener must not sleep on this clock
    itself (that is reported as a ``RuntimeError``).
    """

    is_simulated = True

    def __init__(self, start_s: float = 0.0) -> None:
        self._now_s = finite("start_s", start_s)
        self._listeners: list[Callable[[float], None]] = []
        self._lock = threading.Lock()
        self._advancing = False

    def now_s(self) -> float:
        """Current stepped time in seconds."""
        return self._now_s

    def sleep_until(self, t_s: float) -> None:
        """Jump to ``t_s`` seconds (no-op if already past) and notify listeners."""
        t_s = finite("t_s", t_s)
        if t_s > self._now_s:
            self._move_to(t_s)

    def advance(self, dt_s: float) -> None:
        """Move time forward by ``dt_s`` seconds (>= 0), notifying listeners if it moved."""
        dt_s = finite("dt_s", dt_s)
        if dt_s < 0.0:
            raise ValueError(Msg("dt_s must be >= 0 (time never goes backwards), got {dt_s:g}",
                                 dt_s=dt_s))
        if dt_s > 0.0:
            self._move_to(self._now_s + dt_s)

    def add_listener(self, on_advance: Callable[[float], None]) -> None:
        """Register ``on_advance(t_s)``, called after every forward step with the new time."""
        if not callable(on_advance):
            raise TypeError(Msg("on_advance must be callable, got {on_advance!r}",
                                on_advance=on_advance))
        with self._lock:
            self._listeners.append(on_advance)

    def remove_listener(self, on_advance: Callable[[float], None]) -> None:
        """Unregister a listener added with ``add_listener``; ``ValueError`` if unknown."""
        with self._lock:
            try:
                self._listeners.remove(on_advance)
            except ValueError:
                raise ValueError(Msg("on_advance {on_advance!r} is not registered",
                                     on_advance=on_advance)) from None

    def _move_to(self, t_s: float) -> None:
        with self._lock:
            if self._advancing:
                raise RuntimeError(Msg("an on_advance listener tried to move the SteppedClock"))
            self._advancing = True
            listeners = list(self._listeners)
        try:
            self._now_s = t_s
            for listener in listeners:
                listener(t_s)
        finally:
            self._advancing = False

    def __repr__(self) -> str:
        return f"SteppedClock(now_s={self._now_s!r})"


FakeClock = SteppedClock
"""Manually advanced clock for tests: the same class as ``SteppedClock``."""


def make_clock(time_scale: float | str | None, simulated: bool) -> Clock:
    """The clock for a bench session.

    ``time_scale`` (:func:`parse_time_scale`): ``None`` or 1 -> real time; a number in
    :data:`TIME_SCALE_RANGE` -> ``ScaledClock``; ``"max"`` -> ``SteppedClock`` (as fast as the loop can compute). Numeric strings from a
    command line (``"2"``, ``"0.5"``) are accepted. Any ``time_scale`` other than 1 needs
    ``simulated=True``: real devices always run in real time.
    """
    if not isinstance(simulated, bool):
        raise ValueError(Msg("simulated must be True or False, got {simulated!r}",
                             simulated=simulated))
    scale = parse_time_scale(time_scale)
    if scale == 1.0:
        return RealClock()
    if not simulated:
        raise ValueError(
            Msg("Real devices always run in real time: time_scale={time_scale!r} needs the "
                "simulated bench (use time_scale 1 or omit it)",
                time_scale=time_scale)
        )
    if scale == "max":
        return SteppedClock()
    return ScaledClock(float(scale))


def parse_time_scale(time_scale: float | str | None, name: str = "time_scale") -> float | str:
    """``time_scale`` as ``1.0`` (``None``: real time), a float within
    :data:`TIME_SCALE_RANGE` or ``"max"``; numeric strings (``"2"``, ``" MAX "``) are
    accepted. ``ValueError`` naming ``name`` and the allowed values otherwise."""
    lo, hi = TIME_SCALE_RANGE

    def refused() -> ValueError:
        return ValueError(Msg("{name} must be 'max' or a number within [{lo:g}, {hi:g}] "
                              "(times real time), got {time_scale!r}",
                              name=name, lo=lo, hi=hi, time_scale=time_scale))
    if time_scale is None:
        return 1.0
    if isinstance(time_scale, str):
        word = time_scale.strip().lower()
        if word == "max":
            return "max"
        try:
            scale = float(word)
        except ValueError:
            raise refused() from None
    elif isinstance(time_scale, bool) or not isinstance(time_scale, int | float):
        raise refused()
    else:
        scale = float(time_scale)
    if not (math.isfinite(scale) and lo <= scale <= hi):
        raise refused()
    return scale
