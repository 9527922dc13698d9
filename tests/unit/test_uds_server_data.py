"""The UDS server (ecu.uds.dispatcher): routine control with response pending (the self test),
ECU reset, read and write data by identifier.

Requests and responses through udsoncan's codec (:mod:`tests.udsserver`).
"""

from __future__ import annotations

from udsoncan import Request, Response
from udsoncan.services import (DiagnosticSessionControl, ECUReset, ReadDataByIdentifier, RoutineControl,
                               WriteDataByIdentifier)

from ecu.uds.dtc import MonitorResult
from ecu.uds.services import ResetType, Session
from tests.udsserver import VALUES, YRS, ask, extended, make_server, nrc, one, unlock


# -- routine control: response pending ----------------------------------------------------------------


def test_self_test_answers_0x78_first_then_the_final_response_from_poll():
    server, app = make_server(self_test_s=0.1)
    extended(server)
    start = RoutineControl.make_request(0x0200, RoutineControl.ControlType.startRoutine)
    assert nrc(server, start, 1.0) == 0x78
    assert server.pending and server.poll(1.05) == []
    assert nrc(server, ReadDataByIdentifier.make_request(0xF190, {0xF190: "17s"}), 1.06) == 0x21   # busy
    assert ask(server, b"\x3e\x80", 1.07) == []
    final = server.poll(1.1)
    assert len(final) == 1 and app.log == ["self_test"]
    response = RoutineControl.interpret_response(Response.from_payload(final[0]))
    assert response.service_data.control_type_echo == 1 and response.service_data.routine_id_echo == 0x0200
    assert response.service_data.routine_status_record == b"\x00\x2a"
    assert not server.pending and server.poll(1.2) == []
    results = RoutineControl.make_request(0x0200, RoutineControl.ControlType.requestRoutineResults)
    response = RoutineControl.interpret_response(one(server, results, 1.3))
    assert response.service_data.routine_status_record == b"\x00\x2a"
    one(server, DiagnosticSessionControl.make_request(1), 1.4)
    assert one(server, results, 1.5).positive                               # results: also in default


def test_self_test_with_sprmib_still_sends_0x78_and_the_final_response():
    server, _ = make_server(self_test_s=0.2)
    extended(server)
    request = Request(RoutineControl, subfunction=1, suppress_positive_response=True, data=b"\x02\x00")
    assert nrc(server, request, 0.0) == 0x78
    assert Response.from_payload(server.poll(0.2)[0]).positive


def test_a_long_self_test_repeats_0x78_within_p2_star_and_s3_waits():
    server, _ = make_server(self_test_s=12.0)
    extended(server)
    assert nrc(server, RoutineControl.make_request(0x0200, 1), 0.0) == 0x78
    assert server.poll(2.4) == []
    repeat = server.poll(2.5)
    assert Response.from_payload(repeat[0]).code == 0x78
    assert server.poll(4.9) == [] and Response.from_payload(server.poll(5.0)[0]).code == 0x78
    assert Response.from_payload(server.poll(12.0)[0]).positive
    assert server.session is Session.EXTENDED                               # S3 stopped while pending
    server.poll(16.99)
    assert server.session is Session.EXTENDED
    server.poll(17.0)
    assert server.session is Session.DEFAULT


# -- reset, read and write data ------------------------------------------------------------------------------


def test_soft_reset_starts_a_new_operation_cycle_then_commits():
    server, app = make_server()
    extended(server)
    server.memory.update({YRS: MonitorResult.FAILED}, 1.0, VALUES)
    response = ECUReset.interpret_response(one(server, ECUReset.make_request(3), 2.0))
    assert response.service_data.reset_type_echo == 3
    assert server.reset_requested is ResetType.SOFT and app.log == ["commit"]
    assert server.memory[YRS].status & 0x40 and not server.memory[YRS].status & 0x02   # a new cycle
    assert server.session is Session.DEFAULT


def test_hard_reset_commits_and_leaves_the_new_cycle_to_the_restart():
    server, app = make_server()
    server.memory.update({YRS: MonitorResult.FAILED}, 1.0, VALUES)
    assert one(server, ECUReset.make_request(1)).positive
    assert server.reset_requested is ResetType.HARD and app.log == ["commit"]
    assert server.memory[YRS].status == 0xAF


def test_read_identification_and_live_dids_in_one_request():
    server, _ = make_server()
    config = {0xF190: "17s", 0xF18C: "16s", 0x0103: ">f", 0x0110: ">4B", 0x0113: ">9H", 0x0114: ">f"}
    request = ReadDataByIdentifier.make_request(list(config), config)
    values = ReadDataByIdentifier.interpret_response(one(server, request), list(config), config).service_data.values
    assert values[0xF190] == (b"WVWZZZ1JZXW000001",)
    assert values[0xF18C] == (b"SBW-0001        ",)
    assert values[0x0103] == (-40.0,)
    assert values[0x0110] == (0, 0, 0, 2)
    assert values[0x0113] == (1000, 0, 2, 3, 0, 1, 0, 0, 65535)             # saturated
    assert values[0x0114] == (7.0,)


def test_read_skips_unsupported_dids_when_one_is_supported():
    server, _ = make_server()
    responses = ask(server, b"\x22\x12\x34\xf1\x86")
    assert responses == [b"\x62\xf1\x86\x01"]


def test_write_tuning_did_extended_and_unlocked_then_committed():
    server, app = make_server()
    extended(server)
    unlock(server)
    request = WriteDataByIdentifier.make_request(0x0303, 3.5, {0x0303: ">d"})
    response = WriteDataByIdentifier.interpret_response(one(server, request))
    assert response.service_data.did_echo == 0x0303
    assert app.tuning[0x0303] == 3.5 and app.log == ["write 0303", "commit"]
    read = ReadDataByIdentifier.interpret_response(
        one(server, ReadDataByIdentifier.make_request(0x0303, {0x0303: ">d"})), 0x0303, {0x0303: ">d"})
    assert read.service_data.values[0x0303] == (3.5,)


def test_write_in_default_session_is_0x7f():
    server, _ = make_server()
    assert nrc(server, WriteDataByIdentifier.make_request(0x0303, 3.5, {0x0303: ">d"})) == 0x7F
