"""The NVM image codec (ecu.uds.nvm) and the atomic NVM file (ecu.uds.nvmfile).

Round trip; foreign, truncated, corrupt, other-version, other-table and invalid images refused
with a one-line reason; atomic writes in a temporary directory; a refused file set aside.
"""

from __future__ import annotations

import json
import math
import struct
import zlib

import pytest

from ecu.uds.dtc import DTC_TABLE, DtcKind, MonitorResult, SnapshotValues
from ecu.uds.memory import DtcMemory
from ecu.uds.nvm import MAGIC, VERSION, CommitScheduler, NvmError, NvmImage, decode, encode, table_fingerprint
from ecu.uds.nvmfile import load, set_aside, write_atomic

YRS = DTC_TABLE[0].number
NVM = next(d for d in DTC_TABLE if d.kind is DtcKind.NVM).number
VALUES = SnapshotValues(7.5, 0.12, -0.03, {"yaw_rate_sensor": 0.05}, 0b0001)


def sample_image() -> NvmImage:
    memory = DtcMemory()
    memory.update({YRS: MonitorResult.FAILED}, 1.25, VALUES)
    memory.update({YRS: MonitorResult.PASSED}, 2.0)
    memory.update({YRS: MonitorResult.FAILED}, 3.0 + 1e-9, VALUES)
    memory.new_operation_cycle()
    memory.report_nvm(False, 0.0)                      # a snapshot without values (NaN fields)
    return NvmImage(memory.records(), failed_attempts=2, tuning={"decision.horizon_s": 2.5})


def reframed(payload: bytes, version: int = VERSION, fingerprint: int | None = None, magic: bytes = MAGIC) -> bytes:
    """An image with a valid checksum around any payload (to reach the later checks)."""
    fingerprint = table_fingerprint() if fingerprint is None else fingerprint
    body = struct.pack(">8sHII", magic, version, fingerprint, len(payload)) + payload
    return body + struct.pack(">I", zlib.crc32(body))


def payload_of(data: bytes) -> dict:
    return json.loads(data[18:-4])


def refused(data: bytes) -> str:
    with pytest.raises(NvmError) as error:
        decode(data)
    message = str(error.value)
    assert "\n" not in message and message
    return message


# -- codec -------------------------------------------------------------------------------------


def test_round_trip_is_exact_and_deterministic():
    image = sample_image()
    data = encode(image)
    assert data == encode(image) and data[:8] == MAGIC
    decoded = decode(data)
    assert decoded.failed_attempts == 2 and decoded.tuning == {"decision.horizon_s": 2.5}
    yrs = decoded.dtcs[0]
    assert yrs == image.dtcs[0] and yrs.latest.time_s == 3.0 + 1e-9 and yrs.occurrences == 2
    nvm = next(r for r in decoded.dtcs if r.number == NVM)
    assert nvm.status == image.dtcs[-1].status and math.isnan(nvm.first.speed_m_per_s)
    memory = DtcMemory()
    memory.restore(decoded.dtcs)
    assert encode(NvmImage(memory.records(), 2, {"decision.horizon_s": 2.5})) == data


def test_fresh_memory_round_trips():
    image = NvmImage(DtcMemory().records())
    assert decode(encode(image)) == image


@pytest.mark.parametrize("cut", [0, 5, 21, -1, -5])
def test_truncated_images_are_refused(cut):
    data = encode(sample_image())
    message = refused(data[:cut])
    assert message.startswith("truncated") or message.startswith("length mismatch")


def test_truncated_message_names_the_sizes():
    assert refused(b"SBW") == "truncated: 3 bytes, a header and checksum need 22"
    data = encode(sample_image())
    assert refused(data[:-10]).startswith(f"length mismatch: header declares a {len(data) - 22}-byte payload, "
                                          f"the file has {len(data) - 32}")


def test_foreign_files_are_refused_by_their_magic():
    assert refused(b"[vehicle]\nmass_kg = 290.0\n# a calibration file, not an NVM image\n").startswith(
        "not a fault-memory image: magic b'[vehicle'")
    assert refused(bytes(64)).startswith("not a fault-memory image")


@pytest.mark.parametrize("offset", [8, 12, 20, 100, -3])
def test_any_flipped_byte_is_refused(offset):
    data = bytearray(encode(sample_image()))
    data[offset] ^= 0x01
    assert refused(bytes(data)).startswith(("checksum mismatch", "length mismatch"))


def test_checksum_message_names_both_values():
    data = bytearray(encode(sample_image()))
    data[30] ^= 0xFF
    stored = struct.unpack(">I", data[-4:])[0]
    computed = zlib.crc32(bytes(data[:-4]))
    assert refused(bytes(data)) == f"checksum mismatch: stored 0x{stored:08X}, computed 0x{computed:08X}"


def test_other_version_and_other_dtc_table_are_refused():
    payload = encode(sample_image())[18:-4]
    assert refused(reframed(payload, version=2)) == "format version 2, this ECU reads version 1"
    other = table_fingerprint(DTC_TABLE[:-1])
    assert refused(reframed(payload, fingerprint=other)) == (
        f"foreign DTC table: fingerprint 0x{other:08X}, this ECU's is 0x{table_fingerprint():08X}")
    assert decode(encode(NvmImage(DtcMemory(DTC_TABLE[:-1]).records()), DTC_TABLE[:-1]), DTC_TABLE[:-1])


def mutated(change) -> bytes:
    document = payload_of(encode(sample_image()))
    change(document)
    return reframed(json.dumps(document).encode())


@pytest.mark.parametrize("change, expected", [
    (lambda d: d.pop("tuning"), "payload: keys ['dtcs', 'failed_attempts'], expected"),
    (lambda d: d.update(failed_attempts=-1), "failed_attempts = -1 must be an integer in 0..255"),
    (lambda d: d.update(failed_attempts=True), "failed_attempts = True must be an integer"),
    (lambda d: d["dtcs"].pop(), "dtcs: 15 records, the DTC table has 16"),
    (lambda d: d["dtcs"][0].update(status=256), "dtc C1A01-64: status = 256 must be an integer in 0..255"),
    (lambda d: d["dtcs"][0].update(dtc=0x5A0264), "dtc C1A01-64: record holds DTC 0x5A0264, expected 0x5A0164"),
    (lambda d: d["dtcs"][5].update(status=0x80), "dtc U1A11-87: status 0x80 has the warning bit set"),
    (lambda d: d["dtcs"][0].update(aging=40), "dtc C1A01-64: aging = 40 must be an integer in 0..39"),
    (lambda d: d["dtcs"][0].update(latest=None), "dtc C1A01-64: first and latest snapshots must both be"),
    (lambda d: d["dtcs"][0].update(first=[1.0, 2.0]), "dtc C1A01-64: first = [1.0, 2.0] must be null or a list"),
    (lambda d: d["dtcs"][0]["first"].__setitem__(1, "7"), "dtc C1A01-64: first = [1.25, '7'"),
    (lambda d: d["tuning"].update({"decision.horizon_s": "2"}), "tuning.decision.horizon_s = '2' must be a finite"),
    (lambda d: d["dtcs"][0].pop("aging"), "dtc C1A01-64: keys ['dtc', 'first', 'latest', 'occurrences', 'status']"),
])
def test_invalid_fields_are_refused_with_a_named_reason(change, expected):
    assert refused(mutated(change)).startswith(expected)


def test_payload_that_is_not_json_is_refused():
    assert refused(reframed(b"\xff\xfe{")).startswith("payload is not JSON")
    assert refused(reframed(b"[" * 100000)).startswith("payload is not JSON")


def test_commit_scheduler_writes_only_changes_and_rate_limits_them():
    scheduler = CommitScheduler(min_interval_s=1.0)
    assert not scheduler.due(0.0)
    scheduler.mark()
    assert scheduler.due(0.0)
    scheduler.written(0.0)
    scheduler.mark()
    assert not scheduler.due(0.99) and scheduler.due(1.0)
    scheduler.written(1.0)
    assert not scheduler.due(5.0)
    with pytest.raises(ValueError, match="min_interval_s = -1"):
        CommitScheduler(-1)


# -- the file ------------------------------------------------------------------------------------


def test_atomic_write_replaces_the_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "ecu.nvm"
    first, second = encode(sample_image()), encode(NvmImage(DtcMemory().records()))
    write_atomic(path, first)
    assert path.read_bytes() == first
    write_atomic(path, second)
    assert path.read_bytes() == second
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ecu.nvm"]


def test_a_write_killed_before_the_rename_leaves_the_last_committed_image(tmp_path):
    path = tmp_path / "ecu.nvm"
    committed = encode(sample_image())
    write_atomic(path, committed)
    (tmp_path / ".ecu.nvm.tmp").write_bytes(committed[:17])       # the state a kill -9 mid-write leaves
    result = load(path)
    assert not result.refused and encode(result.image) == committed
    write_atomic(path, committed)                                 # the next write overwrites the stale temporary
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ecu.nvm"]


def test_load_missing_file_is_a_fresh_memory(tmp_path):
    result = load(tmp_path / "absent.nvm")
    assert result.image is None and not result.refused


def test_load_refused_file_sets_it_aside_and_reports_one_line(tmp_path):
    path = tmp_path / "ecu.nvm"
    for suffix in ("ecu.nvm.bad", "ecu.nvm.bad.1"):
        data = bytearray(encode(sample_image()))
        data[40] ^= 0x10
        path.write_bytes(bytes(data))
        result = load(path)
        assert result.image is None and result.refused
        assert "\n" not in result.message
        assert result.message.startswith(f"fault memory {path} refused: checksum mismatch")
        assert result.message.endswith(f"kept as {tmp_path / suffix}; starting a fresh memory")
        assert (tmp_path / suffix).read_bytes() == bytes(data) and not path.exists()


def test_load_unreadable_path_reports_without_raising(tmp_path):
    directory = tmp_path / "ecu.nvm"
    directory.mkdir()
    result = load(directory)
    assert result.refused and result.image is None and "\n" not in result.message


def test_set_aside_returns_the_new_name(tmp_path):
    path = tmp_path / "x.nvm"
    path.write_bytes(b"junk")
    assert set_aside(path) == tmp_path / "x.nvm.bad"
