"""``python -m tests.system.uds_tester OUT.json``: one UDS tester session against ``sbw-ecu`` on
vcan0, run inside the VM (tests/system/test_vcan_uds.py), writing what it saw as JSON.

The tester is udsoncan's ``Client`` over ``IsoTPSocketConnection`` (the kernel's CAN_ISOTP
sockets), plus one raw functional socket (tx 0x7DF, rx 0x7E8) for the functional requests.
Every step waits for its response (P2 timeouts generous: the guest runs under TCG); a step's
outcome is recorded as ``"positive"`` or the NRC, nothing is asserted here.

Steps, in order: functional ``3E 80`` then functional ``22 F186`` (the first response on the
functional socket must be the 22's: the 3E 80 got none), physical ``3E 00``, ``19 0A``
(all 16 DTCs: a multi-frame response), extended session, ``85 02`` (DTC setting off: the clear's
status stays visible), ``14 FFFFFF``, ``19 02 FF``, ``85 01``, three wrong keys and one more
seed request, ``28 03 01``, five ``3E 00`` (at least five ECU periods without cyclic frames),
``28 00 01``.
"""

from __future__ import annotations

import json
import socket
import sys
import time

import isotp
import udsoncan
from udsoncan.client import Client
from udsoncan.connections import IsoTPSocketConnection
from udsoncan.exceptions import NegativeResponseException

INTERFACE = "vcan0"
TIMEOUT_S = 30.0


def _functional(out: dict) -> None:
    sock = isotp.socket(timeout=TIMEOUT_S)
    sock.set_opts(txpad=0xCC)
    sock.bind(INTERFACE, isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=0x7E8, txid=0x7DF))
    try:
        sock.send(b"\x3e\x80")
        sock.send(b"\x22\xf1\x86")
        first = sock.recv()
        out["functional_first_response"] = first.hex()
        sock.settimeout(0.5)
        try:
            out["functional_extra_response"] = sock.recv().hex()
        except (socket.timeout, TimeoutError):
            out["functional_extra_response"] = None
    finally:
        sock.close()


def _outcome(call) -> str | int:
    try:
        call()
    except NegativeResponseException as error:
        return int(error.response.code)
    return "positive"


def main(argv: list[str]) -> int:
    out: dict = {"t": {}}
    _functional(out)
    config = dict(udsoncan.configs.default_client_config)
    config.update({"request_timeout": TIMEOUT_S, "p2_timeout": TIMEOUT_S, "p2_star_timeout": TIMEOUT_S,
                   "use_server_timing": False})
    connection = IsoTPSocketConnection(INTERFACE, isotp.Address(isotp.AddressingMode.Normal_11bits,
                                                                rxid=0x7E8, txid=0x7E0))
    with Client(connection, config=config) as client:
        out["tester_present"] = _outcome(lambda: client.tester_present())
        supported = client.get_supported_dtc().service_data.dtcs
        out["supported_dtcs"] = [d.id for d in supported]
        client.change_session(3)
        client.control_dtc_setting(2)
        client.clear_dtc(0xFFFFFF)
        out["after_clear"] = {d.id: d.status.get_byte_as_int()
                              for d in client.get_dtc_by_status_mask(0xFF).service_data.dtcs}
        client.control_dtc_setting(1)
        keys = []
        for _ in range(3):
            client.request_seed(1)
            keys.append(_outcome(lambda: client.send_key(1, b"\x00\x00\x00\x00")))
        keys.append(_outcome(lambda: client.request_seed(1)))
        out["wrong_keys"] = keys
        out["t"]["stop"] = time.time()
        client.communication_control(3, 1)
        for _ in range(5):
            client.tester_present()
        out["t"]["resume"] = time.time()
        client.communication_control(0, 1)
    with open(argv[0], "w") as handle:
        json.dump(out, handle)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
