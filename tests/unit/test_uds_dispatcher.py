"""The UDS server (ecu.uds.dispatcher): every NRC path and its order, sessions, S3, security
access, suppression, response pending, communication control and DTC setting.

Requests are built with udsoncan's request classes and responses parsed with its
``Response.from_payload`` and the services' ``interpret_response``: a real client's codec.
"""

from __future__ import annotations

import hashlib
import hmac
import random
import struct

import pytest
from udsoncan import Request, Response
from udsoncan.services import (ClearDiagnosticInformation, CommunicationControl, ControlDTCSetting,
                               DiagnosticSessionControl, ECUReset, ReadDataByIdentifier, ReadDTCInformation,
                               RoutineControl, SecurityAccess, TesterPresent, WriteDataByIdentifier)
from udsoncan.common.CommunicationType import CommunicationType

from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from ecu.uds.dids import DIDS, SNAPSHOT_DIDS, Identification, LiveValues
from ecu.uds.dispatcher import MAX_READ_DIDS, Application, DiagnosticServer, ServerConfig
from ecu.uds.dtc import DTC_TABLE, DtcKind, MonitorResult, SnapshotValues
from ecu.uds.memory import DtcMemory
from ecu.uds.security import security_key
from ecu.uds.services import ResetType, Session
from sbwbus.errors import ConfigError

SECRET = b"bench-secret-0123456789"
YRS = next(d for d in DTC_TABLE if d.subject == "yaw_rate_sensor").number
DAMPING = next(d for d in DTC_TABLE if d.subject == "damping").number
SAS_TIMEOUT = next(d for d in DTC_TABLE if d.kind is DtcKind.TIMEOUT and d.subject == "SasSteering").number
IDENT = Identification("SBW-0001", "0.1.0", "WVWZZZ1JZXW000001")
LIVE = LiveValues(magnitudes={"yaw_rate_sensor": 0.05, "steering_angle_sensor": 0.0, "cornering_stiffness": 0.0,
                              "damping": -40.0},
                  states={name: FaultState.OK for name in FAULT_NAMES} | {"damping": FaultState.CONFIRMED},
                  candidates=0, observer_status=1, rx_counters=(1000, 0, 2, 3, 0, 1, 0, 0, 70000),
                  speed_m_per_s=7.0, yaw_rate_rad_per_s=0.1, steering_angle_rad=-0.02)


class FakeApp(Application):
    """Records the calls; data from the identification, the live values and one tuning value."""

    def __init__(self) -> None:
        self.log: list[str] = []
        self.conditions = True
        self.commit_ok = True
        self.tuning = {0x0303: 2.0}

    def read_data(self, did):
        if did in self.tuning:
            return struct.pack(">d", self.tuning[did])
        return IDENT.read(did) or LIVE.read(did)

    def write_data(self, did, data):
        (value,) = struct.unpack(">d", data)
        if not 0.0 < value < 100.0:
            return 0x31
        self.tuning[did] = value
        self.log.append(f"write {did:04X}")
        return 0

    def conditions_correct(self, sid, subfunction):
        return self.conditions

    def commit(self):
        self.log.append("commit")
        return self.commit_ok

    def self_test(self):
        self.log.append("self_test")
        return b"\x00\x2a"


def make_server(now_s: float = 0.0, failed_attempts: int = 0, **config) -> tuple[DiagnosticServer, FakeApp]:
    app = FakeApp()
    memory = DtcMemory()
    server = DiagnosticServer(ServerConfig(secret=SECRET, **config), memory, app, random.Random(7).randbytes,
                              now_s, failed_attempts)
    return server, app


def comm(normal: bool = True, nm: bool = False) -> CommunicationType:
    return CommunicationType(0, normal_msg=normal, network_management_msg=nm)


def payload(request) -> bytes:
    return request.get_payload() if isinstance(request, Request) else bytes(request)


def ask(server, request, now_s: float = 0.0, functional: bool = False) -> list[bytes]:
    return server.process(payload(request), functional, now_s)


def one(server, request, now_s: float = 0.0, functional: bool = False) -> Response:
    responses = ask(server, request, now_s, functional)
    assert len(responses) == 1, [r.hex() for r in responses]
    response = Response.from_payload(responses[0])
    assert response.valid, response.invalid_reason
    return response


def nrc(server, request, now_s: float = 0.0, functional: bool = False) -> int:
    response = one(server, request, now_s, functional)
    assert not response.positive
    assert response.service.request_id() == payload(request)[0]
    return response.code


def extended(server, now_s: float = 0.0) -> None:
    assert one(server, DiagnosticSessionControl.make_request(3), now_s).positive


def unlock(server, now_s: float = 0.0) -> None:
    response = one(server, SecurityAccess.make_request(1, SecurityAccess.Mode.RequestSeed), now_s)
    seed = SecurityAccess.interpret_response(response, SecurityAccess.Mode.RequestSeed).service_data.seed
    key = security_key(SECRET, seed)
    assert one(server, SecurityAccess.make_request(1, SecurityAccess.Mode.SendKey, key), now_s).positive
    assert server.security.unlocked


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


VALUES = SnapshotValues(7.5, 0.12, -0.03, {"yaw_rate_sensor": 0.05}, 0b0001)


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
