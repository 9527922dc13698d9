"""Debounced per-fault states from the per-period diagnosis.

States (the DBC value table uses the same numbers)::

    OK = 0            nothing indicated
    SUSPECTED = 1     indicated, not yet for ``confirm_s`` (``slow_confirm_s`` for a fault of an
                      ill-posed pair)
    CONFIRMED = 2     isolated continuously for ``confirm_s``
    NOT_ISOLABLE = 3  part of an ambiguous pattern for ``confirm_s`` (candidate set reported)
    NOT_ESTIMABLE = 4 isolated multiplicative fault, but too little excitation right now

A fault falls back to OK once it has not been indicated for ``clear_s``.  Pure: no clock, the
period is given at construction.
"""

from __future__ import annotations

import dataclasses
import enum


class FaultState(enum.IntEnum):
    OK = 0
    SUSPECTED = 1
    CONFIRMED = 2
    NOT_ISOLABLE = 3
    NOT_ESTIMABLE = 4

    @property
    def label(self) -> str:
        return self.name.lower()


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
            if self._quiet >= self._clear_steps or self.state is FaultState.SUSPECTED:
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
