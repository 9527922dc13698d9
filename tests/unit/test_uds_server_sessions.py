"""The UDS server (ecu.uds.dispatcher): sessions and S3, every NRC path and its order, security
access and its lockout, response suppression.

Requests and responses through udsoncan's codec (:mod:`tests.udsserver`).
"""

from __future__ import annotations

import hashlib
import hmac
import random

import pytest
from udsoncan import Request
from udsoncan.services import (ClearDiagnosticInformation, CommunicationControl, ControlDTCSetting,
                               DiagnosticSessionControl, ECUReset, ReadDataByIdentifier, ReadDTCInformation,
                               RoutineControl, SecurityAccess, TesterPresent, WriteDataByIdentifier)

from ecu.uds.dispatcher import MAX_READ_DIDS, Application, DiagnosticServer, ServerConfig
from ecu.uds.memory import DtcMemory
from ecu.uds.security import security_key
from ecu.uds.services import Session
from sbwbus.errors import ConfigError
from tests.udsserver import SECRET, YRS, ask, comm, extended, make_server, nrc, one, payload, unlock


# -- sessions and timing ---------------------------------------------------------------------------


@pytest.mark.parametrize("session", [1, 3])
def test_session_control_reports_p2_50_ms_and_p2_star_5000_ms(session):
    server, _ = make_server()
    response = DiagnosticSessionControl.interpret_response(one(server, DiagnosticSessionControl.make_request(session)))
    assert response.service_data.session_echo == session
    assert response.service_data.p2_server_max == pytest.approx(0.050)
    assert response.service_data.p2_star_server_max == pytest.approx(5.0)
    assert server.session == session


def test_active_session_did_f186():
    server, _ = make_server()
    request = ReadDataByIdentifier.make_request(0xF186, {0xF186: ">B"})
    read = ReadDataByIdentifier.interpret_response(one(server, request), 0xF186, {0xF186: ">B"})
    assert read.service_data.values[0xF186] == (1,)
    extended(server)
    read = ReadDataByIdentifier.interpret_response(one(server, request), 0xF186, {0xF186: ">B"})
    assert read.service_data.values[0xF186] == (3,)


def test_s3_returns_to_default_and_relocks_unless_kept_alive():
    server, _ = make_server()
    extended(server, 0.0)
    unlock(server, 0.1)
    assert ask(server, TesterPresent.make_request(), 4.9)                    # S3 restarts at 4.9
    server.poll(9.8)
    assert server.session is Session.EXTENDED and server.security.unlocked
    assert ask(server, Request(TesterPresent, subfunction=0, suppress_positive_response=True), 9.8) == []
    server.poll(14.79)
    assert server.session is Session.EXTENDED
    server.poll(14.8)                                                        # 5 s after the last request
    assert server.session is Session.DEFAULT and not server.security.unlocked


def test_s3_expiry_is_also_seen_by_the_next_request():
    server, _ = make_server()
    extended(server, 0.0)
    assert nrc(server, SecurityAccess.make_request(1, SecurityAccess.Mode.RequestSeed), 5.0) == 0x7F


def test_every_session_control_relocks_security():
    server, _ = make_server()
    extended(server)
    unlock(server)
    extended(server, 1.0)
    assert not server.security.unlocked


def test_entering_default_session_reenables_communication_and_dtc_setting():
    server, _ = make_server()
    extended(server)
    one(server, CommunicationControl.make_request(3, comm()))
    one(server, ControlDTCSetting.make_request(2))
    assert not server.tx_enabled and not server.rx_enabled and not server.memory.setting_enabled
    one(server, DiagnosticSessionControl.make_request(1), 1.0)
    assert server.tx_enabled and server.rx_enabled and server.memory.setting_enabled


# -- NRC paths and their order ---------------------------------------------------------------------


def test_0x11_service_not_supported_and_functional_suppression():
    server, _ = make_server()
    assert nrc(server, b"\x23\x00\x00\x10\x00\x04") == 0x11                 # ReadMemoryByAddress
    assert ask(server, b"\x23\x00\x00\x10\x00\x04", functional=True) == []


def test_0x7f_service_not_supported_in_active_session_before_0x13():
    server, _ = make_server()
    assert nrc(server, b"\x27") == 0x7F                                      # too short, but 0x7F first
    assert nrc(server, CommunicationControl.make_request(0, comm())) == 0x7F
    assert nrc(server, ControlDTCSetting.make_request(1)) == 0x7F
    assert ask(server, b"\x27\x01", functional=True) == []


def test_0x33_security_access_denied_before_0x13_and_0x31():
    server, _ = make_server()
    extended(server)
    assert nrc(server, WriteDataByIdentifier.make_request(0x0303, 3.0, {0x0303: ">d"})) == 0x33
    assert nrc(server, b"\x2e\x03") == 0x33                                  # too short
    assert nrc(server, b"\x2e\xf1\x90\x41") == 0x33                          # not writable
    assert nrc(server, b"\x2e\x03\x03\x00", functional=True) == 0x33         # not suppressed


def test_0x13_missing_sub_function_before_0x12():
    server, _ = make_server()
    assert nrc(server, b"\x10") == 0x13
    assert nrc(server, b"\x19") == 0x13


def test_0x12_sub_function_not_supported_and_functional_suppression():
    server, _ = make_server()
    assert nrc(server, DiagnosticSessionControl.make_request(2)) == 0x12     # programming session
    assert nrc(server, ECUReset.make_request(2)) == 0x12                     # keyOffOnReset
    assert nrc(server, b"\x19\x03") == 0x12
    assert nrc(server, b"\x3e\x01") == 0x12
    assert nrc(server, b"\x10\x82") == 0x12                                  # SPRMIB: negative still sent
    assert ask(server, DiagnosticSessionControl.make_request(2), functional=True) == []


def test_0x7e_sub_function_not_supported_in_active_session():
    server, _ = make_server()
    start = RoutineControl.make_request(0x0200, RoutineControl.ControlType.startRoutine)
    assert nrc(server, start) == 0x7E
    assert nrc(server, b"\x31\x01") == 0x7E                                  # before the length check
    assert ask(server, start, functional=True) == []


def test_0x13_exact_length_of_every_service():
    server, _ = make_server()
    for request in (b"\x10\x01\x00", b"\x11\x01\x00", b"\x3e\x00\x00", b"\x14\xff\xff", b"\x14\xff\xff\xff\x00",
                    b"\x19\x02", b"\x19\x01\xff\x00", b"\x19\x0a\x00", b"\x19\x14\x00", b"\x19\x04\x5a\x01\x64",
                    b"\x19\x06\x5a\x01\x64\x01\x00", b"\x22", b"\x22\xf1", b"\x22\xf1\x90\x01",
                    b"\x31\x03\x02"):
        assert nrc(server, request) == 0x13, request.hex()
    assert nrc(server, b"\x22" + b"\xf1\x90" * (MAX_READ_DIDS + 1)) == 0x13
    extended(server)
    unlock(server)
    for request in (b"\x27\x01\x00", b"\x27\x02\x00\x00\x00", b"\x28\x00", b"\x28\x00\x01\x00", b"\x85\x01\xff",
                    b"\x2e\x03\x03", b"\x2e\x03\x03\x00\x00\x00\x00\x00\x00\x00", b"\x31\x01\x02\x00\x00"):
        assert nrc(server, request) == 0x13, request.hex()


def test_0x13_before_0x22_conditions():
    server, app = make_server()
    app.conditions = False
    assert nrc(server, b"\x10\x03\x00") == 0x13
    assert nrc(server, b"\x11\x01\x00") == 0x13
    assert nrc(server, ClearDiagnosticInformation.make_request(0xFFFFFF)) == 0x22


def test_0x24_request_sequence_error_before_0x31_and_0x22():
    server, app = make_server()
    extended(server)
    assert nrc(server, SecurityAccess.make_request(1, SecurityAccess.Mode.SendKey, b"\x00" * 4)) == 0x24
    results = RoutineControl.make_request(0x0200, RoutineControl.ControlType.requestRoutineResults)
    assert nrc(server, results) == 0x24
    assert nrc(server, b"\x31\x03\x12\x34") == 0x24                          # unknown routine: 0x24 first
    app.conditions = False
    assert nrc(server, SecurityAccess.make_request(1, SecurityAccess.Mode.SendKey, b"\x00" * 4)) == 0x24


def test_0x31_request_out_of_range_paths_and_functional_suppression():
    server, _ = make_server()
    assert nrc(server, ClearDiagnosticInformation.make_request(0x5A0164)) == 0x31
    assert nrc(server, ReadDataByIdentifier.make_request(0x1234, {0x1234: ">B"})) == 0x31
    assert nrc(server, ReadDTCInformation.make_request(4, dtc=0x123456, snapshot_record_number=1)) == 0x31
    assert nrc(server, ReadDTCInformation.make_request(4, dtc=YRS, snapshot_record_number=3)) == 0x31
    assert nrc(server, ReadDTCInformation.make_request(6, dtc=YRS, extended_data_record_number=3)) == 0x31
    assert nrc(server, b"\x31\x03\x12\x34") == 0x24
    extended(server)
    assert nrc(server, b"\x31\x01\x12\x34") == 0x31
    assert nrc(server, CommunicationControl.make_request(0, comm(normal=False, nm=True))) == 0x31
    assert nrc(server, ControlDTCSetting.make_request(1, b"\x5a\x01\x64")) == 0x31
    unlock(server)
    assert nrc(server, b"\x2e\xf1\x90" + b"A" * 17) == 0x31                  # identification: read only
    assert nrc(server, WriteDataByIdentifier.make_request(0x0303, 500.0, {0x0303: ">d"})) == 0x31   # callback
    assert ask(server, ClearDiagnosticInformation.make_request(0x5A0164), functional=True) == []


def test_0x31_before_0x22():
    server, app = make_server()
    app.conditions = False
    assert nrc(server, ClearDiagnosticInformation.make_request(0x5A0164)) == 0x31
    assert nrc(server, ReadDataByIdentifier.make_request(0x1234, {0x1234: ">B"})) == 0x31


def test_0x22_conditions_not_correct_paths():
    server, app = make_server()
    extended(server)
    unlock(server)
    app.conditions = False
    for request in (DiagnosticSessionControl.make_request(1), ECUReset.make_request(1),
                    ClearDiagnosticInformation.make_request(0xFFFFFF),
                    ReadDataByIdentifier.make_request(0xF190, {0xF190: "17s"}),
                    WriteDataByIdentifier.make_request(0x0303, 3.0, {0x0303: ">d"}),
                    SecurityAccess.make_request(1, SecurityAccess.Mode.RequestSeed),
                    CommunicationControl.make_request(3, comm()),
                    ControlDTCSetting.make_request(2),
                    RoutineControl.make_request(0x0200, RoutineControl.ControlType.startRoutine)):
        assert nrc(server, request) == 0x22, payload(request).hex()
    assert server.session is Session.EXTENDED and server.tx_enabled and server.memory.setting_enabled
    assert server.reset_requested is None and "write 0303" not in app.log


def test_0x72_when_the_commit_fails():
    server, app = make_server()
    app.commit_ok = False
    assert nrc(server, ClearDiagnosticInformation.make_request(0xFFFFFF)) == 0x72
    assert nrc(server, ECUReset.make_request(1)) == 0x72
    assert server.reset_requested is None
    extended(server)
    app.commit_ok = True
    unlock(server)
    app.commit_ok = False
    assert nrc(server, WriteDataByIdentifier.make_request(0x0303, 3.0, {0x0303: ">d"})) == 0x72


def test_a_failed_commit_does_not_hide_an_invalid_key():
    server, app = make_server()
    extended(server)
    app.commit_ok = False
    assert wrong_key(server, 0.1) == 0x35 and server.failed_attempts == 1 and app.log == ["commit"]


def test_empty_request_gets_no_response():
    server, _ = make_server()
    assert ask(server, b"") == []


# -- security access ---------------------------------------------------------------------------------


def test_key_is_hmac_sha256_of_the_seed_truncated_to_4_bytes():
    seed = bytes.fromhex("01020304")
    assert security_key(SECRET, seed) == hmac.new(SECRET, seed, hashlib.sha256).digest()[:4]


def test_seed_comes_from_the_injected_rng_and_unlocked_gives_a_zero_seed():
    server, _ = make_server()
    extended(server)
    response = one(server, SecurityAccess.make_request(1, SecurityAccess.Mode.RequestSeed))
    seed = SecurityAccess.interpret_response(response, SecurityAccess.Mode.RequestSeed).service_data.seed
    assert seed == random.Random(7).randbytes(4)
    assert one(server, SecurityAccess.make_request(1, SecurityAccess.Mode.SendKey,
                                                   security_key(SECRET, seed))).positive
    response = one(server, SecurityAccess.make_request(1, SecurityAccess.Mode.RequestSeed))
    assert SecurityAccess.interpret_response(response, SecurityAccess.Mode.RequestSeed).service_data.seed == bytes(4)


def wrong_key(server, now_s: float) -> int:
    one(server, SecurityAccess.make_request(1, SecurityAccess.Mode.RequestSeed), now_s)
    return nrc(server, SecurityAccess.make_request(1, SecurityAccess.Mode.SendKey, b"\xde\xad\xbe\xef"), now_s)


def test_three_wrong_keys_then_0x36_then_0x37_until_10_s_passed():
    server, app = make_server()
    extended(server)
    assert wrong_key(server, 0.1) == 0x35
    assert nrc(server, SecurityAccess.make_request(1, SecurityAccess.Mode.SendKey, b"\xde\xad\xbe\xef"), 0.2) == 0x24
    assert wrong_key(server, 0.3) == 0x35
    assert wrong_key(server, 0.4) == 0x36
    assert server.failed_attempts == 3 and app.log.count("commit") == 3    # every counter change persisted
    seed_request = SecurityAccess.make_request(1, SecurityAccess.Mode.RequestSeed)
    for t in (0.5, 4.0, 8.0, 10.39):
        assert nrc(server, seed_request, t) == 0x37
    assert one(server, seed_request, 10.4).positive                         # the delay has passed
    assert server.failed_attempts == 0 and app.log.count("commit") == 4
    seed = SecurityAccess.interpret_response(one(server, seed_request, 10.5),
                                             SecurityAccess.Mode.RequestSeed).service_data.seed
    assert one(server, SecurityAccess.make_request(1, SecurityAccess.Mode.SendKey, security_key(SECRET, seed)),
               10.6).positive


def test_the_lockout_delay_restarts_after_a_restart():
    server, app = make_server(now_s=100.0, failed_attempts=3)
    extended(server, 105.0)
    seed_request = SecurityAccess.make_request(1, SecurityAccess.Mode.RequestSeed)
    assert nrc(server, seed_request, 109.9) == 0x37
    server.poll(110.0)                                                        # expiry seen by the poll
    assert server.failed_attempts == 0 and app.log == ["commit"]
    assert one(server, seed_request, 110.1).positive


def test_a_correct_key_resets_the_failed_attempts():
    server, _ = make_server()
    extended(server)
    wrong_key(server, 0.1)
    wrong_key(server, 0.2)
    unlock(server, 0.3)
    assert server.failed_attempts == 0


def test_server_config_and_secret_are_validated():
    with pytest.raises(ConfigError, match="secret: 5 bytes, at least 16"):
        DiagnosticServer(ServerConfig(secret=b"short"), DtcMemory(), Application(), random.Random(0).randbytes, 0.0)
    with pytest.raises(ConfigError, match="uds.s3_s = -1 must be a number >= 0"):
        ServerConfig(secret=SECRET, s3_s=-1)


# -- suppression ---------------------------------------------------------------------------------------


def test_suppress_positive_response_bit_suppresses_positive_responses_only():
    server, _ = make_server()
    assert ask(server, Request(DiagnosticSessionControl, subfunction=3, suppress_positive_response=True)) == []
    assert server.session is Session.EXTENDED                                # but it was executed
    assert ask(server, Request(TesterPresent, subfunction=0, suppress_positive_response=True)) == []
    assert ask(server, Request(TesterPresent, subfunction=0, suppress_positive_response=True),
               functional=True) == []
    assert one(server, TesterPresent.make_request(), functional=True).positive
    assert nrc(server, b"\x11\x81\x00") == 0x13                              # negative: sent


def test_functional_requests_get_positive_and_unsuppressed_negative_responses():
    server, app = make_server()
    assert one(server, DiagnosticSessionControl.make_request(3), functional=True).positive
    app.conditions = False
    assert nrc(server, ECUReset.make_request(1), functional=True) == 0x22
    assert nrc(server, b"\x10\x03\x00", functional=True) == 0x13
