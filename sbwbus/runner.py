"""One thread, absolute deadlines: the periodic loop of both processes.

Slot ``k`` is due at ``start + k * period`` (the absolute deadline; computing it from ``k``
rather than by repeated ``deadline += period`` additions is the same schedule without float
drift).  Rules:

- the tick of slot ``k`` is called as ``tick(k, k * period)`` once its deadline is reached;
- an *overrun* is a slot that cannot start before the next slot is due: when a tick ends after
  the next deadline (or the thread wakes up more than a period late), every slot whose deadline
  has passed is counted in :attr:`LoopStats.overruns` and skipped — the loop rejoins the grid
  at the next slot, there is never a burst of catch-up ticks;
- the release jitter (start of the tick minus its deadline) and the execution time of every
  tick are measured with the same clock and kept in :class:`LoopStats`;
- the loop ends when the stop event is set (SIGINT/SIGTERM in the CLIs) or after
  ``max_slots`` slots.

The runner holds no state of its own beyond the schedule; the app's ``tick`` does the work.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import math
import signal
import threading
from collections.abc import Callable, Iterator

from sbwbus.clock import Clock
from sbwbus.errors import ConfigError

Tick = Callable[[int, float], object]


@dataclasses.dataclass(slots=True)
class LoopStats:
    """Measured loop health (read by the ECU health frame).

    Attributes
    ----------
    ticks:
        Ticks run.
    overruns:
        Slots skipped because their deadline passed before the loop could run them.
    worst_exec_s, last_exec_s:
        Longest and latest execution time of one tick [s].
    max_jitter_s, jitter_sum_s:
        Largest and summed release jitter (tick start minus deadline) [s].
    """

    ticks: int = 0
    overruns: int = 0
    worst_exec_s: float = 0.0
    last_exec_s: float = 0.0
    max_jitter_s: float = 0.0
    jitter_sum_s: float = 0.0

    @property
    def mean_jitter_s(self) -> float:
        """Mean release jitter [s] (0 before the first tick)."""
        return self.jitter_sum_s / self.ticks if self.ticks else 0.0

    def summary(self) -> str:
        """One line for the end of a run."""
        return (f"ticks={self.ticks} overruns={self.overruns} "
                f"worst_exec={self.worst_exec_s * 1e6:.0f}us "
                f"jitter mean={self.mean_jitter_s * 1e6:.0f}us max={self.max_jitter_s * 1e6:.0f}us")


class PeriodicRunner:
    """Call ``tick(k, t)`` at absolute deadlines on one thread.

    Parameters
    ----------
    period_s:
        Slot period [s], finite and > 0.
    tick:
        ``tick(k, t_s)``: slot index and its nominal time ``k * period_s`` [s].
    clock:
        :class:`~sbwbus.clock.MonotonicClock` in real time, :class:`~sbwbus.clock.FakeClock`
        in tests.
    stop:
        The loop ends when it is set.
    stats:
        Where to record the measurements (the ECU app reads the same object); a new one when
        omitted.
    max_slots:
        End after this many slots (run or skipped); ``None`` runs until ``stop``.

    Raises
    ------
    ConfigError
        ``period_s`` not finite and > 0, or ``max_slots`` negative.
    """

    def __init__(self, period_s: float, tick: Tick, clock: Clock, stop: threading.Event,
                 stats: LoopStats | None = None, max_slots: int | None = None) -> None:
        if isinstance(period_s, bool) or not isinstance(period_s, (int, float)) \
                or not (math.isfinite(period_s) and period_s > 0.0):
            raise ConfigError(f"period = {period_s!r} s must be finite and > 0", "PeriodicRunner")
        if max_slots is not None and max_slots < 0:
            raise ConfigError(f"max_slots = {max_slots!r} must be >= 0", "PeriodicRunner")
        self.period_s = float(period_s)
        self.tick = tick
        self.clock = clock
        self.stop = stop
        self.stats = stats if stats is not None else LoopStats()
        self.max_slots = max_slots

    def run(self) -> LoopStats:
        """Run until ``stop`` is set or ``max_slots`` slots have passed; return the stats."""
        clock, stop, stats, period = self.clock, self.stop, self.stats, self.period_s
        start = clock.now()
        limit = self.max_slots
        slot = 0
        while limit is None or slot < limit:
            deadline = start + slot * period
            if not clock.sleep_until(deadline, stop):
                break
            begin = clock.now()
            late = math.floor((begin - deadline) / period)
            if late > 0:                          # woke up after later deadlines had passed
                stats.overruns += late
                slot += late
                if limit is not None and slot >= limit:
                    break
                deadline = start + slot * period
            self.tick(slot, slot * period)
            end = clock.now()
            self._record(begin - deadline, end - begin)
            slot += 1
            next_deadline = start + slot * period
            if end > next_deadline:               # overran into the next slot(s): skip them
                missed = math.floor((end - next_deadline) / period) + 1
                stats.overruns += missed
                slot += missed
        return stats

    def _record(self, jitter_s: float, exec_s: float) -> None:
        stats = self.stats
        stats.ticks += 1
        stats.last_exec_s = exec_s
        if exec_s > stats.worst_exec_s:
            stats.worst_exec_s = exec_s
        stats.jitter_sum_s += jitter_s
        if jitter_s > stats.max_jitter_s:
            stats.max_jitter_s = jitter_s


@contextlib.contextmanager
def frozen_heap() -> Iterator[int]:
    """Within the block, the objects alive at its start are out of the cyclic collector's reach.

    A full (generation 2) collection traverses every tracked object: with NumPy, SciPy, numba,
    cantools and the tables loaded that is ~65 k objects and ~35 ms natively (~100 ms in the
    test VM's 1000 MIPS guest) -- several 10 ms slots, tens of 1 ms slots, whenever the collector
    decides to run.  Collecting once and then :func:`gc.freeze` moves the start-up heap into the
    permanent generation, so later collections only traverse what the loop itself allocates
    (microseconds).  Reference counting still frees everything; only cycles created before the
    block and broken inside it wait for the end of the block.  Yields the number of frozen
    objects; the heap is unfrozen on exit (in-process callers such as tests get it back).
    """
    gc.collect()
    gc.freeze()
    try:
        yield gc.get_freeze_count()
    finally:
        gc.unfreeze()


@contextlib.contextmanager
def stop_on_signals(stop: threading.Event,
                    signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)
                    ) -> Iterator[threading.Event]:
    """Within the block, SIGINT/SIGTERM set ``stop`` (a clean end); the old handlers return
    after.  Must be entered in the main thread (Python delivers signals there only)."""
    previous = {number: signal.signal(number, lambda _number, _frame: stop.set())
                for number in signals}
    try:
        yield stop
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
