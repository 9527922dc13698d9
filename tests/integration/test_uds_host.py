"""UDS host tier: the real ECU app with its diagnostic node, the real plant, can-isotp on both
sides, over python-can's virtual bus (tests/udsbench.py).

The fig8 test uses udsoncan's ``Client`` (its own threads, real-time timeouts) while the bench
ticks in real time after a lockstep run of the scenario; the others drive a can-isotp tester in
lockstep with the bench (deterministic, no thread, no real time).
"""

from __future__ import annotations

import math
import struct

import pytest

from ecu.uds.dtc import DTC_TABLE, STATUS_CLEARED, DtcKind
from ecu.uds.nvm import decode
from ecu.uds.security import security_key
from tests.udsbench import SECRET, Bench, decode as split

CAF = next(d for d in DTC_TABLE if d.subject == "cornering_stiffness").number
NVM_DTC = next(d for d in DTC_TABLE if d.kind is DtcKind.NVM).number
#: ΔC_af after paper-fig8 (fault 4 s to 10 s, read at 14 s): failed and confirmed this cycle,
#: the latest test passed (the fault is gone), warning indicator still requested.
CAF_STATUS_AFTER_FIG8 = 0x02 | 0x04 | 0x08 | 0x20 | 0x80


@pytest.fixture
def bench(tmp_path):
    bench = Bench(tmp_path / "nvm.bin", "no-fault-60s")
    yield bench
    bench.close()


def nrc(responses):
    assert len(responses) == 1, [r.hex() for r in responses]
    decoded = split(responses[0])
    assert not decoded.positive, responses[0].hex()
    return decoded.data[0]


def positive(responses):
    assert len(responses) == 1, [r.hex() for r in responses]
    decoded = split(responses[0])
    assert decoded.positive, responses[0].hex()
    return decoded.data


def unlock(bench):
    positive(bench.request(b"\x10\x03"))
    seed = positive(bench.request(b"\x27\x01"))[1:]
    positive(bench.request(b"\x27\x02" + security_key(SECRET, seed)))


@pytest.mark.slow
def test_fig8_caf_dtc_with_udsoncan_client(tmp_path):
    bench = Bench(tmp_path / "nvm.bin", "paper-fig8")
    try:
        bench.run(14.0)
        with bench.live(), bench.client() as client:
            dtcs = {d.id: d.status.get_byte_as_int() for d in client.get_dtc_by_status_mask(0xFF).service_data.dtcs}
            assert dtcs.get(CAF) == CAF_STATUS_AFTER_FIG8, {hex(k): hex(v) for k, v in dtcs.items()}
            assert not {n for n, s in dtcs.items() if s & 0x08} - {CAF}, "only the ΔC_af DTC is confirmed"
            (record,) = client.get_dtc_snapshot_by_dtc_number(CAF, record_number=1).service_data.dtcs
            snapshot = {s.did: s.data[0] for s in record.snapshots}
            assert 4.0 < snapshot[0x0200] < 6.0          # first occurrence: isolation after the 4 s onset
            assert snapshot[0x0114] == pytest.approx(7.0)
            assert -0.3 * 2500.0 * 1.3 < snapshot[0x0201] < -0.3 * 2500.0 * 0.7   # ΔC_af ≈ -750 N/rad
            assert snapshot[0x0111] == 0
            (extended,) = client.get_dtc_extended_data_by_dtc_number(CAF, record_number=0xFF,
                                                                       data_size=1).service_data.dtcs
            assert [(x.record_number, x.raw_data) for x in extended.extended_data] == [(1, b"\x01"), (2, b"\x00")]
            values = client.read_data_by_identifier([0x0102, 0x0110, 0xF190]).service_data.values
            assert values[0x0102] == (0.0,)              # the fault is over: nothing reconstructed
            assert values[0x0110] == (0, 0, 0, 0)
            assert values[0xF190] == "WVWZZZ1JZXW000001"
            client.change_session(3)
            client.control_dtc_setting(2)               # freeze: the clear's 0x50 stays visible
            client.clear_dtc(0xFFFFFF)
            statuses = {d.status.get_byte_as_int() for d in client.get_dtc_by_status_mask(0xFF).service_data.dtcs}
            assert statuses == {STATUS_CLEARED}
            image = decode((tmp_path / "nvm.bin").read_bytes())   # written before the positive response
            assert {r.status for r in image.dtcs} == {STATUS_CLEARED}
    finally:
        bench.close()


def test_bad_input_gets_the_right_nrc_nothing_persisted_period_held(bench):
    bench.run(3.0)                      # settled, every status written (rate limit 1 s)
    assert bench.nvm.idle and not bench.diag.scheduler.dirty
    writes, file = bench.nvm.writes, bench.nvm.path.read_bytes()
    ticks, first_frame = bench.k, len(bench.frames)
    cases = [
        (b"\x22", 0x13), (b"\x22\x01", 0x13), (b"\x19", 0x13), (b"\x10", 0x13), (b"\x14\xff\xff", 0x13),
        (b"\x23\x00\x00", 0x11), (b"\xba", 0x11), (b"\x22\x12\x34", 0x31), (b"\x22\xff\xff\x12\x34", 0x31),
        (b"\x10\x05", 0x12), (b"\x2e\x03\x03" + struct.pack(">d", 3.0), 0x7F), (b"\x27\x01", 0x7F),
        (b"\x19\x04\x12\x34\x56\x01", 0x31), (b"\x14\x00\x00\x01", 0x31), (b"\x31\x03\x02\x00", 0x24),
    ]
    for request, code in cases:
        assert nrc(bench.request(request)) == code, request.hex()
    positive(bench.request(b"\x10\x03"))
    assert nrc(bench.request(b"\x2e\x03\x03" + struct.pack(">d", 3.0))) == 0x33      # locked
    unlock(bench)
    before = positive(bench.request(b"\x22\x03\x03"))
    for request, code in [
        (b"\x2e\x03\x03" + struct.pack(">d", 3.0) + b"\x00", 0x13),       # one byte too many
        (b"\x2e\x03\x03" + bytes(3000), 0x13),                             # multi-frame, oversized
        (b"\x2e\x03\x03\x00", 0x13),
        (b"\x2e\x03\x03" + struct.pack(">d", -1.0), 0x31),                 # horizon_s <= 0
        (b"\x2e\x03\x03" + struct.pack(">d", math.nan), 0x31),
        (b"\x2e\x03\x10" + struct.pack(">d", math.inf), 0x31),
        (b"\x2e\xf1\x90" + b"X" * 17, 0x31),                                # not a tuning DID
        (b"\x22" + b"\x01\x00" * 17, 0x13),                                 # more DIDs than allowed
    ]:
        assert nrc(bench.request(request)) == code, request[:8].hex()
    assert positive(bench.request(b"\x22\x03\x03")) == before
    assert bench.diag.tuning.overrides == {}
    assert bench.nvm.writes == writes and bench.nvm.path.read_bytes() == file, "nothing persisted"
    # period held: every request answered within a few periods, the cyclic frames every period
    assert bench.k - ticks < 4 * (len(cases) + 13)
    status = [m for m in bench.frames[first_frame:] if m.arbitration_id == 0x200]
    assert len(status) >= bench.k - ticks - 1
    assert bench.app.receiver.counters.unknown_ids == 0            # diagnostic IDs never reach it


def test_functional_requests(bench):
    bench.run(0.5)
    assert bench.request(b"\x3e\x80", functional=True, max_ticks=5) == []
    assert bench.request(b"\x23\x00", functional=True, max_ticks=5) == []      # 0x11 suppressed
    assert positive(bench.request(b"\x3e\x00", functional=True)) == b"\x00"
    assert positive(bench.request(b"\x3e\x00")) == b"\x00"
    assert bench.request(b"\x3e\x80", max_ticks=5) == []


def test_communication_control_stops_and_resumes_cyclic_frames(bench):
    bench.run(0.5)
    positive(bench.request(b"\x10\x03"))
    positive(bench.request(b"\x28\x03\x01"))
    bench.run(0.5)
    frames = bench.collect()
    assert len([m for m in frames if m.arbitration_id == 0x100]) == 50       # the plant goes on
    assert not [m for m in frames if 0x200 <= m.arbitration_id <= 0x211]
    positive(bench.request(b"\x28\x00\x01"))
    bench.collect()
    bench.run(0.1)
    assert len([m for m in bench.collect() if m.arbitration_id == 0x200]) == 10
    assert bench.diag.memory[next(d.number for d in DTC_TABLE if d.kind is DtcKind.TIMEOUT)].status & 0x01 == 0


def test_security_lockout_survives_a_restart(tmp_path):
    bench = Bench(tmp_path / "nvm.bin", "no-fault-60s")
    try:
        bench.run(0.2)
        positive(bench.request(b"\x10\x03"))
        for expected in (0x35, 0x35, 0x36):
            positive(bench.request(b"\x27\x01"))
            assert nrc(bench.request(b"\x27\x02\x00\x00\x00\x00")) == expected
        assert nrc(bench.request(b"\x27\x01")) == 0x37
    finally:
        bench.close()
    restarted = Bench(tmp_path / "nvm.bin", "no-fault-60s")
    try:
        positive(restarted.request(b"\x10\x03"))
        assert nrc(restarted.request(b"\x27\x01")) == 0x37
        restarted.run(10.0)
        positive(restarted.request(b"\x10\x03"))
        seed = positive(restarted.request(b"\x27\x01"))[1:]
        positive(restarted.request(b"\x27\x02" + security_key(SECRET, seed)))
    finally:
        restarted.close()


def test_routine_pending_then_final_and_hard_reset(bench):
    bench.run(0.5)
    positive(bench.request(b"\x10\x03"))
    responses = bench.request(b"\x31\x01\x02\x00")
    assert [r.hex() for r in responses] == ["7f3178", "7101020000"]
    assert positive(bench.request(b"\x31\x03\x02\x00")) == b"\x03\x02\x00\x00"
    assert positive(bench.request(b"\x11\x01")) == b"\x01"
    bench.run(0.05)
    assert bench.app.resets == 1
    assert positive(bench.request(b"\x22\xf1\x86")) == b"\xf1\x86\x01"     # default session after reset
    image = decode(bench.nvm.path.read_bytes())
    assert image.dtcs == bench.diag.memory.records() or bench.diag.scheduler.dirty


def test_corrupt_nvm_file_is_kept_aside_and_reported(tmp_path):
    path = tmp_path / "nvm.bin"
    path.write_bytes(b"not a fault memory at all")
    bench = Bench(path, "no-fault-60s")
    try:
        assert len(bench.diag.notices) == 1 and "refused" in bench.diag.notices[0]
        assert (tmp_path / "nvm.bin.bad").read_bytes() == b"not a fault memory at all"
        assert bench.diag.memory[NVM_DTC].status & 0x09 == 0x09
        bench.run(1.5)
        stored = [(r.number, r.status, r.occurrences) for r in decode(path.read_bytes()).dtcs]
        assert stored == [(r.number, r.status, r.occurrences) for r in bench.diag.memory.records()]
    finally:
        bench.close()


def test_background_writer_holds_the_clear_response_until_written(tmp_path):
    bench = Bench(tmp_path / "nvm.bin", "no-fault-60s", background_nvm=True)
    try:
        bench.run(0.3)
        k = bench.k
        assert positive(bench.request(b"\x14\xff\xff\xff", max_ticks=90)) == b""
        assert bench.k - k < 90           # before the next rate-limited write (1 s)
        image = decode(bench.nvm.path.read_bytes())
        assert {r.status for r in image.dtcs} == {STATUS_CLEARED}
    finally:
        bench.close()
