"""The fault memory: one :class:`~ecu.uds.dtc.DtcEntry` per row of the DTC table, pure.

Once per period the caller maps what the ECU knows to monitor results
(:func:`monitor_results`) and applies them (:meth:`DtcMemory.update`); at each start of an
operation cycle it calls :meth:`DtcMemory.new_operation_cycle`.  Results per DTC kind:

* a fault of Table 1, from its :class:`~ecu.fdi.monitor.FaultState` while the FDI is settled
  (observer sliding or reaching, inputs valid): ``ok`` -> PASSED, ``suspected`` and
  ``not_isolable`` -> PREFAILED (a candidate, not decided), ``confirmed`` -> FAILED,
  ``not_estimable`` -> NOT_COMPLETED (confirmed, no excitation now: testFailed is kept);
  anything while not settled -> NOT_COMPLETED;
* *not isolable*: FAILED while any state is ``not_isolable``, PREFAILED while any is
  ``suspected``, else PASSED (settled) or NOT_COMPLETED;
* an input timeout: FAILED while timed out, PASSED once the message has been received and is
  not timed out, NOT_COMPLETED before;
* an input E2E error: FAILED while its CRC or counter flag is set, PASSED while a received
  message is neither flagged nor timed out, NOT_COMPLETED else (nothing to check);
* the NVM DTC: reported once per start (:meth:`DtcMemory.report_nvm`).

ControlDTCSetting off (:attr:`DtcMemory.setting_enabled` False) freezes the status bits and
counters: updates are ignored; a clear and the operation cycles still apply.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping

from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from ecu.uds.dtc import DTC_TABLE, DtcDefinition, DtcEntry, DtcKind, DtcRecord, MonitorResult, SnapshotValues

_FAULT_RESULTS = {
    FaultState.OK: MonitorResult.PASSED,
    FaultState.SUSPECTED: MonitorResult.PREFAILED,
    FaultState.CONFIRMED: MonitorResult.FAILED,
    FaultState.NOT_ISOLABLE: MonitorResult.PREFAILED,
    FaultState.NOT_ESTIMABLE: MonitorResult.NOT_COMPLETED,
}


@dataclasses.dataclass(frozen=True)
class InputHealth:
    """Receive state of one input message this period (from ``ecu.inputs``).

    ``received``: a good frame came at least once; ``timeout``: timed out now; ``e2e_error``:
    its CRC or alive-counter flag is set now."""

    received: bool
    timeout: bool
    e2e_error: bool


def monitor_results(states: Mapping[str, FaultState], settled: bool,
                    inputs: Mapping[str, InputHealth], table: tuple[DtcDefinition, ...] = DTC_TABLE
                    ) -> dict[int, MonitorResult]:
    """The monitor results of one period, keyed by DTC number (rules in the module docstring).

    Parameters
    ----------
    states:
        The fault states of the FDI core, keyed by fault name.
    settled:
        Whether the FDI's verdicts are current (observer sliding or reaching, inputs valid).
    inputs:
        Per input message its :class:`InputHealth`; a message not listed gives NOT_COMPLETED.
    table:
        The DTC definitions to evaluate (default :data:`DTC_TABLE`).
    """
    results: dict[int, MonitorResult] = {}
    not_completed = MonitorResult.NOT_COMPLETED
    for definition in table:
        kind = definition.kind
        if kind is DtcKind.FAULT:
            result = _FAULT_RESULTS[states[definition.subject]] if settled else not_completed
        elif kind is DtcKind.NOT_ISOLABLE:
            values = set(states.values())
            if not settled:
                result = not_completed
            elif FaultState.NOT_ISOLABLE in values:
                result = MonitorResult.FAILED
            elif FaultState.SUSPECTED in values:
                result = MonitorResult.PREFAILED
            else:
                result = MonitorResult.PASSED
        elif kind is DtcKind.TIMEOUT or kind is DtcKind.E2E:
            health = inputs.get(definition.subject)
            result = not_completed if health is None else _input_result(kind, health)
        else:
            continue
        results[definition.number] = result
    return results


def _input_result(kind: DtcKind, health: InputHealth) -> MonitorResult:
    if kind is DtcKind.TIMEOUT:
        if health.timeout:
            return MonitorResult.FAILED
        return MonitorResult.PASSED if health.received else MonitorResult.NOT_COMPLETED
    if health.e2e_error:
        return MonitorResult.FAILED
    if health.received and not health.timeout:
        return MonitorResult.PASSED
    return MonitorResult.NOT_COMPLETED


def candidate_mask(candidates: tuple[str, ...]) -> int:
    """The not-isolable candidate set as a mask (bit i: ``FAULT_NAMES[i]``, as on the bus)."""
    return sum(1 << FAULT_NAMES.index(name) for name in candidates)


class DtcMemory:
    """Every DTC of ``table`` with its status, counters and snapshots.

    Parameters
    ----------
    table:
        The DTC definitions (default: :data:`~ecu.uds.dtc.DTC_TABLE`).
    prefail_step:
        FDC increment per PREFAILED update.

    Attributes
    ----------
    setting_enabled : bool
        ControlDTCSetting (0x85): False freezes the status bits and counters.
    """

    def __init__(self, table: tuple[DtcDefinition, ...] = DTC_TABLE, prefail_step: int = 1) -> None:
        self.table = table
        self.entries: dict[int, DtcEntry] = {d.number: DtcEntry(d, prefail_step) for d in table}
        if len(self.entries) != len(table):
            raise ValueError(f"DTC table has {len(table) - len(self.entries)} duplicate DTC numbers")
        self.setting_enabled = True
        self._nvm = next((d.number for d in table if d.kind is DtcKind.NVM), None)

    def __iter__(self) -> Iterator[DtcEntry]:
        return iter(self.entries.values())

    def __getitem__(self, number: int) -> DtcEntry:
        return self.entries[number]

    def __contains__(self, number: object) -> bool:
        return number in self.entries

    def update(self, results: Mapping[int, MonitorResult], now_s: float,
               values: SnapshotValues | None = None) -> bool:
        """Apply one period's results at ``now_s`` [s]; return whether the persistent state changed
        (the caller then schedules an NVM write).  Ignored while the DTC setting is off."""
        if not self.setting_enabled:
            return False
        changed = False
        entries = self.entries
        for number, result in results.items():
            if entries[number].update(result, now_s, values):
                changed = True
        return changed

    def report_nvm(self, ok: bool, now_s: float) -> bool:
        """The NVM test of this start: PASSED when the image was accepted (or absent), FAILED
        when it was refused; return whether the persistent state changed."""
        if self._nvm is None:
            return False
        return self.update({self._nvm: MonitorResult.PASSED if ok else MonitorResult.FAILED}, now_s)

    def new_operation_cycle(self) -> bool:
        """Start a new operation cycle for every DTC; return whether the persistent state changed."""
        changed = False
        for entry in self.entries.values():
            if entry.new_operation_cycle():
                changed = True
        return changed

    def clear(self) -> None:
        """ClearDiagnosticInformation of every DTC (group 0xFFFFFF)."""
        for entry in self.entries.values():
            entry.clear()

    def records(self) -> tuple[DtcRecord, ...]:
        """The persistent state of every DTC, in table order."""
        return tuple(entry.record() for entry in self.entries.values())

    def restore(self, records: tuple[DtcRecord, ...]) -> None:
        """Load the persistent state of every DTC (from a decoded NVM image)."""
        numbers = sorted(record.number for record in records)
        if numbers != sorted(self.entries):
            missing = sorted(set(self.entries) - set(numbers))
            extra = sorted(set(numbers) - set(self.entries))
            raise ValueError(f"records do not match the DTC table: missing {[f'0x{n:06X}' for n in missing]}, "
                             f"unknown {[f'0x{n:06X}' for n in extra]}")
        for record in records:
            self.entries[record.number].restore(record)
