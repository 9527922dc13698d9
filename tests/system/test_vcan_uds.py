"""UDS on real SocketCAN: udsoncan's ``IsoTPSocketConnection`` (the kernel's CAN_ISOTP sockets)
against ``sbw-ecu`` (its kernel ISO-TP transport) while ``sbw-plant`` drives paper-fig8.

One run serves the module (``sbw-ecu`` takes a minute or more to start under TCG)::

    candump -L -D -d -r 8388608 vcan0 > uds.log
    sbw-ecu -i socketcan -c vcan0 --timeout-cycles 25 --nvm <share>/nvm.bin --uds-config <share>/uds.toml
    sbw-plant --channel vcan0 --scenario paper-fig8
    python -m tests.system.uds_tester <share>/uds.json          # tests/system/uds_tester.py

Nothing depends on the guest's speed: every step of the tester waits for its response, the
checks on the capture are about the *order* of frames (no cyclic frame between the positive
response to ``28 03`` and the request ``28 00``), never about their timing.
"""

from __future__ import annotations

import dataclasses
import json

import pytest

from ecu.uds.dtc import DTC_TABLE, STATUS_CLEARED
from tests.system.helpers import STARTUP_TIMEOUT_S, Product, require_real_time, slot_problems, start_capture
from tests.vm import VcanVirtualMachine, wait_for
from tests.vm.can_tools import read_candump_log

SECRET_HEX = "0f1e2d3c4b5a69788796a5b4c3d2e1f0"
ECU_CYCLIC = range(0x200, 0x212)
TESTER_TIMEOUT_S = 900.0
#: The tester's session (tests/system/uds_tester.py) sends at least this many requests.
MIN_REQUEST_STEPS = 15
#: The node's CPU time in a period with a request, at most 20 % of the 10 ms period in the
#: 1000 MIPS guest (the FDI core and the cyclic frames need the rest).
UDS_REQUEST_STEP_BUDGET_US = 2000


@dataclasses.dataclass
class UdsRun:
    result: dict
    frames: list
    ecu: Product
    summary: dict[str, int]


@pytest.fixture(scope="module")
def uds_run(vcan_vm: VcanVirtualMachine, vcan_report) -> UdsRun:
    vm = vcan_vm
    share = vm.shared_dir
    (share / "uds.toml").write_text(f'[uds]\nsecret_hex = "{SECRET_HEX}"\nvin = "WVWZZZ1JZXW000001"\n')
    log = share / "uds.log"
    dump = start_capture(vm, log, "vcan0")
    ecu = Product(vm, ["sbw-ecu", "-i", "socketcan", "-c", "vcan0", "--timeout-cycles", "25",
                       "--nvm", str(share / "uds-nvm.bin"), "--uds-config", str(share / "uds.toml")], "uds-ecu")
    plant = None
    try:
        ecu.wait_running(STARTUP_TIMEOUT_S)
        wait_for(lambda: "transport=KernelTransport" in ecu.stderr(), 60, what="the ECU's ISO-TP sockets",
                 details=ecu.tail)
        plant = Product(vm, ["sbw-plant", "--channel", "vcan0", "--scenario", "paper-fig8"], "uds-plant")
        plant.wait_running(STARTUP_TIMEOUT_S)
        out = share / "uds.json"
        result = vm.run(["python", "-m", "tests.system.uds_tester", str(out)], timeout=TESTER_TIMEOUT_S)
        assert result.returncode == 0, f"{result.stdout}\n{result.stderr}\n{ecu.tail()}"
        assert ecu.alive(), ecu.tail()
        assert ecu.terminate_and_wait(120) == 0, ecu.tail()
        summary = ecu.summary()
        vcan_report("uds session", f"sbw-ecu {summary}")
    finally:
        for product in (plant, ecu):
            if product is not None:
                product.kill_quietly()
        if dump.poll() is None:
            dump.terminate()
            dump.wait(30)
    return UdsRun(json.loads(out.read_text()), read_candump_log(log), ecu, summary)


def _index(frames, frame_id: int, prefix: bytes, start: int = 0) -> int:
    for index in range(start, len(frames)):
        if frames[index].arbitration_id == frame_id and bytes(frames[index].data).startswith(prefix):
            return index
    raise AssertionError(f"no frame 0x{frame_id:03X} starting {prefix.hex()} after index {start}")


def test_functional_tester_present_with_suppress_bit_gets_no_reply(uds_run):
    result = uds_run.result
    assert result["functional_first_response"] == "62f18601"      # the 22's, not a 3E's
    assert result["functional_extra_response"] is None
    assert result["tester_present"] == "positive"
    frames = uds_run.frames
    request = _index(frames, 0x7DF, b"\x02\x3e\x80")
    reply = _index(frames, 0x7E8, b"", request)
    assert bytes(frames[reply].data)[:4] == b"\x04\x62\xf1\x86"
    assert len(frames[reply].data) == 8 and bytes(frames[reply].data)[5:] == b"\xcc" * 3     # padded


def test_multi_frame_response_in_candump(uds_run):
    assert sorted(uds_run.result["supported_dtcs"]) == sorted(d.number for d in DTC_TABLE)
    frames = uds_run.frames
    request = _index(frames, 0x7E0, b"\x02\x19\x0a")
    first = _index(frames, 0x7E8, b"\x10\x43\x59\x0a", request)          # FF: 67 bytes
    flow = _index(frames, 0x7E0, b"\x30", first)                          # the tester's FC
    consecutive = [f for f in frames[flow:] if f.arbitration_id == 0x7E8][:9]
    assert [f.data[0] for f in consecutive] == [0x21 + i for i in range(9)]


def test_clear_gives_status_0x50_and_wrong_keys_035_036_037(uds_run):
    after = uds_run.result["after_clear"]
    assert len(after) == len(DTC_TABLE) and set(after.values()) == {STATUS_CLEARED}
    assert uds_run.result["wrong_keys"] == [0x35, 0x35, 0x36, 0x37]


def test_communication_control_03_stops_the_cyclic_frames(uds_run):
    frames = uds_run.frames
    stop = _index(frames, 0x7E8, b"\x02\x68\x03")
    resume = _index(frames, 0x7E0, b"\x03\x28\x00\x01", stop)
    between = frames[stop + 1:resume]
    presents = [f for f in between if f.arbitration_id == 0x7E8 and bytes(f.data)[:2] == b"\x02\x7e"]
    assert len(presents) == 5                                # five ECU periods at least
    assert not [f for f in between if f.arbitration_id in ECU_CYCLIC]
    assert [f for f in between if f.arbitration_id == 0x100], "the plant went on"
    back = _index(frames, 0x7E8, b"\x02\x68\x00", resume)
    assert [f for f in frames[back:] if f.arbitration_id == 0x200], "cyclic frames resumed"


def test_the_tester_session_keeps_the_ecu_period(uds_run):
    """UDS work never makes the period overrun: with a tester session running, ``sbw-ecu`` keeps
    >= 99 % of its slots, and the node's own CPU time in a period that served a request
    (``uds_worst_request_step``, :func:`time.thread_time`) stays within its budget."""
    s = uds_run.summary
    require_real_time(slot_problems({"sbw-ecu (tester session)": (s["overruns"], s["ticks"] + s["overruns"])}))
    assert s["uds_request_steps"] >= MIN_REQUEST_STEPS, s
    assert s["uds_worst_request_step"] <= UDS_REQUEST_STEP_BUDGET_US, s
