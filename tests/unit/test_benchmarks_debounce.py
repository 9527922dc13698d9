"""The baselines' fixed-window debounce (benchmarks.baselines.debounce, the former ECU monitor)."""

from __future__ import annotations

import pytest

from benchmarks.baselines.debounce import FaultMonitor, Indication, MonitorTuning
from ecu.fdi.monitor import FaultState

NONE, ISOLATED, AMBIGUOUS, UNEXCITED = Indication.NONE, Indication.ISOLATED, Indication.AMBIGUOUS, Indication.UNEXCITED
TUNING = MonitorTuning(confirm_s=0.2, clear_s=0.5)
# (period, confirm steps, clear steps)
PERIODS = [(0.01, 20, 50), (0.001, 200, 500)]


def feed(monitor, indication, count):
    return [monitor.update(indication) for _ in range(count)]


def test_state_numbers_match_dbc_value_table():
    assert [int(s) for s in FaultState] == [0, 1, 2, 3, 4]
    assert [s.label for s in FaultState] == ["ok", "suspected", "confirmed", "not_isolable", "not_estimable"]


def test_starts_ok_and_stays_ok_without_indication():
    monitor = FaultMonitor(0.01, TUNING)
    assert monitor.state is FaultState.OK
    assert set(feed(monitor, NONE, 100)) == {FaultState.OK}


@pytest.mark.parametrize("period, confirm, clear", PERIODS)
def test_confirmation_exact_step_count(period, confirm, clear):
    monitor = FaultMonitor(period, TUNING)
    states = feed(monitor, ISOLATED, confirm)
    assert states[0] is FaultState.SUSPECTED                          # first indication
    assert set(states[:-1]) == {FaultState.SUSPECTED}                  # confirm - 1 periods suspected
    assert states[-1] is FaultState.CONFIRMED                          # the confirm-th period
    assert set(feed(monitor, ISOLATED, 10)) == {FaultState.CONFIRMED}


@pytest.mark.parametrize("period, confirm, clear", PERIODS)
def test_interrupted_suspicion_restarts_the_count(period, confirm, clear):
    monitor = FaultMonitor(period, TUNING)
    feed(monitor, ISOLATED, confirm - 1)
    assert monitor.update(NONE) is FaultState.SUSPECTED                # not dropped by one gap...
    states = feed(monitor, ISOLATED, confirm)
    assert set(states[:-1]) == {FaultState.SUSPECTED}                  # ...but the run restarts
    assert states[-1] is FaultState.CONFIRMED


@pytest.mark.parametrize("period, confirm, clear", PERIODS)
def test_single_gap_does_not_drop_confirmed(period, confirm, clear):
    monitor = FaultMonitor(period, TUNING)
    feed(monitor, ISOLATED, confirm)
    assert monitor.update(NONE) is FaultState.CONFIRMED
    assert set(feed(monitor, ISOLATED, 3)) == {FaultState.CONFIRMED}   # no flicker to suspected
    assert set(feed(monitor, NONE, clear - 1)) == {FaultState.CONFIRMED}


@pytest.mark.parametrize("period, confirm, clear", PERIODS)
def test_clears_after_clear_s_of_none(period, confirm, clear):
    monitor = FaultMonitor(period, TUNING)
    feed(monitor, ISOLATED, confirm + 5)
    states = feed(monitor, NONE, clear)
    assert set(states[:-1]) == {FaultState.CONFIRMED}
    assert states[-1] is FaultState.OK                                 # the clear-th quiet period
    assert monitor.update(ISOLATED) is FaultState.SUSPECTED            # a new episode starts over


@pytest.mark.parametrize("period, confirm, clear", PERIODS)
def test_suspected_clears_after_clear_s(period, confirm, clear):
    monitor = FaultMonitor(period, TUNING)
    monitor.update(ISOLATED)
    states = feed(monitor, NONE, clear)
    assert set(states[:-1]) == {FaultState.SUSPECTED}
    assert states[-1] is FaultState.OK


@pytest.mark.parametrize("indication, settled", [(AMBIGUOUS, FaultState.NOT_ISOLABLE),
                                                 (UNEXCITED, FaultState.NOT_ESTIMABLE)])
@pytest.mark.parametrize("period, confirm, clear", PERIODS)
def test_ambiguous_and_unexcited(period, confirm, clear, indication, settled):
    monitor = FaultMonitor(period, TUNING)
    states = feed(monitor, indication, confirm)
    assert set(states[:-1]) == {FaultState.SUSPECTED}
    assert states[-1] is settled
    states = feed(monitor, NONE, clear)
    assert set(states[:-1]) == {settled}
    assert states[-1] is FaultState.OK


@pytest.mark.parametrize("period, confirm, clear", PERIODS)
def test_confirmed_becomes_not_isolable_once_ambiguity_settles(period, confirm, clear):
    monitor = FaultMonitor(period, TUNING)
    feed(monitor, ISOLATED, confirm)
    states = feed(monitor, AMBIGUOUS, confirm)
    assert set(states[:-1]) == {FaultState.CONFIRMED}                   # kept while the new one settles
    assert states[-1] is FaultState.NOT_ISOLABLE
    states = feed(monitor, ISOLATED, confirm)
    assert set(states[:-1]) == {FaultState.NOT_ISOLABLE}
    assert states[-1] is FaultState.CONFIRMED


def test_confirmed_to_not_estimable_and_back():
    monitor = FaultMonitor(0.01, TUNING)
    feed(monitor, ISOLATED, 20)
    assert feed(monitor, UNEXCITED, 20)[-1] is FaultState.NOT_ESTIMABLE
    assert feed(monitor, ISOLATED, 20)[-1] is FaultState.CONFIRMED


def test_reset():
    monitor = FaultMonitor(0.01, TUNING)
    feed(monitor, ISOLATED, 25)
    monitor.reset()
    assert monitor.state is FaultState.OK
    assert monitor.update(ISOLATED) is FaultState.SUSPECTED


def test_debounce_shorter_than_a_period_takes_one_step():
    monitor = FaultMonitor(0.01, MonitorTuning(confirm_s=0.001, clear_s=0.001))
    assert monitor.update(ISOLATED) is FaultState.CONFIRMED
    assert monitor.update(NONE) is FaultState.OK


def test_other_tuning_step_counts():
    monitor = FaultMonitor(0.005, MonitorTuning(confirm_s=0.1, clear_s=0.3))
    states = feed(monitor, ISOLATED, 20)
    assert states[18] is FaultState.SUSPECTED and states[19] is FaultState.CONFIRMED
    states = feed(monitor, NONE, 60)
    assert states[58] is FaultState.CONFIRMED and states[59] is FaultState.OK
