"""The UDS server (ecu.uds.dispatcher): communication control, DTC setting and the DTC services
(read by status mask, supported, snapshots, extended data, fault detection counters, clear).

Requests and responses through udsoncan's codec (:mod:`tests.udsserver`).
"""

from __future__ import annotations

import pytest
from udsoncan.services import ClearDiagnosticInformation, CommunicationControl, ControlDTCSetting, ReadDTCInformation

from ecu.uds.dids import DIDS, SNAPSHOT_DIDS
from ecu.uds.dtc import DTC_TABLE, MonitorResult, SnapshotValues
from tests.udsserver import DAMPING, SAS_TIMEOUT, VALUES, YRS, comm, extended, make_server, nrc, one


# -- communication control and DTC setting ----------------------------------------------------------------


def test_communication_control_stops_and_resumes_the_cyclic_frames():
    server, _ = make_server()
    extended(server)
    response = one(server, CommunicationControl.make_request(3, comm()))
    assert CommunicationControl.interpret_response(response).service_data.control_type_echo == 3
    assert not server.tx_enabled and not server.rx_enabled
    one(server, CommunicationControl.make_request(0, comm(nm=True)))
    assert server.tx_enabled and server.rx_enabled
    assert nrc(server, CommunicationControl.make_request(1, comm())) == 0x12


def test_control_dtc_setting_off_freezes_the_memory_and_on_resumes():
    server, _ = make_server()
    extended(server)
    response = one(server, ControlDTCSetting.make_request(2))
    assert ControlDTCSetting.interpret_response(response).service_data.setting_type_echo == 2
    assert not server.memory.update({YRS: MonitorResult.FAILED}, 1.0)
    assert server.memory[YRS].status == 0x50
    one(server, ControlDTCSetting.make_request(1, b"\xff\xff\xff"))
    assert server.memory.update({YRS: MonitorResult.FAILED}, 2.0)


# -- DTC services ---------------------------------------------------------------------------------------------


def failed_memory(server) -> None:
    memory = server.memory
    memory.update({YRS: MonitorResult.FAILED, SAS_TIMEOUT: MonitorResult.FAILED}, 3.0, VALUES)
    memory.update({YRS: MonitorResult.PASSED}, 4.0)
    memory.update({YRS: MonitorResult.FAILED}, 5.0, SnapshotValues(9.0, 0.2, 0.01, {"yaw_rate_sensor": 0.07}, 0))
    memory.update({DAMPING: MonitorResult.PREFAILED}, 5.0)
    memory.update({DAMPING: MonitorResult.PREFAILED}, 5.01)


def read_dtc(server, subfunction, **kwargs):
    interpret = {key: kwargs.pop(key) for key in ("didconfig", "extended_data_size") if key in kwargs}
    response = one(server, ReadDTCInformation.make_request(subfunction, **kwargs))
    assert response.positive
    return ReadDTCInformation.interpret_response(response, subfunction, **interpret).service_data


def test_read_dtc_number_and_list_by_status_mask():
    server, _ = make_server()
    failed_memory(server)
    data = read_dtc(server, 1, status_mask=0x08)
    assert data.dtc_count == 2 and data.status_availability.get_byte_as_int() == 0xFF and data.dtc_format == 1
    data = read_dtc(server, 2, status_mask=0x80)
    assert [(d.id, d.status.get_byte_as_int()) for d in data.dtcs] == [(YRS, 0xAF)]
    data = read_dtc(server, 2, status_mask=0x08)
    assert [(d.id, d.status.test_failed, d.status.warning_indicator_requested) for d in data.dtcs] == [
        (YRS, True, True), (SAS_TIMEOUT, True, False)]
    assert read_dtc(server, 2, status_mask=0x00).dtcs == []


def test_read_supported_dtcs_lists_the_whole_table():
    server, _ = make_server()
    data = read_dtc(server, 0x0A)
    assert [d.id for d in data.dtcs] == [d.number for d in DTC_TABLE]
    assert all(d.status.get_byte_as_int() == 0x50 for d in data.dtcs)


def test_read_snapshot_records_first_and_latest():
    server, _ = make_server()
    failed_memory(server)
    config = {did: DIDS[did].layout for did in SNAPSHOT_DIDS}
    data = read_dtc(server, 4, dtc=YRS, snapshot_record_number=0xFF, didconfig=config)
    (dtc,) = data.dtcs
    assert dtc.id == YRS and dtc.status.get_byte_as_int() == 0xAF
    records = {}
    for snapshot in dtc.snapshots:
        records.setdefault(snapshot.record_number, {})[snapshot.did] = snapshot.data[0]
    assert records[1] == {0x0200: 3.0, 0x0114: 7.5, 0x0120: pytest.approx(0.12), 0x0121: pytest.approx(-0.03),
                          0x0201: pytest.approx(0.05), 0x0111: 1}
    assert records[2][0x0200] == 5.0 and records[2][0x0114] == 9.0 and records[2][0x0201] == pytest.approx(0.07)
    data = read_dtc(server, 4, dtc=YRS, snapshot_record_number=2, didconfig=config)
    assert {s.record_number for s in data.dtcs[0].snapshots} == {2}
    data = read_dtc(server, 4, dtc=DAMPING, snapshot_record_number=0xFF, didconfig=config)
    assert data.dtcs[0].snapshots == []                                      # not stored: no records


def test_read_extended_data_occurrence_and_aging_counters():
    server, _ = make_server()
    failed_memory(server)
    data = read_dtc(server, 6, dtc=YRS, extended_data_record_number=0xFF, extended_data_size=1)
    assert [(e.record_number, e.raw_data) for e in data.dtcs[0].extended_data] == [(1, b"\x02"), (2, b"\x00")]
    server.memory.new_operation_cycle()
    server.memory.update({YRS: MonitorResult.PASSED}, 10.0)
    server.memory.new_operation_cycle()
    data = read_dtc(server, 6, dtc=YRS, extended_data_record_number=2, extended_data_size=1)
    assert [(e.record_number, e.raw_data) for e in data.dtcs[0].extended_data] == [(2, b"\x01")]
    data = read_dtc(server, 6, dtc=DAMPING, extended_data_record_number=0xFF, extended_data_size=1)
    assert data.dtcs[0].extended_data == []


def test_read_fault_detection_counters_of_prefailed_dtcs():
    server, _ = make_server()
    failed_memory(server)
    data = read_dtc(server, 0x14)
    assert [(d.id, d.fault_counter) for d in data.dtcs] == [(DAMPING, 2)]   # failed (127) is not prefailed


def test_clear_commits_before_the_positive_response():
    server, app = make_server()
    failed_memory(server)
    assert one(server, ClearDiagnosticInformation.make_request(0xFFFFFF)).positive
    assert app.log == ["commit"] and all(e.status == 0x50 for e in server.memory)
    assert one(server, ClearDiagnosticInformation.make_request(0xFFFFFF), functional=True).positive
