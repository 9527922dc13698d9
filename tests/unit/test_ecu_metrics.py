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


# ------------------------------------------------------------------ new keys on the shared case

def test_new_keys_on_the_shared_case(case):
    result = run(case)
    cornering, damping = result["faults"]
    # cornering: magnitude 1e4 from 15 s to the run end -> never cleared
    assert cornering["clear_delay_s"] is None and cornering["ends_after_run"] is False
    # damping: state ok and magnitude 0.0 at every period from its end 23.0 on -> 0
    assert damping["clear_delay_s"] == 0.0 and damping["ends_after_run"] is False
    # at 16.0 = 15 + grace the cornering state is confirmed again (15.8-16.2): stale
    assert cornering["stale"] is True and damping["stale"] is False
    assert result["stale_confirmations"] == 1
    # any-state runs overlapping [5, 16): yaw 5.3-5.4, cornering 5.5-15.5, cornering 15.8-16.2
    assert cornering["cycles"] == 3 and damping["cycles"] == 0
    assert cornering["flaps"] == 0 and damping["flaps"] == 0
    assert result["wrong_confirmations"] == result["false_alarms"] == 2
    assert cornering["wrong_confirmations"] == 0 and damping["wrong_confirmations"] == 0


def test_non_ok_episodes_on_the_shared_case(case):
    result = run(case)
    episodes = [(e["start"], e["duration_s"], e["states"]) for e in result["non_ok_episodes"]]
    assert episodes == [
        (1.0, 0.1, {"damping": ["suspected"]}),
        (16.0, 0.2, {"cornering_stiffness": ["confirmed"]}),      # the part after end + grace
        (20.0, 0.5, {"cornering_stiffness": ["confirmed"]}),
        (25.0, 0.3, {"yaw_rate_sensor": ["confirmed"]}),
        (27.0, 1.0, {"steering_angle_sensor": ["not_isolable"]}),
    ]
    assert result["non_ok_episodes_per_min"] == pytest.approx(5 / 0.5)
    assert result["non_ok_time_s"] == pytest.approx(2.1, abs=1e-9)
    assert result["false_alarms"] == 2                          # confirmed only: 20.0 and 25.0


def test_state_changes_on_the_shared_case(case):
    assert run(case)["state_changes"] == {
        "yaw_rate_sensor": 4, "steering_angle_sensor": 2, "cornering_stiffness": 7, "damping": 2}


# ------------------------------------------------------------------------- dedicated arrays

M = 1000                                        # 10.00 s
TIME10 = np.arange(M) / 100.0


def blank(n=M):
    states = {name: np.full(n, FaultState.OK, dtype=np.int8) for name in FAULT_NAMES}
    zeros = {name: np.zeros(n) for name in FAULT_NAMES}
    magnitudes = {name: np.zeros(n) for name in FAULT_NAMES}
    return states, zeros, magnitudes


def score10(states, magnitudes, intervals, truth=None):
    truth = truth or {name: np.zeros(M) for name in FAULT_NAMES}
    return score(TIME10, truth, magnitudes, states, intervals, [()] * M, "t", PERIOD)


def test_clear_delay_needs_ok_state_and_exact_zero_magnitude():
    states, _, magnitudes = blank()
    yaw = "yaw_rate_sensor"
    states[yaw][span(2.5, 4.3)] = FaultState.CONFIRMED          # ok from 4.30
    magnitudes[yaw][span(2.5, 4.47)] = 0.02                     # exactly 0.0 from 4.47
    fault = score10(states, magnitudes, [FaultInterval(yaw, 2.0, 4.0)])["faults"][0]
    assert fault["clear_delay_s"] == pytest.approx(0.47, abs=1e-9)
    magnitudes[yaw][span(4.47, 4.5)] = 1e-12                    # not exactly zero
    fault = score10(states, magnitudes, [FaultInterval(yaw, 2.0, 4.0)])["faults"][0]
    assert fault["clear_delay_s"] == pytest.approx(0.50, abs=1e-9)


def test_clear_delay_restarts_after_a_relapse():
    states, _, magnitudes = blank()
    yaw = "yaw_rate_sensor"
    states[yaw][span(2.5, 4.3)] = FaultState.CONFIRMED
    states[yaw][span(5.0, 5.02)] = FaultState.SUSPECTED         # ok again only from 5.02
    fault = score10(states, magnitudes, [FaultInterval(yaw, 2.0, 4.0)])["faults"][0]
    assert fault["clear_delay_s"] == pytest.approx(1.02, abs=1e-9)
    states["damping"][span(6.0, 6.5)] = FaultState.CONFIRMED    # another fault: irrelevant
    fault = score10(states, magnitudes, [FaultInterval(yaw, 2.0, 4.0)])["faults"][0]
    assert fault["clear_delay_s"] == pytest.approx(1.02, abs=1e-9)


def test_clear_delay_at_the_end_sample_is_zero_and_one_later_is_one_period():
    states, _, magnitudes = blank()
    damping = "damping"
    states[damping][span(2.5, 4.0)] = FaultState.CONFIRMED      # last non-ok sample 3.99
    assert score10(states, magnitudes, [FaultInterval(damping, 2.0, 4.0)])["faults"][0]["clear_delay_s"] == 0.0
    states[damping][span(4.0, 4.01)] = FaultState.CONFIRMED     # last non-ok sample 4.00
    assert score10(states, magnitudes, [FaultInterval(damping, 2.0, 4.0)])["faults"][0][
        "clear_delay_s"] == pytest.approx(0.01, abs=1e-9)


def test_clear_delay_stops_at_the_next_injection_of_the_same_fault():
    states, _, magnitudes = blank()
    yaw = "yaw_rate_sensor"
    intervals = [FaultInterval(yaw, 2.0, 4.0), FaultInterval(yaw, 6.0, 8.0), FaultInterval(yaw, 9.0, 10.0)]
    states[yaw][span(2.5, 4.2)] = FaultState.CONFIRMED
    states[yaw][span(6.1, 8.2)] = FaultState.CONFIRMED          # the second injection: after the horizon
    magnitudes[yaw][span(6.1, 8.1)] = 0.03
    states[yaw][span(9.5, 10.0)] = FaultState.CONFIRMED
    first, second, third = score10(states, magnitudes, intervals)["faults"]
    assert first["clear_delay_s"] == pytest.approx(0.2, abs=1e-9)
    assert second["clear_delay_s"] == pytest.approx(0.2, abs=1e-9)
    assert third["clear_delay_s"] is None and third["ends_after_run"] is True   # ends at the run end
    assert first["ends_after_run"] is second["ends_after_run"] is False
    # not cleared before the next injection starts: never
    states[yaw][span(4.2, 6.0)] = FaultState.SUSPECTED
    assert score10(states, magnitudes, intervals)["faults"][0]["clear_delay_s"] is None


def test_clear_delay_never_when_still_flagged_at_the_run_end():
    states, _, magnitudes = blank()
    states["damping"][span(2.5, 10.0)] = FaultState.CONFIRMED
    fault = score10(states, magnitudes, [FaultInterval("damping", 2.0, 4.0)])["faults"][0]
    assert fault["clear_delay_s"] is None and fault["ends_after_run"] is False
    fault = score10(states, magnitudes, [FaultInterval("damping", 2.0, 12.0)])["faults"][0]
    assert fault["clear_delay_s"] is None and fault["ends_after_run"] is True
    assert fault["stale"] is None                               # the run ends before end + 1 s


def test_stale_at_end_plus_one_second_exactly():
    states, _, magnitudes = blank()
    damping = "damping"
    interval = FaultInterval(damping, 2.0, 4.0)
    states[damping][span(2.5, 5.0)] = FaultState.CONFIRMED      # ok at 5.00 = end + 1 s
    result = score10(states, magnitudes, [interval])
    assert result["faults"][0]["stale"] is False and result["stale_confirmations"] == 0
    states[damping][span(5.0, 5.01)] = FaultState.CONFIRMED     # still confirmed at 5.00
    result = score10(states, magnitudes, [interval])
    assert result["faults"][0]["stale"] is True and result["stale_confirmations"] == 1
    states[damping][span(5.0, 5.01)] = FaultState.NOT_ISOLABLE  # not confirmed: not stale
    assert score10(states, magnitudes, [interval])["stale_confirmations"] == 0
    # confirmed at 5.00 but the same fault is injected again from 4.5: active, not stale
    states[damping][span(5.0, 5.01)] = FaultState.CONFIRMED
    result = score10(states, magnitudes, [interval, FaultInterval(damping, 4.5, 7.0)])
    assert result["faults"][0]["stale"] is False


def test_non_ok_episode_straddling_a_fault_start_and_the_grace_end():
    states, _, magnitudes = blank()
    yaw, steer = "yaw_rate_sensor", "steering_angle_sensor"
    states[yaw][span(4.5, 5.5)] = FaultState.SUSPECTED          # fault starts at 5.0
    states[steer][span(4.8, 4.9)] = FaultState.NOT_ESTIMABLE
    states[yaw][span(5.5, 7.4)] = FaultState.CONFIRMED          # grace ends at 6.0 + 1.0
    states[yaw][span(7.4, 7.6)] = FaultState.SUSPECTED
    result = score10(states, magnitudes, [FaultInterval(yaw, 5.0, 6.0)])
    assert [(e["start"], e["duration_s"], e["states"]) for e in result["non_ok_episodes"]] == [
        (4.5, 0.5, {"yaw_rate_sensor": ["suspected"], "steering_angle_sensor": ["not_estimable"]}),
        (7.0, 0.6, {"yaw_rate_sensor": ["suspected", "confirmed"]}),
    ]
    assert result["non_ok_time_s"] == pytest.approx(1.1, abs=1e-9)
    assert result["non_ok_episodes_per_min"] == pytest.approx(2 / (10.0 / 60.0))
    assert result["false_alarms"] == 0                          # the confirmation came while active
    fault = result["faults"][0]
    assert fault["detection_delay_s"] == 0.0 and fault["cycles"] == 1
    assert fault["stale"] is True                               # still confirmed at 7.0
    assert fault["clear_delay_s"] == pytest.approx(1.6, abs=1e-9)


def test_non_ok_episode_running_to_the_run_end():
    states, _, magnitudes = blank()
    states["damping"][span(9.5, 10.0)] = FaultState.SUSPECTED
    result = score10(states, magnitudes, [])
    assert result["non_ok_episodes"] == [{"start": 9.5, "duration_s": 0.5, "states": {"damping": ["suspected"]}}]
    assert result["false_alarms"] == 0 and result["non_ok_episodes_per_min"] == pytest.approx(6.0)


def test_cycles_flaps_and_state_changes():
    states, _, magnitudes = blank()
    cs = "cornering_stiffness"
    interval = FaultInterval(cs, 2.0, 6.0)
    states[cs][span(2.3, 2.5)] = FaultState.SUSPECTED
    states[cs][span(2.5, 3.0)] = FaultState.CONFIRMED           # first confirmation at 2.5
    states[cs][span(3.0, 3.1)] = FaultState.OK                  # ok: the any-state run ends
    states[cs][span(3.1, 4.0)] = FaultState.CONFIRMED
    states[cs][span(4.0, 4.05)] = FaultState.NOT_ISOLABLE
    states[cs][span(4.05, 6.3)] = FaultState.CONFIRMED          # 6.0-6.3: after the end, not a flap
    fault = score10(states, magnitudes, [interval])["faults"][0]
    assert fault["isolation_delay_s"] == pytest.approx(0.5, abs=1e-9)
    assert fault["flaps"] == 4                                  # 3.0, 3.1, 4.0, 4.05
    assert fault["cycles"] == 2
    assert score10(states, magnitudes, [interval])["state_changes"][cs] == 7   # 2.3, 2.5, 3.0, 3.1, 4.0, 4.05, 6.3
    # another fault non-ok across the dip bridges it: one cycle of "any fault state"
    states["damping"][span(2.9, 3.2)] = FaultState.SUSPECTED
    assert score10(states, magnitudes, [interval])["faults"][0]["cycles"] == 1


def test_flaps_zero_without_confirmation_and_cycles_before_start():
    states, _, magnitudes = blank()
    states["damping"][span(1.0, 2.5)] = FaultState.SUSPECTED    # runs into the window from before
    states["damping"][span(3.0, 3.2)] = FaultState.SUSPECTED
    fault = score10(states, magnitudes, [FaultInterval("damping", 2.0, 4.0)])["faults"][0]
    assert fault["flaps"] == 0 and fault["isolated"] is False and fault["cycles"] == 2


def test_wrong_confirmations_per_injection():
    states, _, magnitudes = blank()
    cs = "cornering_stiffness"
    intervals = [FaultInterval(cs, 2.0, 4.0)]
    states[cs][span(2.5, 4.2)] = FaultState.CONFIRMED
    states["damping"][span(3.0, 3.2)] = FaultState.CONFIRMED    # wrong fault while cs is active
    states["damping"][span(4.9, 5.1)] = FaultState.CONFIRMED    # at 4.9 < 4 + 1: inside cs's window
    states["yaw_rate_sensor"][span(5.0, 5.1)] = FaultState.CONFIRMED  # outside: a false alarm only
    result = score10(states, magnitudes, intervals)
    assert result["false_alarms"] == result["wrong_confirmations"] == 3
    assert result["faults"][0]["wrong_confirmations"] == 2
    assert result["faults"][0]["isolation_delay_s"] == pytest.approx(0.5, abs=1e-9)
