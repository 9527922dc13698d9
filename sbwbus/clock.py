"""Injected clocks: the same app code runs in real time, in lockstep and over a recorded log.

A :class:`Clock` tells the time and waits for an absolute deadline, giving up early when a
stop :class:`threading.Event` is set (the CLI's SIGINT/SIGTERM handlers set it).

- :class:`MonotonicClock` — real time, ``time.monotonic``; waits on the stop event, so a
  signal ends the wait at once;
- :class:`FakeClock` — time moves only when told (:meth:`FakeClock.advance`,
  :meth:`FakeClock.set`, or a wait, which jumps straight to the deadline).  Tests and the
  lockstep use it: nothing sleeps.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Protocol


class Clock(Protocol):
    """What :class:`sbwbus.runner.PeriodicRunner` needs of a clock."""

    def now(self) -> float:
        """Current time [s] on this clock's time base (monotonic)."""
        ...

    def sleep_until(self, deadline_s: float, stop: threading.Event) -> bool:
        """Wait until ``now() >= deadline_s``; return ``False`` at once when ``stop`` is set."""
        ...


class MonotonicClock:
    """Real time from ``time.monotonic``; waits on the stop event (interruptible)."""

    __slots__ = ()

    def now(self) -> float:
        """Seconds of the system's monotonic clock."""
        return time.monotonic()

    def sleep_until(self, deadline_s: float, stop: threading.Event) -> bool:
        """Wait for the absolute ``deadline_s``; ``False`` when ``stop`` was set meanwhile."""
        remaining = deadline_s - time.monotonic()
        while remaining > 0.0:
            if stop.wait(remaining):
                return False
            remaining = deadline_s - time.monotonic()
        return not stop.is_set()


class FakeClock:
    """A clock that moves only when told; a wait jumps to the deadline.

    Parameters
    ----------
    start_s:
        Initial time [s].

    Attributes
    ----------
    waits:
        Number of :meth:`sleep_until` calls (tests read it).
    """

    __slots__ = ("_now_s", "waits")

    def __init__(self, start_s: float = 0.0) -> None:
        self._now_s = float(start_s)
        self.waits = 0

    def now(self) -> float:
        """The current fake time [s]."""
        return self._now_s

    def advance(self, dt_s: float) -> float:
        """Move time forward by ``dt_s`` >= 0 and return the new time.

        Raises
        ------
        ValueError
            ``dt_s`` negative or not finite.
        """
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"FakeClock.advance: dt_s = {dt_s!r} must be finite and >= 0")
        self._now_s += dt_s
        return self._now_s

    def set(self, t_s: float) -> None:
        """Move time to ``t_s``, which must not be earlier than now (the clock is monotonic).

        Raises
        ------
        ValueError
            ``t_s`` earlier than now or not finite.
        """
        if not (math.isfinite(t_s) and t_s >= self._now_s):
            raise ValueError(f"FakeClock.set: t_s = {t_s!r} must be finite and >= {self._now_s!r}")
        self._now_s = float(t_s)

    def sleep_until(self, deadline_s: float, stop: threading.Event) -> bool:
        """Jump to ``deadline_s`` (never back); ``False`` when ``stop`` is set."""
        self.waits += 1
        if stop.is_set():
            return False
        if deadline_s > self._now_s:
            self._now_s = deadline_s
        return True
