"""Per-fault states reported on the bus (the DBC value table uses the same numbers)::

    OK = 0            nothing indicated
    SUSPECTED = 1     the fault-free hypothesis is rejected; this fault is part of an explanation
                      that is not yet isolated from its rivals
    CONFIRMED = 2     isolated by the sequential test (ecu.fdi.decision), until the end test clears it
    NOT_ISOLABLE = 3  part of an explanation that the data cannot separate from a rival, or that
                      is not well posed at this speed (candidate set reported)
    NOT_ESTIMABLE = 4 confirmed multiplicative fault without the excitation to track it now
                      (last confident magnitude held)

The rules that set them live in :mod:`ecu.fdi.diagnosis`.
"""

from __future__ import annotations

import enum


class FaultState(enum.IntEnum):
    """State of one fault in the decision logic (the values go on the bus: FaultState* signals)."""

    OK = 0
    SUSPECTED = 1
    CONFIRMED = 2
    NOT_ISOLABLE = 3
    NOT_ESTIMABLE = 4

    @property
    def label(self) -> str:
        return self.name.lower()
