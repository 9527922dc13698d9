"""Clocks and the periodic runner: absolute deadlines, overruns skipped, jitter measured.

Everything runs on a FakeClock: a tick "takes time" by advancing it; nothing sleeps.
"""

from __future__ import annotations

import gc
import os
import signal
import threading

import pytest

from sbwbus.clock import FakeClock, MonotonicClock
from sbwbus.errors import ConfigError
from sbwbus.runner import LoopStats, PeriodicRunner, frozen_heap, stop_on_signals

PERIOD = 0.01


class LateClock(FakeClock):
    """Wakes up ``late_s`` after every deadline (a loaded OS)."""

    __slots__ = ("late_s",)

    def __init__(self, start_s: float, late_s: float) -> None:
        super().__init__(start_s)
        self.late_s = late_s

    def sleep_until(self, deadline_s, stop):
        ok = super().sleep_until(deadline_s, stop)
        self.advance(self.late_s)
        return ok


def run(ticks_cost, slots, clock=None, stop=None, late_wakeup_s=0.0):
    """Run ``slots`` slots; tick k costs ``ticks_cost(k)`` seconds of fake time."""
    clock = clock or LateClock(100.0, late_wakeup_s)
    calls = []

    def tick(k, t):
        calls.append((k, t, clock.now()))
        clock.advance(ticks_cost(k))

    runner = PeriodicRunner(PERIOD, tick, clock, stop or threading.Event(), max_slots=slots)
    return runner.run(), calls


def test_fake_clock_moves_only_when_told():
    clock = FakeClock(1.0)
    assert clock.now() == 1.0
    assert clock.advance(0.5) == 1.5
    clock.set(2.0)
    assert clock.sleep_until(3.0, threading.Event()) and clock.now() == 3.0
    assert clock.sleep_until(2.5, threading.Event()) and clock.now() == 3.0   # never back
    with pytest.raises(ValueError, match="must be finite and >= 3.0"):
        clock.set(2.0)
    with pytest.raises(ValueError, match="dt_s"):
        clock.advance(-1.0)


def test_fake_clock_wait_refuses_when_stopped():
    stop = threading.Event()
    stop.set()
    clock = FakeClock()
    assert clock.sleep_until(1.0, stop) is False and clock.now() == 0.0


def test_monotonic_clock_does_not_wait_for_a_past_deadline_and_honours_stop():
    clock = MonotonicClock()
    now = clock.now()
    assert clock.sleep_until(now - 1.0, threading.Event()) is True
    stop = threading.Event()
    stop.set()
    assert clock.sleep_until(now + 3600.0, stop) is False        # returns at once


def test_ticks_run_on_the_absolute_grid():
    stats, calls = run(lambda k: 0.002, slots=5)
    assert [k for k, _, _ in calls] == [0, 1, 2, 3, 4]
    assert [t for _, t, _ in calls] == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04])
    assert [now for *_, now in calls] == pytest.approx([100.0, 100.01, 100.02, 100.03, 100.04])
    assert stats.ticks == 5 and stats.overruns == 0
    assert stats.worst_exec_s == pytest.approx(0.002)
    assert stats.max_jitter_s == pytest.approx(0.0)


def test_long_run_has_no_drift():
    stats, calls = run(lambda k: 0.0001, slots=100_000)
    k, t, now = calls[-1]
    assert k == 99_999 and now == pytest.approx(100.0 + 99_999 * PERIOD, abs=1e-9)


def test_overrun_is_counted_and_the_missed_slot_skipped_without_a_burst():
    stats, calls = run(lambda k: 0.015 if k == 2 else 0.001, slots=8)
    # tick 2 runs 20..35 ms: slot 3 (30 ms) is missed, slot 4 runs at 40 ms on the grid
    assert [k for k, _, _ in calls] == [0, 1, 2, 4, 5, 6, 7]
    assert [now for *_, now in calls][3] == pytest.approx(100.04)
    assert stats.overruns == 1 and stats.ticks == 7
    assert stats.worst_exec_s == pytest.approx(0.015)


def test_a_long_stall_skips_every_missed_slot():
    stats, calls = run(lambda k: 0.0555 if k == 1 else 0.0, slots=10)
    assert [k for k, _, _ in calls] == [0, 1, 7, 8, 9]
    assert stats.overruns == 5


def test_release_jitter_is_measured():
    stats, calls = run(lambda k: 0.001, slots=4, late_wakeup_s=0.0003)
    assert stats.max_jitter_s == pytest.approx(0.0003)
    assert stats.mean_jitter_s == pytest.approx(0.0003)
    assert stats.overruns == 0
    assert "jitter" in stats.summary() and "overruns=0" in stats.summary()


def test_waking_up_more_than_a_period_late_skips_to_the_current_slot():
    stats, calls = run(lambda k: 0.0, slots=6, clock=LateClock(0.0, 0.025))
    # slot 0 is released at 25 ms: slots 0 and 1 are gone, slot 2 runs 5 ms late; slot 3 is
    # released at 55 ms: slots 3 and 4 are gone, slot 5 runs
    assert [k for k, _, _ in calls] == [2, 5]
    assert stats.overruns == 4
    assert stats.max_jitter_s == pytest.approx(0.005)


def test_stop_event_ends_the_loop():
    stop = threading.Event()
    clock = FakeClock()
    seen = []

    def tick(k, t):
        seen.append(k)
        if k == 3:
            stop.set()

    stats = PeriodicRunner(PERIOD, tick, clock, stop).run()
    assert seen == [0, 1, 2, 3] and stats.ticks == 4


def test_stats_object_is_shared_with_the_caller():
    stats = LoopStats()
    PeriodicRunner(PERIOD, lambda k, t: None, FakeClock(), threading.Event(), stats,
                   max_slots=3).run()
    assert stats.ticks == 3


@pytest.mark.parametrize("period", [0.0, -0.01, float("nan"), float("inf"), True])
def test_bad_period_is_a_config_error(period):
    with pytest.raises(ConfigError, match="period"):
        PeriodicRunner(period, lambda k, t: None, FakeClock(), threading.Event())


def test_sigterm_and_sigint_set_the_stop_event_and_handlers_are_restored():
    before = signal.getsignal(signal.SIGTERM)
    for number in (signal.SIGTERM, signal.SIGINT):
        stop = threading.Event()
        with stop_on_signals(stop):
            os.kill(os.getpid(), number)
            assert stop.wait(5.0)
    assert signal.getsignal(signal.SIGTERM) is before


class _Node:
    """A reference cycle: only the cyclic collector frees it."""

    def __init__(self) -> None:
        self.me = self


def test_frozen_heap_keeps_the_start_up_heap_out_of_full_collections_and_gives_it_back():
    before = _Node()
    tracked_before = len(gc.get_objects())
    with frozen_heap() as frozen:
        assert frozen >= tracked_before // 2
        # a full collection no longer traverses the start-up heap ...
        assert not any(o is before for o in gc.get_objects())
        assert len(gc.get_objects()) < tracked_before // 10
        inside = _Node()
        del inside
        assert gc.collect() >= 1                 # ... but still frees the loop's own cycles
        del before
        assert gc.collect() == 0                 # a frozen cycle waits for the end of the block
    assert gc.get_freeze_count() == 0
    assert gc.collect() >= 1                     # given back: now it is freed
