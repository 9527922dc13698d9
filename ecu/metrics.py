"""Score the ECU's decisions against the injected truth (used by ``sbw-sim`` and ``replay``).

Definitions (also in the README):

* **detected** / ``detection_delay_s``: the first period at or after the fault's start at which
  *any* fault state is not ``ok``, if that happens before the fault's end (+ ``grace_s``).
* **isolated** / ``isolation_delay_s``: the first period at or after the start at which *this*
  fault's state is ``confirmed``, if before its end.
* ``rmse_rel``: RMS of (reconstructed - true) over [isolation time, end), divided by the largest
  |true| over [start, end).  ``null`` when not isolated.
* **false alarm**: a transition into ``confirmed`` of a fault that is not active at that time
  (active = inside [start, end + grace_s) of one of its injections).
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
    duration = float(time_s[-1] - time_s[0] + period_s) if time_s.size else 0.0
    any_flag = np.zeros(time_s.size, dtype=bool)
    for name in FAULT_NAMES:
        any_flag |= states[name] != FaultState.OK
    faults = []
    for interval in intervals:
        name = interval.target
        window = (time_s >= interval.start_s) & (time_s < interval.end_s + GRACE_S)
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
        faults.append({
            "target": name, "start": interval.start_s, "end": interval.end_s,
            "detected": detected_at is not None,
            "detection_delay_s": None if detected_at is None else round(detected_at - interval.start_s, 6),
            "isolated": isolated_at is not None,
            "isolation_delay_s": None if isolated_at is None else round(isolated_at - interval.start_s, 6),
            "rmse_rel": rmse_rel,
        })
    false_alarms = 0
    false_alarm_list = []
    for name in FAULT_NAMES:
        confirmed = states[name] == FaultState.CONFIRMED
        rising = np.flatnonzero(confirmed & ~np.concatenate(([False], confirmed[:-1])))
        for index in rising:
            t = time_s[index]
            active = any(iv.target == name and iv.start_s <= t < iv.end_s + GRACE_S for iv in intervals)
            if not active:
                false_alarms += 1
                false_alarm_list.append({"target": name, "time": float(t)})
    episodes = []
    previous: tuple[str, ...] = ()
    for t, cand in zip(time_s, candidates):
        if cand and cand != previous:
            episodes.append({"time": float(t), "candidates": list(cand)})
        previous = cand
    return {
        "scenario": scenario, "period_s": period_s, "duration_s": round(duration, 6),
        "faults": faults, "false_alarms": false_alarms,
        "false_alarms_per_min": false_alarms / (duration / 60.0) if duration > 0 else 0.0,
        "false_alarm_events": false_alarm_list,
        "not_isolable": episodes,
    }


def _first(time_s: np.ndarray, mask: np.ndarray) -> float | None:
    indices = np.flatnonzero(mask)
    return float(time_s[indices[0]]) if indices.size else None
