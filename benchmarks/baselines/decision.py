"""Threshold decisions of the baselines, with their own fixed-window debounce.

Every baseline computes, per period, a vector of non-negative *channel statistics* ``s_i[k]``
(eq. 22: reconstructed magnitudes ``|f_i|``; AKF: ``|theta_i| / sigma_i``; KF: the windowed
normalised innovation squared).  Channel ``i`` indicates when ``s_i[k] > h_i``; the indication of
each fault goes through :class:`benchmarks.baselines.debounce.FaultMonitor` (the ECU's former
fixed-window monitor: ``suspected`` at once, ``confirmed`` after ``confirm_s`` of the same
indication, ``ok`` after ``clear_s`` without), so :func:`ecu.metrics.score` sees baseline states
with the ECU's state numbers.  Nothing is indicated during the first ``settle_s``.

Thresholds come from fault-free runs (:func:`calibrate_thresholds`): with
``L_i = max_{k >= settle} s_i[k]`` the peak of channel ``i`` after settling,
``h_i = margin * max_runs L_i`` indicates nothing -- not even ``suspected`` -- in any calibration
run.  That is stricter than the ≤ 0.1 confirmed false alarms / min of the targets, on purpose:
:func:`ecu.metrics.score` detects at the first state that is not ``ok``, so a threshold that only
avoids *confirmed* alarms lets ``suspected`` flicker in noise and makes every detection delay 0.
The ECU's sequential test derives its threshold from a declared false-alarm rate instead (see
:mod:`ecu.fdi.decision` and the sweep).
"""

from __future__ import annotations

import math

import numpy as np

from ecu.fdi.model import FAULT_NAMES
from benchmarks.baselines.debounce import FaultMonitor, Indication, MonitorTuning
from ecu.fdi.monitor import FaultState

#: Settling time without verdicts [s] (the baselines' filters settle first).
SETTLE_S = 3.0
#: Threshold margin over the highest fault-free peak.
THRESHOLD_MARGIN = 1.1


class DebouncedStates:
    """Per-fault states from per-period indications (:class:`FaultMonitor`, not slowed)."""

    def __init__(self, period_s: float, settle_s: float = SETTLE_S,
                 tuning: MonitorTuning = MonitorTuning()) -> None:
        self._settle_steps = max(1, round(settle_s / period_s))
        self._steps = 0
        self._monitors = [FaultMonitor(period_s, tuning) for _ in FAULT_NAMES]
        self.candidates: tuple[str, ...] = ()

    @property
    def settled(self) -> bool:
        return self._steps >= self._settle_steps

    def update(self, isolated: tuple[str, ...] = (), ambiguous: tuple[str, ...] = ()) -> tuple[int, ...]:
        """One period: ``isolated`` faults indicated as isolated, ``ambiguous`` as not isolable."""
        if not self.settled:
            isolated = ambiguous = ()
        self._steps += 1
        self.candidates = tuple(name for name in FAULT_NAMES if name in ambiguous)
        states = []
        for name, monitor in zip(FAULT_NAMES, self._monitors):
            if name in isolated:
                indication = Indication.ISOLATED
            elif name in ambiguous:
                indication = Indication.AMBIGUOUS
            else:
                indication = Indication.NONE
            states.append(int(monitor.update(indication)))
        return tuple(states)


def ok_states() -> tuple[int, ...]:
    """All faults ``ok`` (calibration runs, before the first period)."""
    return (int(FaultState.OK),) * len(FAULT_NAMES)


def peak_level(statistics: np.ndarray, skip_steps: int) -> np.ndarray:
    """``L_i = max_{k >= skip} s_i[k]`` of one run's ``(n, c)`` channel statistics."""
    data = np.asarray(statistics, dtype=float)[skip_steps:]
    return data.max(axis=0) if data.shape[0] else np.zeros(data.shape[1])


def calibrate_thresholds(levels: list[np.ndarray], margin: float = THRESHOLD_MARGIN) -> np.ndarray:
    """``h_i = margin * max_runs L_i`` from the peak levels of fault-free runs."""
    stacked = np.vstack([np.asarray(level, dtype=float) for level in levels])
    thresholds = margin * stacked.max(axis=0)
    if not np.all(np.isfinite(thresholds)) or np.any(thresholds <= 0.0):
        raise ValueError(f"calibration gave unusable thresholds {thresholds!r}")
    return thresholds


def confirm_steps(period_s: float, tuning: MonitorTuning = MonitorTuning()) -> int:
    """Periods of the confirmation window (as ``FaultMonitor``)."""
    return max(1, round(tuning.confirm_s / period_s))


def settle_steps(period_s: float, settle_s: float = SETTLE_S) -> int:
    """Periods of the settling time."""
    return max(1, round(settle_s / period_s))


def normalised_maximum(statistics: np.ndarray, thresholds: np.ndarray | None) -> float:
    """Scalar detection statistic ``max_i s_i / h_i`` (1 at the operating threshold)."""
    if thresholds is None:
        return float(np.max(statistics))
    value = float(np.max(statistics / thresholds))
    return value if math.isfinite(value) else math.inf
