"""ecu.metrics.score and intervals_from_truth on hand-built arrays (expected values by hand)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ecu.metrics import GRACE_S, FaultInterval, intervals_from_truth, score
from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState

PERIOD = 0.01
N = 3000                                       # 30.00 s
TIME = np.arange(N) / 100.0                    # k / 100 exactly rounded: t >= 6.0 iff k >= 600


def span(t0, t1):
    """Sample indices of [t0, t1)."""
    return slice(int(round(t0 * 100)), int(round(t1 * 100)))


@pytest.fixture()
def case():
    truth = {name: np.zeros(N) for name in FAULT_NAMES}
    truth["cornering_stiffness"][span(5, 10)] = -750.0
    truth["cornering_stiffness"][span(10, 15)] = -500.0
    truth["damping"][span(22, 23)] = 60.0
    reconstructed = {name: np.zeros(N) for name in FAULT_NAMES}
    rec = reconstructed["cornering_stiffness"]
    rec[:] = truth["cornering_stiffness"]
    rec[span(5, 6)] += 1e4                     # before isolation: ignored
    rec[span(6, 10)] += 30.0                   # 400 samples
    rec[span(10, 15)] -= 15.0                  # 500 samples
    rec[span(15, 30)] = 1e4                    # after the end: ignored
    states = {name: np.full(N, FaultState.OK) for name in FAULT_NAMES}
    states["damping"][span(1.0, 1.1)] = FaultState.SUSPECTED          # no interval near: no false alarm
    states["yaw_rate_sensor"][span(5.3, 5.4)] = FaultState.SUSPECTED  # any fault's flag detects
    states["cornering_stiffness"][span(5.5, 6.0)] = FaultState.SUSPECTED
    states["cornering_stiffness"][span(6.0, 15.5)] = FaultState.CONFIRMED
    states["cornering_stiffness"][span(15.8, 16.2)] = FaultState.CONFIRMED  # within end + grace
    states["cornering_stiffness"][span(20.0, 20.5)] = FaultState.CONFIRMED  # false alarm 1
    states["yaw_rate_sensor"][span(25.0, 25.3)] = FaultState.CONFIRMED      # false alarm 2
    states["steering_angle_sensor"][span(27.0, 28.0)] = FaultState.NOT_ISOLABLE  # not a false alarm
    candidates = [()] * N
    for k in range(*span(27.0, 28.0).indices(N)):
        candidates[k] = ("steering_angle_sensor", "cornering_stiffness")
    for k in range(*span(28.5, 28.6).indices(N)):
        candidates[k] = ("steering_angle_sensor", "cornering_stiffness")
    intervals = [FaultInterval("cornering_stiffness", 5.0, 15.0), FaultInterval("damping", 22.0, 23.0)]
    return truth, reconstructed, states, intervals, candidates


def run(case):
    truth, reconstructed, states, intervals, candidates = case
    return score(TIME, truth, reconstructed, states, intervals, candidates, "hand-made", PERIOD)


def test_header(case):
    result = run(case)
    assert result["scenario"] == "hand-made"
    assert result["period_s"] == PERIOD
    assert result["duration_s"] == pytest.approx(30.0, abs=1e-9)


def test_detection_and_isolation_delays(case):
    cornering = run(case)["faults"][0]
    assert cornering["target"] == "cornering_stiffness"
    assert (cornering["start"], cornering["end"]) == (5.0, 15.0)
    assert cornering["detected"] is True
    assert cornering["detection_delay_s"] == pytest.approx(0.3, abs=1e-9)   # yaw-rate flag at 5.3
    assert cornering["isolated"] is True
    assert cornering["isolation_delay_s"] == pytest.approx(1.0, abs=1e-9)


def test_rmse_rel_as_documented(case):
    # RMS of (reconstructed - true) over [isolation 6.0, end 15.0) / max |true| over [5, 15)
    expected = math.sqrt((400 * 30.0**2 + 500 * 15.0**2) / 900) / 750.0
    assert run(case)["faults"][0]["rmse_rel"] == pytest.approx(expected, rel=1e-12)


def test_undetected_fault(case):
    damping = run(case)["faults"][1]
    assert damping["target"] == "damping"
    assert damping["detected"] is False and damping["detection_delay_s"] is None
    assert damping["isolated"] is False and damping["isolation_delay_s"] is None
    assert damping["rmse_rel"] is None


def test_detection_only_inside_window(case):
    truth, reconstructed, states, intervals, candidates = case
    # a flag before the start does not detect; a flag within end + grace does
    states["damping"][span(21.0, 21.5)] = FaultState.SUSPECTED
    states["damping"][span(23.5, 23.6)] = FaultState.SUSPECTED
    damping = score(TIME, truth, reconstructed, states, intervals, candidates, "x", PERIOD)["faults"][1]
    assert damping["detected"] is True
    assert damping["detection_delay_s"] == pytest.approx(1.5, abs=1e-9)
    assert damping["isolated"] is False


def test_confirmation_after_the_end_is_not_isolation(case):
    truth, reconstructed, states, intervals, candidates = case
    states["damping"][span(23.2, 23.9)] = FaultState.CONFIRMED        # after end, within grace
    damping = score(TIME, truth, reconstructed, states, intervals, candidates, "x", PERIOD)["faults"][1]
    assert damping["detected"] is True and damping["isolated"] is False
    assert damping["rmse_rel"] is None


def test_false_alarms_only_for_non_active_faults(case):
    result = run(case)
    assert result["false_alarms"] == 2
    events = sorted((e["time"], e["target"]) for e in result["false_alarm_events"])
    assert events == [(20.0, "cornering_stiffness"), (25.0, "yaw_rate_sensor")]
    assert GRACE_S == 1.0                   # the re-confirmation at 15.8 is inside [5, 15 + 1)


def test_false_alarms_per_minute(case):
    result = run(case)
    assert result["false_alarms_per_min"] == pytest.approx(2 / (30.0 / 60.0), rel=1e-9)


def test_confirmation_exactly_at_end_plus_grace_is_false(case):
    truth, reconstructed, states, intervals, candidates = case
    states["cornering_stiffness"][span(16.0, 16.5)] = FaultState.CONFIRMED  # merges with 15.8-16.2
    states["cornering_stiffness"][span(15.8, 16.0)] = FaultState.OK          # rising at 16.0
    result = score(TIME, truth, reconstructed, states, intervals, candidates, "x", PERIOD)
    assert (16.0, "cornering_stiffness") in {(e["time"], e["target"]) for e in result["false_alarm_events"]}
    assert result["false_alarms"] == 3


def test_confirmed_throughout_counts_once(case):
    truth, reconstructed, states, intervals, candidates = case
    states["yaw_rate_sensor"][span(25.0, 30.0)] = FaultState.CONFIRMED
    assert score(TIME, truth, reconstructed, states, intervals, candidates, "x", PERIOD)["false_alarms"] == 2


def test_not_isolable_episodes(case):
    episodes = run(case)["not_isolable"]
    assert episodes == [
        {"time": 27.0, "candidates": ["steering_angle_sensor", "cornering_stiffness"]},
        {"time": 28.5, "candidates": ["steering_angle_sensor", "cornering_stiffness"]},
    ]


def test_no_fault_run():
    states = {name: np.full(N, FaultState.OK) for name in FAULT_NAMES}
    zeros = {name: np.zeros(N) for name in FAULT_NAMES}
    result = score(TIME, zeros, zeros, states, [], [()] * N, "quiet", PERIOD)
    assert result["faults"] == [] and result["false_alarms"] == 0 and result["false_alarms_per_min"] == 0.0
    assert result["not_isolable"] == []


# ------------------------------------------------------------------------- intervals_from_truth

def test_intervals_merge_zero_crossings():
    truth = {name: np.zeros(N) for name in FAULT_NAMES}
    t = TIME[span(4, 12)]
    truth["yaw_rate_sensor"][span(4, 12)] = 0.05 * np.sign(np.sin(np.pi * (t - 4.0) / 2.0 + 0.3))
    truth["yaw_rate_sensor"][[600, 800, 1000]] = 0.0                      # crosses zero
    intervals = intervals_from_truth(TIME, truth)
    assert len(intervals) == 1
    (interval,) = intervals
    assert interval.target == "yaw_rate_sensor"
    assert interval.start_s == 4.0
    assert interval.end_s == pytest.approx(12.0, abs=1e-9)                 # last active 11.99 + T


def test_intervals_split_on_long_gaps():
    truth = {name: np.zeros(N) for name in FAULT_NAMES}
    truth["damping"][span(2, 3)] = 40.0
    truth["damping"][span(3.5, 4)] = -40.0                                # gap 0.5 s: merged
    truth["damping"][span(6, 7)] = 40.0                                   # gap 2 s: a new interval
    truth["cornering_stiffness"][span(10, 11)] = -750.0
    intervals = intervals_from_truth(TIME, truth)
    assert [iv.target for iv in intervals] == ["cornering_stiffness", "damping", "damping"]
    assert intervals[0].start_s == 10.0 and intervals[0].end_s == pytest.approx(11.0, abs=1e-9)
    assert intervals[1].start_s == 2.0
    # every interval is the half-open span [first active, last active + T), as the last one is
    assert intervals[1].end_s == pytest.approx(4.0, abs=1e-9)
    assert intervals[2].start_s == 6.0 and intervals[2].end_s == pytest.approx(7.0, abs=1e-9)


def test_intervals_merge_gap_parameter():
    truth = {name: np.zeros(N) for name in FAULT_NAMES}
    truth["steering_angle_sensor"][span(2, 3)] = 0.01
    truth["steering_angle_sensor"][span(3.5, 4)] = 0.01
    assert len(intervals_from_truth(TIME, truth, merge_gap_s=1.0)) == 1
    split = intervals_from_truth(TIME, truth, merge_gap_s=0.2)
    assert [(iv.start_s, round(iv.end_s, 9)) for iv in split] == [(2.0, 3.0), (3.5, 4.0)]


def test_intervals_empty_without_faults():
    assert intervals_from_truth(TIME, {name: np.zeros(N) for name in FAULT_NAMES}) == []
