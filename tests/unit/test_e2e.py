"""CRC-8 SAE J1850 and the E2E protector/checker (AUTOSAR Profile 1 style)."""

from __future__ import annotations

import pytest

from sbwbus.codec import load_database
from sbwbus.crc import CRC8_J1850_CHECK, CRC8_J1850_INIT, crc8_j1850, crc8_j1850_update
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.e2e import (
    COUNTER_MAX,
    DEFAULT_MAX_DELTA_COUNTER,
    E2EChecker,
    E2EProtector,
    E2EStatus,
    e2e_check,
    e2e_crc,
    e2e_crc_start,
)
from sbwbus.errors import ConfigError

S = E2EStatus


@pytest.fixture(scope="module")
def db():
    return load_database(DEFAULT_DBC_PATH)


# ----------------------------------------------------------------------------------- CRC


def test_crc_check_value():
    assert crc8_j1850(b"123456789") == CRC8_J1850_CHECK == 0x4B


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        ("00000000", 0x59),
        ("F20183", 0x37),
        ("0FAA0055", 0x79),
        ("00FF5511", 0xB8),
        ("332255AABBCCDDEEFF", 0xCB),
        ("926B55", 0x8C),
        ("FFFFFFFF", 0x74),
    ],
)
def test_crc_autosar_vectors(data, expected):
    assert crc8_j1850(bytes.fromhex(data)) == expected


def test_crc_empty_is_init_xor_out():
    assert crc8_j1850(b"") == 0x00


def test_crc_update_chains_like_one_call():
    data = bytes.fromhex("332255AABBCCDDEEFF")
    for split in range(len(data) + 1):
        register = crc8_j1850_update(CRC8_J1850_INIT, data[:split])
        assert crc8_j1850_update(register, data[split:]) ^ 0xFF == crc8_j1850(data)


def test_e2e_crc_covers_data_id_low_then_high_byte():
    payload = bytes.fromhex("03A00F18FC0000")
    assert e2e_crc(0x1101, payload) == crc8_j1850(bytes([0x01, 0x11]) + payload)
    assert e2e_crc(0x1101, payload) != e2e_crc(0x0111, payload)
    with pytest.raises(ValueError, match="65536"):
        e2e_crc_start(0x10000)


# --------------------------------------------------------------------- checker, pure function


def run(counters, crc_ok=None, max_delta=DEFAULT_MAX_DELTA_COUNTER):
    """Feed a counter sequence to a fresh checker; return the statuses."""
    checker = E2EChecker(max_delta)
    crc_ok = crc_ok or [True] * len(counters)
    return [checker.check(c, ok) for c, ok in zip(counters, crc_ok, strict=True)]


def test_in_sequence_is_initial_then_ok():
    assert run([5, 6, 7, 8]) == [S.INITIAL, S.OK, S.OK, S.OK]


def test_wrap_around_14_to_0_is_ok():
    assert run([13, 14, 0, 1]) == [S.INITIAL, S.OK, S.OK, S.OK]


def test_counter_cycle_over_many_wraps():
    statuses = run([k % 15 for k in range(100)])
    assert statuses[0] is S.INITIAL
    assert set(statuses[1:]) == {S.OK}


def test_repeated_counter():
    assert run([3, 4, 4, 4, 5]) == [S.INITIAL, S.OK, S.REPEATED, S.REPEATED, S.OK]


def test_some_lost_up_to_max_delta():
    # steps of 2 and 3 (1 and 2 frames lost) are accepted with the default max delta 3
    assert run([0, 2, 5, 6]) == [S.INITIAL, S.OK_SOME_LOST, S.OK_SOME_LOST, S.OK]
    assert run([13, 1]) == [S.INITIAL, S.OK_SOME_LOST]  # 13 -> 14 -> 0 -> 1 across the wrap


def test_jump_beyond_max_delta_is_wrong_sequence_then_resync():
    assert run([0, 1, 2, 9, 10, 11]) == [S.INITIAL, S.OK, S.OK, S.WRONG_SEQUENCE, S.OK, S.OK]


def test_backwards_jump_is_wrong_sequence():
    # going back by one is a forward step of 14
    assert run([5, 4, 5]) == [S.INITIAL, S.WRONG_SEQUENCE, S.OK]


def test_configurable_max_delta():
    assert run([0, 2], max_delta=1) == [S.INITIAL, S.WRONG_SEQUENCE]
    assert run([0, 5], max_delta=5) == [S.INITIAL, S.OK_SOME_LOST]
    assert run([0, 6], max_delta=5) == [S.INITIAL, S.WRONG_SEQUENCE]


@pytest.mark.parametrize("bad", [0, 15, -1])
def test_max_delta_out_of_range_is_config_error(bad):
    with pytest.raises(ConfigError, match=rf"max_delta_counter must be in 1\.\.14, got {bad}"):
        E2EChecker(bad)


def test_crc_error_leaves_state_unchanged():
    statuses = run([0, 1, 2, 3], crc_ok=[True, True, False, True])
    assert statuses == [S.INITIAL, S.OK, S.CRC_ERROR, S.OK_SOME_LOST]
    # a CRC error before any good frame keeps the checker waiting for its first frame
    assert run([7, 8], crc_ok=[False, True]) == [S.CRC_ERROR, S.INITIAL]


def test_counter_15_is_wrong_sequence_without_resync():
    assert run([13, 15, 14]) == [S.INITIAL, S.WRONG_SEQUENCE, S.OK]


def test_reset_waits_for_a_new_first_frame():
    checker = E2EChecker()
    assert checker.check(3, True) is S.INITIAL
    checker.reset()
    assert checker.last_counter is None
    assert checker.check(12, True) is S.INITIAL
    assert checker.check(13, True) is S.OK


def test_pure_transition_function():
    assert e2e_check(None, 4, True) == (4, S.INITIAL)
    assert e2e_check(4, 5, True) == (5, S.OK)
    assert e2e_check(4, 4, True) == (4, S.REPEATED)
    assert e2e_check(4, 5, False) == (4, S.CRC_ERROR)
    assert e2e_check(4, 12, True, 3) == (12, S.WRONG_SEQUENCE)
    assert e2e_check(14, 0, True) == (0, S.OK)


def test_status_validity():
    assert {s for s in E2EStatus if s.valid} == {S.OK, S.OK_SOME_LOST, S.INITIAL}


# -------------------------------------------------------------------- protector with codecs


def test_protector_counts_0_to_14_and_wraps(db):
    codec = db["YrsYawRate"]
    protector = E2EProtector(codec)
    counters = [codec.decode_protected(protector.protect((0.1,)))[1] for _ in range(32)]
    assert counters == [k % 15 for k in range(32)]
    assert max(counters) == COUNTER_MAX == 14


def test_protector_does_not_advance_on_nan(db):
    protector = E2EProtector(db["YrsYawRate"], counter=6)
    with pytest.raises(ValueError, match="NaN"):
        protector.protect((float("nan"),))
    assert protector.counter == 6


def test_protector_rejects_bad_start_counter(db):
    with pytest.raises(ValueError, match="0..14, got 15"):
        E2EProtector(db["YrsYawRate"], counter=15)


def test_sender_to_receiver_loop_with_losses_and_corruption(db):
    codec = db["SasSteering"]
    protector, checker = E2EProtector(codec), E2EChecker()
    statuses = []
    for k in range(40):
        data = protector.protect((0.001 * k, -0.01 * k))
        if k in (10, 20, 21):  # lost frames
            continue
        if k == 30:  # one bit flipped on the wire
            data = bytes([data[0], data[1], data[2] ^ 0x04]) + data[3:]
        values, counter, crc_ok = codec.decode_protected(data)
        statuses.append(checker.check(counter, crc_ok))
    assert statuses.count(S.INITIAL) == 1
    assert statuses.count(S.OK_SOME_LOST) == 3  # after 10, after 20+21, after the CRC error
    assert statuses.count(S.CRC_ERROR) == 1
    assert statuses.count(S.OK) == len(statuses) - 5


def test_frame_of_another_message_fails_crc(db):
    # same layout, different data ID: a frame re-sent under the wrong ID is caught (masquerade)
    a, b = db["SasTorque"], db["YrsYawRate"]
    data = a.encode_protected((1.0,), 0)
    assert a.decode_protected(data)[2]
    assert not b.decode_protected(data)[2]


def test_every_single_bit_flip_is_detected(db):
    codec = db["EcuSensorFault"]
    data = codec.encode_protected((0.2, -0.03), 9)
    assert codec.decode_protected(data)[1:] == (9, True)
    for bit in range(64):
        flipped = (int.from_bytes(data, "little") ^ (1 << bit)).to_bytes(8, "little")
        assert not codec.decode_protected(flipped)[2], bit
