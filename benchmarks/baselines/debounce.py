"""The baselines' own fixed-window debounce (the ECU's pre-sequential-test ``FaultMonitor``).

The ECU now decides with a sequential test (:mod:`ecu.fdi.decision`); the baselines keep the
simple debounce they were benchmarked with, unchanged::

    SUSPECTED         indicated, not yet for ``confirm_s``
    CONFIRMED         isolated continuously for ``confirm_s``
    NOT_ISOLABLE      part of an ambiguous pattern for ``confirm_s``
    NOT_ESTIMABLE     "unexcited" for ``confirm_s``

A fault falls back to OK once it has not been indicated for ``clear_s``.  Pure: no clock, the
period is given at construction.  The state numbers are the ECU's :class:`FaultState`.
"""

from __future__ import annotations

import dataclasses
import enum

from ecu.fdi.monitor import FaultState


class Indication(enum.Enum):
    NONE = "none"
    ISOLATED = "isolated"
    AMBIGUOUS = "ambiguous"
    UNEXCITED = "unexcited"


@dataclasses.dataclass(frozen=True)
class MonitorTuning:
    """Debounce times [s]."""

    confirm_s: float = 0.5
    clear_s: float = 0.5
    slow_confirm_s: float = 2.0


class FaultMonitor:
    """Debounce of one fault: ``update(indication) -> FaultState`` once per period."""

    def __init__(self, period_s: float, tuning: MonitorTuning, slow: bool = False) -> None:
        confirm_s = tuning.slow_confirm_s if slow else tuning.confirm_s
        self._confirm_steps = max(1, round(confirm_s / period_s))
        self._clear_steps = max(1, round(tuning.clear_s / period_s))
        self.reset()

    def reset(self) -> None:
        self.state = FaultState.OK
        self._run = 0                 # consecutive periods of the current indication
        self._last = Indication.NONE
        self._quiet = 0               # consecutive periods without indication

    def update(self, indication: Indication) -> FaultState:
        if indication is Indication.NONE:
            self._quiet += 1
            self._run = 0
            self._last = indication
            if self._quiet >= self._clear_steps:
                self.state = FaultState.OK
            return self.state
        self._quiet = 0
        self._run = self._run + 1 if indication is self._last else 1
        self._last = indication
        settled = self._run >= self._confirm_steps
        if indication is Indication.ISOLATED:
            self.state = FaultState.CONFIRMED if settled else max(self.state, FaultState.SUSPECTED, key=_rank)
        elif indication is Indication.AMBIGUOUS:
            self.state = FaultState.NOT_ISOLABLE if settled else max(self.state, FaultState.SUSPECTED, key=_rank)
        else:
            self.state = FaultState.NOT_ESTIMABLE if settled else max(self.state, FaultState.SUSPECTED, key=_rank)
        return self.state


def _rank(state: FaultState) -> int:
    """A state already reached is kept while a new indication settles (no flicker to SUSPECTED)."""
    return 0 if state is FaultState.OK else 1
