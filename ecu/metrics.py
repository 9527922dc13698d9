"""Score the ECU's decisions against the injected truth (used by ``sbw-sim`` and ``replay``).

Definitions (also in the README).  "Active" for a fault means inside [start, end + ``GRACE_S``)
of one of its injections; "any fault active" means inside that window of any injection.  Times
are sample times; the run ends at the last sample + one period.

Per injected fault (``faults``):

* **detected** / ``detection_delay_s``: the first period at or after the fault's start at which
  *any* fault state is not ``ok``, if that happens before the fault's end (+ ``grace_s``).
* **isolated** / ``isolation_delay_s``: the first period at or after the start at which *this*
  fault's state is ``confirmed``, if before its end.
* ``rmse_rel``: RMS of (reconstructed - true) over [isolation time, end), divided by the largest
  |true| over [start, end).  ``null`` when not isolated.
* ``clear_delay_s``: from the end to the first period from which on this fault's state is ``ok``
  *and* its reconstructed magnitude is exactly 0.0 at every period until the next injection of
  the same fault starts (or the run ends).  ``null`` when that never happens; ``null`` with
  ``ends_after_run`` true when no period lies at or after the end.
* ``stale``: this fault's state is still ``confirmed`` at the first period at or after end +
  ``GRACE_S`` (and the fault is not active again then); ``null`` when the run ends before.
* ``cycles``: the number of maximal runs of "any fault state not ``ok``" that overlap
  [start, end + ``GRACE_S``) -- one clean detect-and-clear is 1, flapping shows as more.
* ``flaps``: state transitions of this fault inside [start, end) after its first confirmation
  (0 when never confirmed).
* ``wrong_confirmations``: transitions into ``confirmed`` of a fault that is not active, at a
  time inside [start, end + ``GRACE_S``) of this injection (a confirmation of the wrong fault).

Per run:

* **false alarm** (``false_alarms``, ``wrong_confirmations``: the same count): a transition into
  ``confirmed`` of a fault that is not active at that time.
* ``stale_confirmations``: the number of injections with ``stale`` true.
* ``non_ok_episodes``: every maximal span of periods at which some fault state is not ``ok``
  while no fault is active, with its start, duration and the non-``ok`` states seen per fault;
  ``non_ok_episodes_per_min`` and ``non_ok_time_s`` (their total duration).
* ``state_changes``: per fault, the number of periods whose state differs from the previous one.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState

#: After a fault ends, its confirmed state may take this long to clear without counting [s].
GRACE_S = 1.0


@dataclasses.dataclass(frozen=True)
class FaultInterval:
    """One injected fault episode of the truth: its target and window [s]."""

    target: str
    start_s: float
    end_s: float


def intervals_from_truth(time_s: np.ndarray, truth: dict[str, np.ndarray], merge_gap_s: float = 1.0) -> list[FaultInterval]:
    """Fault intervals recovered from a truth signal alone (replay of a log): non-zero spans,
    merging gaps shorter than ``merge_gap_s`` (a triangle crosses zero)."""
    intervals = []
    for name in FAULT_NAMES:
        active = np.abs(truth[name]) > 0.0
        indices = np.flatnonzero(active)
        if indices.size == 0:
            continue
        period = float(np.median(np.diff(time_s))) if time_s.size > 1 else 0.0
        start = prev = time_s[indices[0]]
        for t in time_s[indices[1:]]:
            if t - prev > merge_gap_s:
                intervals.append(FaultInterval(name, float(start), float(prev + period)))
                start = t
            prev = t
        intervals.append(FaultInterval(name, float(start), float(prev + period)))
    return intervals


def score(time_s: np.ndarray, truth: dict[str, np.ndarray], reconstructed: dict[str, np.ndarray],
          states: dict[str, np.ndarray], intervals: list[FaultInterval], candidates: list[tuple[str, ...]],
          scenario: str, period_s: float) -> dict:
    """Return the ``metrics.json`` dictionary."""
    time_s = np.asarray(time_s, dtype=float)
    states = {name: np.asarray(states[name]) for name in FAULT_NAMES}
    duration = float(time_s[-1] - time_s[0] + period_s) if time_s.size else 0.0
    run_end = float(time_s[-1] + period_s) if time_s.size else 0.0
    any_flag = np.zeros(time_s.size, dtype=bool)
    for name in FAULT_NAMES:
        any_flag |= states[name] != FaultState.OK
    windows = [(time_s >= iv.start_s) & (time_s < iv.end_s + GRACE_S) for iv in intervals]
    active = {name: np.zeros(time_s.size, dtype=bool) for name in FAULT_NAMES}
    for interval, window in zip(intervals, windows):
        active[interval.target] |= window
    any_active = np.any([active[name] for name in FAULT_NAMES], axis=0) if time_s.size else any_flag

    false_alarm_list = []
    for name in FAULT_NAMES:
        for index in _rising(states[name] == FaultState.CONFIRMED):
            if not active[name][index]:
                false_alarm_list.append({"target": name, "time": float(time_s[index])})
    false_alarms = len(false_alarm_list)

    faults = []
    for interval, window in zip(intervals, windows):
        name = interval.target
        inside = (time_s >= interval.start_s) & (time_s < interval.end_s)
        detected_at = _first(time_s, window & any_flag)
        isolated_at = _first(time_s, inside & (states[name] == FaultState.CONFIRMED))
        rmse_rel = None
        if isolated_at is not None:
            sel = inside & (time_s >= isolated_at)
            peak = float(np.max(np.abs(truth[name][inside]))) if inside.any() else 0.0
            if sel.any() and peak > 0.0:
                error = reconstructed[name][sel] - truth[name][sel]
                rmse_rel = float(math.sqrt(float(np.mean(error * error))) / peak)
        clear_delay, ends_after_run = _clear_delay(time_s, states[name], reconstructed[name], interval, intervals)
        faults.append({
            "target": name, "start": interval.start_s, "end": interval.end_s,
            "detected": detected_at is not None,
            "detection_delay_s": None if detected_at is None else round(detected_at - interval.start_s, 6),
            "isolated": isolated_at is not None,
            "isolation_delay_s": None if isolated_at is None else round(isolated_at - interval.start_s, 6),
            "rmse_rel": rmse_rel,
            "clear_delay_s": clear_delay, "ends_after_run": ends_after_run,
            "stale": _stale(time_s, states[name], active[name], interval),
            "cycles": len(_runs(any_flag & window)),
            "flaps": _flaps(states[name], inside, isolated_at, time_s),
            "wrong_confirmations": sum(1 for event in false_alarm_list
                                       if interval.start_s <= event["time"] < interval.end_s + GRACE_S),
        })

    non_ok = []
    for first, stop in _runs(any_flag & ~any_active):
        end_t = float(time_s[stop]) if stop < time_s.size else run_end
        seen = {}
        for name in FAULT_NAMES:
            values = set(int(v) for v in states[name][first:stop]) - {int(FaultState.OK)}
            if values:
                seen[name] = [FaultState(v).label for v in sorted(values)]
        non_ok.append({"start": float(time_s[first]), "duration_s": round(end_t - float(time_s[first]), 6),
                       "states": seen})

    episodes = []
    previous: tuple[str, ...] = ()
    for t, cand in zip(time_s, candidates):
        if cand and cand != previous:
            episodes.append({"time": float(t), "candidates": list(cand)})
        previous = cand
    per_min = 60.0 / duration if duration > 0 else 0.0
    return {
        "scenario": scenario, "period_s": period_s, "duration_s": round(duration, 6),
        "faults": faults, "false_alarms": false_alarms,
        "false_alarms_per_min": false_alarms * per_min,
        "false_alarm_events": false_alarm_list,
        "wrong_confirmations": false_alarms,
        "stale_confirmations": sum(1 for fault in faults if fault["stale"]),
        "non_ok_episodes": non_ok,
        "non_ok_episodes_per_min": len(non_ok) * per_min,
        "non_ok_time_s": round(sum(episode["duration_s"] for episode in non_ok), 6),
        "state_changes": {name: int(np.count_nonzero(states[name][1:] != states[name][:-1]))
                          for name in FAULT_NAMES},
        "not_isolable": episodes,
    }


def _first(time_s: np.ndarray, mask: np.ndarray) -> float | None:
    indices = np.flatnonzero(mask)
    return float(time_s[indices[0]]) if indices.size else None


def _rising(mask: np.ndarray) -> np.ndarray:
    """Indices where ``mask`` becomes true (index 0 counts when true)."""
    return np.flatnonzero(mask & ~np.concatenate(([False], mask[:-1])))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of true in ``mask`` as half-open index spans ``(first, stop)``."""
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


def _clear_delay(time_s: np.ndarray, state: np.ndarray, magnitude: np.ndarray, interval: FaultInterval,
                 intervals: list[FaultInterval]) -> tuple[float | None, bool]:
    """(``clear_delay_s``, ``ends_after_run``) of ``interval``: see the module docstring."""
    after = time_s >= interval.end_s
    if not after.any():
        return None, True
    horizon = min((iv.start_s for iv in intervals if iv.target == interval.target
                   and iv.start_s >= interval.end_s), default=math.inf)
    indices = np.flatnonzero(after & (time_s < horizon))
    if indices.size == 0:
        return None, False
    clean = (state[indices] == FaultState.OK) & (magnitude[indices] == 0.0)
    if not clean[-1]:
        return None, False
    dirty = np.flatnonzero(~clean)
    cleared = indices[0] if dirty.size == 0 else indices[dirty[-1] + 1]
    return round(float(time_s[cleared]) - interval.end_s, 6), False


def _stale(time_s: np.ndarray, state: np.ndarray, active: np.ndarray, interval: FaultInterval) -> bool | None:
    """Still ``confirmed`` (and not active again) at the first period at or after end + grace."""
    later = np.flatnonzero(time_s >= interval.end_s + GRACE_S)
    if later.size == 0:
        return None
    index = later[0]
    return bool(state[index] == FaultState.CONFIRMED and not active[index])


def _flaps(state: np.ndarray, inside: np.ndarray, isolated_at: float | None, time_s: np.ndarray) -> int:
    """State transitions inside [start, end) after the first confirmation at ``isolated_at``."""
    if isolated_at is None:
        return 0
    indices = np.flatnonzero(inside & (time_s > isolated_at))
    return int(np.count_nonzero(state[indices] != state[indices - 1]))
