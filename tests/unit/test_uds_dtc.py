"""The DTC table and the status-byte state machine (ecu.uds.dtc), the fault memory (ecu.uds.memory).

Every bit transition of ISO 14229-1 D.2 as ecu/uds/dtc.py documents it, with an injected time
and explicit operation cycles.
"""

from __future__ import annotations

import math

import pytest

from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from ecu.inputs import REQUIRED_SIGNALS
from ecu.uds.dtc import (AGING_CYCLES, DTC_BY_NUMBER, DTC_TABLE, FAILURE_TYPES, STATUS_CLEARED, DtcEntry, DtcKind,
                         DtcRecord, MonitorResult, Snapshot, SnapshotValues, StatusBit, dtc_code_label)
from ecu.uds.memory import DtcMemory, InputHealth, candidate_mask, monitor_results

B = StatusBit
PASSED, FAILED, PREFAILED, NOT_COMPLETED = (MonitorResult.PASSED, MonitorResult.FAILED, MonitorResult.PREFAILED,
                                            MonitorResult.NOT_COMPLETED)
VALUES = SnapshotValues(7.5, 0.12, -0.03, {"yaw_rate_sensor": 0.05, "damping": -40.0}, 0b0101)


def definition(kind: DtcKind, subject: str = ""):
    return next(d for d in DTC_TABLE if d.kind is kind and (not subject or d.subject == subject))


def entry(kind: DtcKind = DtcKind.FAULT, subject: str = "yaw_rate_sensor", step: int = 1) -> DtcEntry:
    return DtcEntry(definition(kind, subject), prefail_step=step)


def bits(e: DtcEntry) -> set[StatusBit]:
    return {bit for bit in StatusBit if e.status & bit}


# -- the table ---------------------------------------------------------------------------------


def test_table_has_one_dtc_per_fault_not_isolable_each_input_twice_and_nvm():
    kinds = [d.kind for d in DTC_TABLE]
    assert [d.subject for d in DTC_TABLE if d.kind is DtcKind.FAULT] == list(FAULT_NAMES)
    assert kinds.count(DtcKind.NOT_ISOLABLE) == 1 and kinds.count(DtcKind.NVM) == 1
    for kind in (DtcKind.TIMEOUT, DtcKind.E2E):
        assert [d.subject for d in DTC_TABLE if d.kind is kind] == list(REQUIRED_SIGNALS)
    assert len(DTC_BY_NUMBER) == len(DTC_TABLE)                       # numbers unique
    assert all(d.failure_type in FAILURE_TYPES for d in DTC_TABLE)
    assert all(d.safety_relevant == (d.kind in (DtcKind.FAULT, DtcKind.NOT_ISOLABLE)) for d in DTC_TABLE)


def test_dtc_labels_follow_sae_j2012():
    assert dtc_code_label(0x5A01) == "C1A01"
    assert dtc_code_label(0x0123) == "P0123"
    assert dtc_code_label(0x9234) == "B1234"
    assert dtc_code_label(0xDA11) == "U1A11"
    assert definition(DtcKind.FAULT, "damping").label == "C1A04-92"
    assert definition(DtcKind.FAULT, "damping").number == 0x5A0492
    with pytest.raises(ValueError, match="DTC code = 65536 must be in 0..0xFFFF"):
        dtc_code_label(0x10000)


# -- the status byte -----------------------------------------------------------------------------


def test_fresh_entry_has_both_test_not_completed_bits_only():
    e = entry()
    assert e.status == STATUS_CLEARED == 0x50
    assert bits(e) == {B.TEST_NOT_COMPLETED_SINCE_LAST_CLEAR, B.TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE}
    assert (e.fdc, e.occurrences, e.aging, e.first, e.latest, e.stored) == (0, 0, 0, None, None, False)


def test_passed_resets_test_failed_and_both_not_completed_bits():
    e = entry()
    assert e.update(PASSED, 1.0) is True
    assert e.status == 0x00 and e.fdc == -128
    assert e.update(PASSED, 1.01) is False                            # nothing new to persist


def test_failed_sets_bits_0_1_2_3_5_and_7_resets_4_and_6():
    e = entry()
    assert e.update(FAILED, 2.0, VALUES) is True
    assert bits(e) == {B.TEST_FAILED, B.TEST_FAILED_THIS_OPERATION_CYCLE, B.PENDING_DTC, B.CONFIRMED_DTC,
                       B.TEST_FAILED_SINCE_LAST_CLEAR, B.WARNING_INDICATOR_REQUESTED}
    assert e.status == 0xAF and e.fdc == 127 and e.occurrences == 1 and e.stored
    assert e.update(FAILED, 2.01, VALUES) is False                    # still failing: no change


def test_warning_indicator_only_for_safety_relevant_dtcs():
    e = entry(DtcKind.TIMEOUT, "SasSteering")
    e.update(FAILED, 1.0, VALUES)
    assert e.status == 0x2F and not e.status & B.WARNING_INDICATOR_REQUESTED


def test_passed_after_failed_resets_only_test_failed():
    e = entry()
    e.update(FAILED, 1.0, VALUES)
    assert e.update(PASSED, 1.5) is True
    assert bits(e) == {B.TEST_FAILED_THIS_OPERATION_CYCLE, B.PENDING_DTC, B.CONFIRMED_DTC,
                       B.TEST_FAILED_SINCE_LAST_CLEAR, B.WARNING_INDICATOR_REQUESTED}
    assert e.fdc == -128


def test_not_completed_and_prefailed_keep_every_bit():
    e = entry()
    e.update(FAILED, 1.0, VALUES)
    for result in (NOT_COMPLETED, PREFAILED):
        assert e.update(result, 1.1) is False
        assert e.status == 0xAF                                       # testFailed kept (not estimable)
    fresh = entry()
    fresh.update(PREFAILED, 0.5)
    fresh.update(NOT_COMPLETED, 0.6)
    assert fresh.status == STATUS_CLEARED                             # still not completed


def test_new_cycle_after_a_failing_cycle_keeps_pending_confirmed_warning_and_test_failed():
    e = entry()
    e.update(FAILED, 1.0, VALUES)
    assert e.new_operation_cycle() is True
    assert bits(e) == {B.TEST_FAILED, B.PENDING_DTC, B.CONFIRMED_DTC, B.TEST_FAILED_SINCE_LAST_CLEAR,
                       B.TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE, B.WARNING_INDICATOR_REQUESTED}
    assert e.fdc == 0 and e.aging == 0


def test_a_clean_cycle_heals_pending_and_warning_and_counts_aging():
    e = entry()
    e.update(FAILED, 1.0, VALUES)
    e.new_operation_cycle()
    e.update(PASSED, 2.0)                                             # cycle 2: passes
    assert e.status & B.PENDING_DTC and e.status & B.WARNING_INDICATOR_REQUESTED   # until the cycle ends
    e.new_operation_cycle()
    assert bits(e) == {B.CONFIRMED_DTC, B.TEST_FAILED_SINCE_LAST_CLEAR, B.TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE}
    assert e.aging == 1


def test_a_cycle_without_a_test_result_changes_nothing_but_the_cycle_bits():
    e = entry()
    e.update(FAILED, 1.0, VALUES)
    e.new_operation_cycle()
    before = e.status
    e.update(NOT_COMPLETED, 2.0)                                      # settling all cycle long
    e.new_operation_cycle()
    assert e.status == before and e.aging == 0                        # pending and warning stay


def test_new_cycle_on_an_untested_entry_changes_nothing_persistent():
    e = entry()
    assert e.new_operation_cycle() is False and e.status == STATUS_CLEARED


def test_failure_in_a_new_cycle_sets_test_failed_this_cycle_again():
    e = entry()
    e.update(FAILED, 1.0, VALUES)
    e.update(PASSED, 1.2)
    e.new_operation_cycle()
    assert not e.status & B.TEST_FAILED_THIS_OPERATION_CYCLE
    e.update(FAILED, 3.0, VALUES)
    assert e.status & B.TEST_FAILED_THIS_OPERATION_CYCLE and e.status & B.TEST_FAILED


def clean_cycles(e: DtcEntry, count: int, t0: float = 10.0) -> None:
    for k in range(count):
        e.update(PASSED, t0 + k)
        e.new_operation_cycle()


def test_aging_after_40_fault_free_cycles_deletes_the_entry():
    e = entry()
    e.update(FAILED, 1.0, VALUES)
    e.new_operation_cycle()                                           # the failing cycle ends
    clean_cycles(e, AGING_CYCLES - 1)
    assert AGING_CYCLES == 40 and e.aging == 39
    assert e.status & B.CONFIRMED_DTC and e.status & B.TEST_FAILED_SINCE_LAST_CLEAR and e.stored
    clean_cycles(e, 1)
    assert bits(e) == {B.TEST_NOT_COMPLETED_THIS_OPERATION_CYCLE}
    assert (e.aging, e.occurrences, e.first, e.latest, e.stored) == (0, 0, None, None, False)


def test_a_failure_restarts_the_aging_counter():
    e = entry()
    e.update(FAILED, 1.0, VALUES)
    e.new_operation_cycle()
    clean_cycles(e, 30)
    assert e.aging == 30
    assert e.update(FAILED, 100.0, VALUES) is True and e.aging == 0
    e.new_operation_cycle()
    clean_cycles(e, AGING_CYCLES - 1)
    assert e.status & B.CONFIRMED_DTC
    assert e.occurrences == 2


def test_cycles_not_completed_neither_count_nor_reset_aging():
    e = entry()
    e.update(FAILED, 1.0, VALUES)
    e.new_operation_cycle()
    clean_cycles(e, 5)
    for _ in range(10):
        e.update(NOT_COMPLETED, 50.0)
        e.new_operation_cycle()
    assert e.aging == 5


def test_clear_returns_to_0x50_and_deletes_counters_and_snapshots():
    e = entry()
    e.update(FAILED, 1.0, VALUES)
    e.new_operation_cycle()
    e.update(PREFAILED, 2.0)
    e.clear()
    assert e.status == 0x50 and (e.fdc, e.occurrences, e.aging, e.stored) == (0, 0, 0, False)


# -- fault detection counter ----------------------------------------------------------------------


def test_fdc_jumps_up_from_passed_and_counts_prefailed_to_126_at_most():
    e = entry(step=10)
    e.update(PASSED, 0.0)
    assert e.fdc == -128
    e.update(PREFAILED, 0.01)
    assert e.fdc == 10                                                # jump to 0, then +10
    for k in range(20):
        e.update(PREFAILED, 0.02 + k)
    assert e.fdc == 126                                               # 127 only when failed
    e.update(NOT_COMPLETED, 1.0)
    assert e.fdc == 126
    e.update(FAILED, 2.0, VALUES)
    assert e.fdc == 127
    e.update(PREFAILED, 2.1)
    assert e.fdc == 126                                               # one step back from failed: capped
    e.new_operation_cycle()
    assert e.fdc == 0


def test_prefail_step_must_be_a_positive_integer():
    with pytest.raises(ValueError, match="prefail_step = 0"):
        DtcEntry(DTC_TABLE[0], prefail_step=0)


def test_update_refuses_a_result_that_is_not_a_monitor_result():
    with pytest.raises(TypeError, match="MonitorResult"):
        entry().update(FaultState.CONFIRMED, 0.0)


# -- occurrences and snapshots ---------------------------------------------------------------------


def test_occurrences_count_rising_edges_and_saturate_at_255():
    e = entry()
    for k in range(300):
        e.update(FAILED, 2.0 * k, VALUES)
        e.update(FAILED, 2.0 * k + 0.5, VALUES)                       # still failing: same occurrence
        e.update(PASSED, 2.0 * k + 1.0)
    assert e.occurrences == 255


def test_snapshot_01_is_the_first_occurrence_and_02_the_latest():
    e = entry(DtcKind.FAULT, "damping")
    e.update(FAILED, 3.0, VALUES)
    assert e.first == e.latest == Snapshot(3.0, 7.5, 0.12, -0.03, -40.0, 0b0101)
    e.update(PASSED, 4.0)
    later = SnapshotValues(12.0, 0.2, 0.01, {"damping": -55.0}, 0)
    e.update(FAILED, 5.0, later)
    assert e.first.time_s == 3.0 and e.first.magnitude == -40.0
    assert e.latest == Snapshot(5.0, 12.0, 0.2, 0.01, -55.0, 0)


def test_snapshot_magnitude_is_zero_for_dtcs_that_are_not_a_fault_and_nan_without_values():
    timeout = entry(DtcKind.TIMEOUT, "YrsYawRate")
    timeout.update(FAILED, 1.0, VALUES)
    assert timeout.first.magnitude == 0.0 and timeout.first.speed_m_per_s == 7.5
    nvm = entry(DtcKind.NVM, "")
    nvm.update(FAILED, 0.0)
    assert nvm.first.time_s == 0.0 and math.isnan(nvm.first.speed_m_per_s)


def test_record_and_restore_round_trip_without_the_fdc():
    e = entry()
    e.update(FAILED, 1.0, VALUES)
    e.new_operation_cycle()
    e.update(PREFAILED, 2.0)
    record = e.record()
    other = entry()
    other.restore(record)
    assert other.record() == record and other.fdc == 0
    with pytest.raises(ValueError, match="0x5A0164 restored into DTC 0x5A0264"):
        entry(DtcKind.FAULT, "steering_angle_sensor").restore(record)


# -- the memory ---------------------------------------------------------------------------------


def states(**overrides) -> dict[str, FaultState]:
    return {name: overrides.get(name, FaultState.OK) for name in FAULT_NAMES}


HEALTHY = {name: InputHealth(True, False, False) for name in REQUIRED_SIGNALS}


def number(kind: DtcKind, subject: str = "") -> int:
    return definition(kind, subject).number


@pytest.mark.parametrize("state, result", [
    (FaultState.OK, PASSED), (FaultState.SUSPECTED, PREFAILED), (FaultState.CONFIRMED, FAILED),
    (FaultState.NOT_ISOLABLE, PREFAILED), (FaultState.NOT_ESTIMABLE, NOT_COMPLETED)])
def test_fault_states_map_to_monitor_results(state, result):
    results = monitor_results(states(damping=state), True, HEALTHY)
    assert results[number(DtcKind.FAULT, "damping")] is result
    assert results[number(DtcKind.FAULT, "yaw_rate_sensor")] is PASSED
    assert monitor_results(states(damping=state), False, HEALTHY)[number(DtcKind.FAULT, "damping")] is NOT_COMPLETED


@pytest.mark.parametrize("state, result", [
    (FaultState.OK, PASSED), (FaultState.SUSPECTED, PREFAILED), (FaultState.NOT_ISOLABLE, FAILED),
    (FaultState.CONFIRMED, PASSED), (FaultState.NOT_ESTIMABLE, PASSED)])
def test_not_isolable_dtc(state, result):
    not_isolable = number(DtcKind.NOT_ISOLABLE)
    assert monitor_results(states(yaw_rate_sensor=state), True, HEALTHY)[not_isolable] is result
    assert monitor_results(states(yaw_rate_sensor=state), False, HEALTHY)[not_isolable] is NOT_COMPLETED


@pytest.mark.parametrize("health, timeout, e2e", [
    (InputHealth(True, False, False), PASSED, PASSED),
    (InputHealth(False, False, False), NOT_COMPLETED, NOT_COMPLETED),
    (InputHealth(False, True, False), FAILED, NOT_COMPLETED),
    (InputHealth(True, True, False), FAILED, NOT_COMPLETED),
    (InputHealth(True, False, True), PASSED, FAILED),
    (InputHealth(True, True, True), FAILED, FAILED)])
def test_input_health_maps_to_timeout_and_e2e_results(health, timeout, e2e):
    results = monitor_results(states(), True, {**HEALTHY, "YrsYawRate": health})
    assert results[number(DtcKind.TIMEOUT, "YrsYawRate")] is timeout
    assert results[number(DtcKind.E2E, "YrsYawRate")] is e2e
    assert results[number(DtcKind.TIMEOUT, "SasSteering")] is PASSED


def test_a_message_without_health_is_not_completed_and_nvm_is_not_a_period_result():
    results = monitor_results(states(), True, {})
    assert results[number(DtcKind.TIMEOUT, "InsSpeed")] is NOT_COMPLETED
    assert number(DtcKind.NVM) not in results


def test_memory_update_reports_changes_and_dtc_setting_off_freezes_it():
    memory = DtcMemory()
    results = monitor_results(states(), True, HEALTHY)
    assert memory.update(results, 0.0, VALUES) is True
    assert memory.update(results, 0.01, VALUES) is False
    memory.setting_enabled = False
    confirmed = monitor_results(states(yaw_rate_sensor=FaultState.CONFIRMED), True, HEALTHY)
    assert memory.update(confirmed, 1.0, VALUES) is False
    assert memory[number(DtcKind.FAULT, "yaw_rate_sensor")].status == 0x00
    memory.setting_enabled = True
    assert memory.update(confirmed, 2.0, VALUES) is True
    entry_ = memory[number(DtcKind.FAULT, "yaw_rate_sensor")]
    assert entry_.status == 0xAF and entry_.first.time_s == 2.0 and entry_.first.magnitude == 0.05


def test_memory_nvm_report_operation_cycle_clear_and_restore():
    memory = DtcMemory()
    assert memory.report_nvm(False, 0.0) is True
    nvm = memory[number(DtcKind.NVM)]
    assert nvm.status == 0x2F and nvm.stored
    assert memory.new_operation_cycle() is True
    assert memory.report_nvm(True, 1.0) is True and not nvm.status & B.TEST_FAILED
    records = memory.records()
    again = DtcMemory()
    again.restore(records)
    assert again.records() == records
    memory.clear()
    assert all(e.status == 0x50 for e in memory)
    with pytest.raises(ValueError, match="missing .*0x5A1044"):
        again.restore(records[:-1])
    with pytest.raises(ValueError, match="unknown .*0x123456"):
        again.restore(records[:-1] + (DtcRecord(0x123456, 0x50),))


def test_candidate_mask_uses_the_bus_bit_order():
    assert candidate_mask(()) == 0
    assert candidate_mask(("cornering_stiffness", "steering_angle_sensor")) == 0b0110
