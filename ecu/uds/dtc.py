"""The DTC table and the status-byte state machine of one DTC (ISO 14229-1 Annex D), pure.

The table
---------
:data:`DTC_TABLE` is the one source of truth for the ECU's DTCs: the 2-byte code (SAE J2012 /
ISO 15031-6 form, shown as ``C1A01``), the failure-type byte (FTB, shown as ``-64``), what
monitors it, a description and whether it is safety relevant (drives the warning indicator).
The README table is generated from it (``python -m ecu.uds.dtctable``).

* one DTC per fault of the paper's Table 1 (``ecu.fdi.model.FAULT_NAMES``), one for a fault
  that is *not isolable*;
* per input message one for its timeout (FTB 0x87 missing message) and one for its E2E check
  (FTB 0x83 value of signal protection calculation incorrect: CRC or alive counter);
* one for a refused fault-memory image (FTB 0x44 data memory failure).

Monitor results
---------------
The monitors report one :class:`MonitorResult` per update: ``FAILED`` and ``PASSED`` are
*qualified* results (the FDI's sequential test and the receiver's comm-fault debounce already
debounced them), ``PREFAILED`` a fault being suspected but not yet decided, ``NOT_COMPLETED`` no
result this time (the observer settling, a multiplicative fault without excitation).

The status byte
---------------
:class:`DtcEntry` keeps the status byte of one DTC.  Rules (clause meaning of ISO 14229-1:2013
D.2, "DTC status bit definitions"); *cycle* is the operation cycle (ECU start or
:meth:`DtcEntry.new_operation_cycle`):

bit 0 testFailed
    the result of the most recent test: set by FAILED, reset by PASSED and by a clear; kept by
    PREFAILED and NOT_COMPLETED and across cycles (a test not run says nothing new).
bit 1 testFailedThisOperationCycle
    a test failed during the current cycle: set by FAILED, reset at a new cycle and by a clear.
bit 2 pendingDTC
    a test failed during the current or the last completed cycle: set by FAILED; reset at a new
    cycle when the ending cycle completed the test without failing (bit 6 = 0, bit 1 = 0); reset
    by a clear.
bit 3 confirmedDTC
    a failure confirmed and stored in the memory: set by FAILED (the FDI's confirmation is the
    confirmation threshold, one cycle); reset by a clear and when the DTC ages out: after
    :data:`AGING_CYCLES` consecutive cycles that completed the test without failing.
bit 4 testNotCompletedSinceLastClear
    set by a clear (and in a fresh memory); reset by the first PASSED or FAILED.
bit 5 testFailedSinceLastClear
    set by FAILED; reset by a clear, and when the DTC ages out (its memory entry -- snapshots,
    counters -- is deleted then).
bit 6 testNotCompletedThisOperationCycle
    set at a new cycle and by a clear; reset by the first PASSED or FAILED of the cycle.
bit 7 warningIndicatorRequested
    set by FAILED of a safety-relevant DTC; reset at a new cycle when the ending cycle completed
    the test without failing (one healing cycle), and by a clear.  Always 0 for the others.

Counters and records
--------------------
* fault detection counter (FDC, -128...127): +127 on FAILED, -128 on PASSED; PREFAILED jumps up
  to 0 if negative and counts up by ``prefail_step`` per update, at most 126 (127 means failed);
  NOT_COMPLETED holds it; a new cycle and a clear reset it to 0;
* occurrence counter (extended data record 01): rising edges of testFailed since the entry was
  stored, saturating at 255;
* aging counter (extended data record 02): completed fault-free cycles since the last failure
  of a confirmed DTC; at :data:`AGING_CYCLES` the DTC ages out;
* snapshot records 01 (first occurrence) and 02 (latest occurrence), taken on each rising edge
  of testFailed: time, speed, yaw rate, steering angle, the reconstructed magnitude of the
  DTC's fault, the not-isolable candidate mask.

A DTC is *stored* (has an entry in the event memory: snapshots, extended data) from its first
failure until a clear or until it ages out.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
from collections.abc import Mapping
from types import MappingProxyType

from ecu.fdi.model import FAULT_NAMES

#: Operation cycles without failure after which a confirmed DTC ages out.
AGING_CYCLES = 40
FDC_MIN = -128
FDC_MAX = 127
#: Highest FDC of a fault that is suspected but not yet confirmed ("prefailed").
FDC_PREFAILED_MAX = 126
COUNTER_MAX = 255
#: The ECU's input messages (``ecu.inputs.REQUIRED_SIGNALS``; a test keeps the two equal).
INPUT_MESSAGES = ("SasSteering", "SasTorque", "YrsYawRate", "InsSideslip", "InsSpeed")
#: Failure-type bytes used here (SAE J2012-DA / ISO 15031-6 names).
FAILURE_TYPES: Mapping[int, str] = MappingProxyType({
    0x00: "no sub-type information",
    0x44: "data memory failure",
    0x64: "signal plausibility failure",
    0x83: "value of signal protection calculation incorrect",
    0x87: "missing message",
    0x92: "performance or incorrect operation",
})


class DtcKind(enum.Enum):
    """What monitors a DTC."""

    FAULT = "fault"                  # a fault state of the FDI core (subject: the fault name)
    NOT_ISOLABLE = "not_isolable"    # any fault state not isolable
    TIMEOUT = "timeout"              # an input message timed out (subject: the message)
    E2E = "e2e"                      # an input message's CRC or counter flag (subject: the message)
    NVM = "nvm"                      # the fault-memory image was refused at start


class StatusBit(enum.IntFlag):
    """The bits of the DTC status byte (ISO 14229-1 D.2)."""

    TEST_FAILED = 0x01
    TEST_FAILED_THIS_OPERATION_CYCLE = 0x02
    PENDING_DTC = 0x04
    CONFIRMED_DTC = 0x08
    TEST_NOT_COMPLETED_SINCE_LAST_CLEAR = 0x10
    TEST_FAILED_SINCE_LAST_CLEAR = 0x20
    TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE = 0x40
    WARNING_INDICATOR_REQUESTED = 0x80


#: Status byte after a clear and of a fresh memory: both testNotCompleted bits.
STATUS_CLEARED = int(StatusBit.TEST_NOT_COMPLETED_SINCE_LAST_CLEAR
                     | StatusBit.TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE)
#: The status bits this ECU supports (DTCStatusAvailabilityMask): all eight.
STATUS_AVAILABILITY_MASK = 0xFF


class MonitorResult(enum.Enum):
    """One monitor's result for one update (see the module docstring)."""

    NOT_COMPLETED = 0
    PASSED = 1
    PREFAILED = 2
    FAILED = 3


@dataclasses.dataclass(frozen=True)
class DtcDefinition:
    """One row of the DTC table.

    Attributes
    ----------
    code : int
        The 2-byte DTC code (bits 15-14 the letter P/C/B/U).
    failure_type : int
        The failure-type byte (FTB).
    kind : DtcKind
        What monitors it.
    subject : str
        The fault name (FAULT) or the input message (TIMEOUT, E2E); empty otherwise.
    description : str
        One line for the README and the tester.
    safety_relevant : bool
        Whether a failure requests the warning indicator (status bit 7).
    """

    code: int
    failure_type: int
    kind: DtcKind
    subject: str
    description: str
    safety_relevant: bool

    @functools.cached_property
    def number(self) -> int:
        """The 3-byte DTC number of the UDS messages: code and FTB."""
        return (self.code << 8) | self.failure_type

    @property
    def label(self) -> str:
        """The display form, e.g. ``C1A01-64``."""
        return f"{dtc_code_label(self.code)}-{self.failure_type:02X}"


def dtc_code_label(code: int) -> str:
    """Display form of a 2-byte DTC code: ``0x5A01`` -> ``C1A01`` (SAE J2012)."""
    if not 0 <= code <= 0xFFFF:
        raise ValueError(f"DTC code = {code!r} must be in 0..0xFFFF")
    return f"{'PCBU'[code >> 14]}{(code >> 12) & 0x3}{code & 0xFFF:03X}"


_FAULT_ROWS = {   # fault name -> (code, FTB, description)
    "yaw_rate_sensor": (0x5A01, 0x64, "yaw-rate sensor fault f_gamma (additive, isolated)"),
    "steering_angle_sensor": (0x5A02, 0x64, "steering-angle sensor fault f_delta (additive, isolated)"),
    "cornering_stiffness": (0x5A03, 0x92, "front cornering stiffness deviation Delta C_af (isolated)"),
    "damping": (0x5A04, 0x92, "front-wheel damping / steering motor deviation Delta R_s (isolated)"),
}


def _build_table() -> tuple[DtcDefinition, ...]:
    rows = [DtcDefinition(*_FAULT_ROWS[name][:2], DtcKind.FAULT, name, _FAULT_ROWS[name][2], True)
            for name in FAULT_NAMES]
    rows.append(DtcDefinition(0x5A05, 0x00, DtcKind.NOT_ISOLABLE, "",
                              "a fault is detected but not isolable (candidate set in the snapshot)", True))
    for index, message in enumerate(INPUT_MESSAGES):
        code = 0xDA11 + index
        rows.append(DtcDefinition(code, 0x87, DtcKind.TIMEOUT, message,
                                  f"{message}: timeout (no good frame)", False))
        rows.append(DtcDefinition(code, 0x83, DtcKind.E2E, message,
                                  f"{message}: E2E error (CRC or alive counter)", False))
    rows.append(DtcDefinition(0x5A10, 0x44, DtcKind.NVM, "",
                              "fault-memory image corrupt or foreign at start: kept aside, fresh memory",
                              False))
    return tuple(rows)


DTC_TABLE: tuple[DtcDefinition, ...] = _build_table()
DTC_BY_NUMBER: Mapping[int, DtcDefinition] = MappingProxyType({d.number: d for d in DTC_TABLE})


@dataclasses.dataclass(frozen=True)
class SnapshotValues:
    """The values of one period a snapshot is taken from (SI units).

    ``magnitudes`` is keyed by fault name; ``candidates`` is the not-isolable candidate mask
    (bit i: ``FAULT_NAMES[i]``)."""

    speed_m_per_s: float
    yaw_rate_rad_per_s: float
    steering_angle_rad: float
    magnitudes: Mapping[str, float]
    candidates: int


@dataclasses.dataclass(frozen=True)
class Snapshot:
    """One snapshot record: the time [s] on the caller's time base and the values then.

    ``magnitude`` is the reconstructed magnitude of the DTC's own fault (its SI unit), 0 for
    the DTCs that are not a fault of Table 1."""

    time_s: float
    speed_m_per_s: float
    yaw_rate_rad_per_s: float
    steering_angle_rad: float
    magnitude: float
    candidates: int


@dataclasses.dataclass(frozen=True)
class DtcRecord:
    """The persistent state of one DTC (what the NVM image holds)."""

    number: int
    status: int
    occurrences: int = 0
    aging: int = 0
    first: Snapshot | None = None
    latest: Snapshot | None = None


_B = StatusBit
_FAIL_BITS = int(_B.TEST_FAILED | _B.TEST_FAILED_THIS_OPERATION_CYCLE | _B.PENDING_DTC | _B.CONFIRMED_DTC
                 | _B.TEST_FAILED_SINCE_LAST_CLEAR)
_KEEP_ON_COMPLETION = 0xFF & ~STATUS_CLEARED
_KEEP_ON_PASS = _KEEP_ON_COMPLETION & ~int(_B.TEST_FAILED)
_NOT_CLEAN = int(_B.TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE | _B.TEST_FAILED_THIS_OPERATION_CYCLE)
_KEEP_ON_HEALING = 0xFF & ~int(_B.PENDING_DTC | _B.WARNING_INDICATOR_REQUESTED)
_KEEP_ON_AGING = 0xFF & ~int(_B.CONFIRMED_DTC | _B.TEST_FAILED_SINCE_LAST_CLEAR)
_KEEP_ON_NEW_CYCLE = 0xFF & ~int(_B.TEST_FAILED_THIS_OPERATION_CYCLE)
_WARNING = int(_B.WARNING_INDICATOR_REQUESTED)
_FAILED = int(_B.TEST_FAILED)
_CONFIRMED = int(_B.CONFIRMED_DTC)
_NOT_COMPLETED_THIS_CYCLE = int(_B.TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE)


class DtcEntry:
    """Status byte, counters and snapshots of one DTC (rules in the module docstring).

    Parameters
    ----------
    definition:
        The DTC's row of the table.
    prefail_step:
        FDC increment per PREFAILED update (>= 1).

    Attributes
    ----------
    status : int
        The status byte.
    fdc : int
        The fault detection counter (-128...127).
    occurrences, aging : int
        Extended data records 01 and 02.
    first, latest : Snapshot or None
        Snapshot records 01 and 02.
    """

    __slots__ = ("definition", "prefail_step", "status", "fdc", "occurrences", "aging", "first",
                 "latest")

    def __init__(self, definition: DtcDefinition, prefail_step: int = 1) -> None:
        if isinstance(prefail_step, bool) or not isinstance(prefail_step, int) or prefail_step < 1:
            raise ValueError(f"prefail_step = {prefail_step!r} must be an integer >= 1")
        self.definition = definition
        self.prefail_step = prefail_step
        self.clear()

    @property
    def stored(self) -> bool:
        """Whether the DTC has an event-memory entry (failed since the clear, not aged out)."""
        return self.first is not None

    def clear(self) -> None:
        """ClearDiagnosticInformation: status 0x50, counters 0, snapshots deleted."""
        self.status = STATUS_CLEARED
        self.fdc = 0
        self.occurrences = 0
        self.aging = 0
        self.first: Snapshot | None = None
        self.latest: Snapshot | None = None

    def update(self, result: MonitorResult, now_s: float, values: SnapshotValues | None = None) -> bool:
        """Apply one monitor result at ``now_s`` [s]; return whether the persistent state changed.

        ``values`` are the period's values a snapshot is taken from on a rising edge of
        testFailed (None: no snapshot)."""
        before = self.status
        if result is MonitorResult.PASSED:
            self.fdc = FDC_MIN
            self.status &= _KEEP_ON_PASS
        elif result is MonitorResult.FAILED:
            self.fdc = FDC_MAX
            rising = not self.status & _FAILED
            self.status = (self.status | _FAIL_BITS) & _KEEP_ON_COMPLETION
            if self.definition.safety_relevant:
                self.status |= _WARNING
            aged = self.aging
            self.aging = 0
            if rising:
                self._occurrence(now_s, values)
                return True
            return self.status != before or aged != 0
        elif result is MonitorResult.PREFAILED:
            self.fdc = min(FDC_PREFAILED_MAX, max(self.fdc, 0) + self.prefail_step)
        elif result is not MonitorResult.NOT_COMPLETED:
            raise TypeError(f"result = {result!r} must be a MonitorResult")
        return self.status != before

    def _occurrence(self, now_s: float, values: SnapshotValues | None) -> None:
        self.occurrences = min(COUNTER_MAX, self.occurrences + 1)
        if values is None:       # nothing measured (e.g. the NVM DTC at start): time only
            snapshot = Snapshot(float(now_s), math.nan, math.nan, math.nan, math.nan, 0)
        else:
            definition = self.definition
            magnitude = values.magnitudes.get(definition.subject, 0.0) if definition.kind is DtcKind.FAULT else 0.0
            snapshot = Snapshot(float(now_s), float(values.speed_m_per_s), float(values.yaw_rate_rad_per_s),
                                float(values.steering_angle_rad), float(magnitude), int(values.candidates))
        if self.first is None:
            self.first = snapshot
        self.latest = snapshot

    def new_operation_cycle(self) -> bool:
        """End the current operation cycle and start the next; return whether the persistent
        state changed (it always does unless nothing was tested and nothing is pending)."""
        before = (self.status, self.aging, self.stored)
        status = self.status
        if not status & _NOT_CLEAN:                 # the ending cycle completed without failure
            status &= _KEEP_ON_HEALING
            if status & _CONFIRMED:
                self.aging = min(COUNTER_MAX, self.aging + 1)
                if self.aging >= AGING_CYCLES:
                    status &= _KEEP_ON_AGING
                    self.aging = 0
                    self.occurrences = 0
                    self.first = self.latest = None
        self.status = (status & _KEEP_ON_NEW_CYCLE) | _NOT_COMPLETED_THIS_CYCLE
        self.fdc = 0
        return (self.status, self.aging, self.stored) != before

    def record(self) -> DtcRecord:
        """The persistent state (for the NVM image)."""
        return DtcRecord(self.definition.number, int(self.status), self.occurrences, self.aging, self.first,
                         self.latest)

    def restore(self, record: DtcRecord) -> None:
        """Load the persistent state (FDC 0: it is not persisted)."""
        if record.number != self.definition.number:
            raise ValueError(f"record of DTC 0x{record.number:06X} restored into DTC "
                             f"0x{self.definition.number:06X}")
        self.status = int(record.status)
        self.occurrences = record.occurrences
        self.aging = record.aging
        self.first = record.first
        self.latest = record.latest
        self.fdc = 0
