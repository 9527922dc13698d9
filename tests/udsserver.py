"""The UDS server under test without a bus: :class:`FakeApp` (an ``Application`` that records the
calls) and request helpers, shared by ``tests/unit/test_uds_server_*.py``.

Requests are built with udsoncan's request classes and responses parsed with its
``Response.from_payload`` and the services' ``interpret_response``: a real client's codec.
"""

from __future__ import annotations

import random
import struct

from udsoncan import Request, Response
from udsoncan.services import DiagnosticSessionControl, SecurityAccess
from udsoncan.common.CommunicationType import CommunicationType

from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from ecu.uds.dids import Identification, LiveValues
from ecu.uds.dispatcher import Application, DiagnosticServer, ServerConfig
from ecu.uds.dtc import DTC_TABLE, DtcKind, SnapshotValues
from ecu.uds.memory import DtcMemory
from ecu.uds.security import security_key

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


#: The snapshot of a confirmation in the DTC and reset tests.
VALUES = SnapshotValues(7.5, 0.12, -0.03, {"yaw_rate_sensor": 0.05}, 0b0001)
