"""``sbwbus.candumplog``: candump ``-L`` lines to frames, exactly, and back."""

from __future__ import annotations

import random
import re

import can
import pytest

from sbwbus.candumplog import (FD_LENGTHS, CandumpLineError, format_frame, format_message,
                               iter_frames, parse_line, parse_time_ns)

GOOD = "(1712345678.987654) vcan0 100#7B000500F2FF0000 R\n"


def one(line: str):
    (frame,) = iter_frames([line])
    return frame


@pytest.mark.parametrize("line, fields", [
    ("(0.000000) vcan0 100#7B000500F2FF0000 R", dict(arbitration_id=0x100, dlc=8, is_rx=True,
                                                     data=bytes.fromhex("7B000500F2FF0000"))),
    ("(1.5) can1 7FF#", dict(arbitration_id=0x7FF, data=b"", dlc=0)),
    ("(1.5) vcan0 201#C6 T", dict(arbitration_id=0x201, data=b"\xc6", is_rx=False)),
    ("(1.5) vcan0 12345678#11.22.33", dict(arbitration_id=0x12345678, is_extended_id=True,
                                           data=b"\x11\x22\x33", dlc=3)),
    ("(1.5) vcan0 1FFFFFFF#aa", dict(arbitration_id=0x1FFFFFFF, is_extended_id=True,
                                     data=b"\xaa")),
    ("(1.5) vcan0 123#1122334455667788_C", dict(dlc=12, data=bytes.fromhex("1122334455667788"))),
    ("(1.5) vcan0 123#R", dict(is_remote_frame=True, dlc=0, data=b"")),
    ("(1.5) vcan0 123#R5", dict(is_remote_frame=True, dlc=5, data=b"")),
    ("(1.5) vcan0 123#r8_E", dict(is_remote_frame=True, dlc=14)),
    ("(1.5) vcan0 12345678#R3", dict(is_remote_frame=True, is_extended_id=True, dlc=3)),
    ("(1.5) vcan0 123##1" + "AB" * 12, dict(is_fd=True, bitrate_switch=True, dlc=12,
                                            data=b"\xab" * 12)),
    ("(1.5) vcan0 123##3" + "00" * 64, dict(is_fd=True, bitrate_switch=True,
                                            error_state_indicator=True, dlc=64)),
    ("(1.5) vcan0 123##6.1122", dict(is_fd=True, error_state_indicator=True,
                                     data=b"\x11\x22", dlc=2)),
    ("(1.5) vcan0 123##0", dict(is_fd=True, data=b"", dlc=0)),
    # candump's error frames (lib.c): 8 digits with CAN_ERR_FLAG, the class in the ID
    ("(1.5) vcan0 20000004#0004000000000000", dict(is_error_frame=True, arbitration_id=0x4,
                                                   is_extended_id=False,
                                                   data=bytes.fromhex("0004000000000000"))),
    ("(1.5) vcan0 20000080#", dict(is_error_frame=True, arbitration_id=0x80, data=b"")),
])
def test_each_form_of_the_format(line, fields):
    for frame in (one(line), parse_line(line, 1)):
        for name, value in fields.items():
            assert getattr(frame, name) == value, name
        assert frame.line == 1


@pytest.mark.parametrize("text, ns", [
    ("1712345678.987654", 1_712_345_678_987_654_000),
    ("0.000001", 1_000), ("5", 5_000_000_000), ("5.", 5_000_000_000), ("0.1", 100_000_000),
    ("1.123456789", 1_123_456_789),
    ("1.0000000005", 1_000_000_000), ("1.0000000015", 1_000_000_002),   # half-even at the ns
    ("-2.5", -2_500_000_000), ("1.5e3", 1_500_000_000_000),
])
def test_timestamps_are_exact_integer_nanoseconds(text, ns):
    assert parse_time_ns(text) == ns
    assert one(f"({text}) vcan0 100#00").time_ns == ns


def test_a_float_would_not_be_exact_at_epoch_time():
    """Why integers: 1712345678.987654 s has no exact double (spacing 2.4e-7 s)."""
    exact = parse_time_ns("1712345678.987654")
    assert round(float("1712345678.987654") * 1e9) != exact


def _random_messages(seed: int, count: int) -> list[can.Message]:
    rng = random.Random(seed)
    messages, ts = [], 1.7e9 + rng.randrange(10 ** 9) / 1e6
    for _ in range(count):
        ts += rng.randrange(0, 20_000) / 1e6
        kind = rng.choice(("std", "ext", "remote", "fd", "error"))
        extended = kind == "ext" or (kind in ("remote", "fd") and rng.random() < 0.5)
        ident = rng.randrange(0x2000_0000 if extended else 0x800)
        if kind == "error":
            messages.append(can.Message(timestamp=ts, is_error_frame=True, arbitration_id=0x80,
                                        data=bytes(rng.randrange(256) for _ in range(8)),
                                        channel="vcan0"))
            continue
        length = rng.choice(sorted(FD_LENGTHS)) if kind == "fd" else rng.randrange(9)
        messages.append(can.Message(
            timestamp=ts, arbitration_id=ident, is_extended_id=extended,
            is_remote_frame=kind == "remote", is_fd=kind == "fd", is_rx=rng.random() < 0.5,
            bitrate_switch=kind == "fd" and rng.random() < 0.5,
            error_state_indicator=kind == "fd" and rng.random() < 0.5,
            data=None if kind == "remote" else bytes(rng.randrange(256) for _ in range(length)),
            channel=rng.choice(("vcan0", "can1"))))
    return messages


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """2,000 seeded random frames of every kind written by python-can's CanutilsLogWriter."""
    path = tmp_path_factory.mktemp("candump") / "random.log"
    messages = _random_messages(9, 2000)
    with can.CanutilsLogWriter(path) as writer:
        for message in messages:
            writer.on_message_received(message)
    return path, messages


def test_reads_what_python_can_writes_as_python_can_reads_it(written):
    path, _ = written
    with can.LogReader(path) as reader:
        theirs = list(reader)
    with open(path) as stream:
        ours = list(iter_frames(stream, require_eol=True))
    assert len(ours) == len(theirs) == 2000
    for frame, message in zip(ours, theirs):
        assert frame.time_ns == round(message.timestamp * 1e6) * 1000
        for name in ("is_error_frame", "is_remote_frame", "is_fd", "bitrate_switch",
                     "error_state_indicator"):
            assert getattr(frame, name) == getattr(message, name), name
        if frame.is_error_frame:           # python-can keeps nothing else of an error frame
            assert frame.arbitration_id == 0x80 and len(frame.data) == 8
            continue
        for name in ("arbitration_id", "is_extended_id", "is_rx", "dlc", "channel"):
            assert getattr(frame, name) == getattr(message, name), name
        assert frame.data == bytes(message.data)
        assert frame.to_message().equals(message, timestamp_delta=1e-6)


def test_format_message_writes_what_canutils_writer_writes(written):
    path, messages = written
    lines = path.read_text().splitlines()
    for line, message in zip(lines, messages):
        direction = "" if message.is_error_frame else (" R" if message.is_rx else " T")
        assert line == f"({message.timestamp:f}) {message.channel} {format_message(message)}" \
                       f"{direction}"


def test_format_frame_round_trips_through_the_parser():
    rng = random.Random(3)
    for _ in range(500):
        kind = rng.choice(("std", "ext", "remote", "fd", "error", "len8"))
        data = bytes(rng.randrange(256) for _ in range(
            rng.choice(sorted(FD_LENGTHS)) if kind == "fd" else 8 if kind == "len8"
            else 0 if kind == "remote" else rng.randrange(9)))
        flags = dict(is_extended_id=kind == "ext", is_remote_frame=kind == "remote",
                     is_error_frame=kind == "error", is_fd=kind == "fd",
                     bitrate_switch=kind == "fd" and rng.random() < 0.5,
                     error_state_indicator=kind == "fd" and rng.random() < 0.5)
        dlc = rng.randrange(9, 16) if kind == "len8" else rng.randrange(9) if kind == "remote" \
            else len(data)
        ident = rng.randrange(0x2000_0000 if kind in ("ext", "error") else 0x800)
        frame = one(f"(7.25) vcan0 {format_frame(ident, data, dlc=dlc, **flags)}")
        assert (frame.arbitration_id, frame.data, frame.dlc) == (ident, data, dlc)
        for name, value in flags.items():
            assert getattr(frame, name) == value


def test_the_fast_path_agrees_with_the_reference_parser(written):
    """``iter_frames`` inlines the common line; ``parse_line`` is the reference for every line."""
    path, _ = written
    lines = path.read_text().splitlines(keepends=True)
    lines += ["(1.000000) vcan0 100#0011 R\n", "(1.000000) vcan0 100#0011\n",
              "(1.000001) vcan0 00000100#0011 T\n", "(2.5) vcan0 100#\n"]
    assert list(iter_frames(lines)) == [parse_line(text, n) for n, text in enumerate(lines, 1)]


@pytest.mark.parametrize("bad, reason", [
    ("this is not candump", "fields"),
    ("(1.0) vcan0 100#0", "hex"),
    ("(1.0) vcan0 100#0G", "hex"),
    ("(1.0) vcan0 1000#00", "3 or 8 hex digits"),
    ("(1.0) vcan0 800#00", "above 7FF"),
    ("(1.0) vcan0 E0000000#00", "above the error flag"),
    ("(1.0) vcan0 100#001122334455667788", "more than 8"),
    ("(1.0) vcan0 100##0" + "00" * 65, "more than 64"),
    ("(1.0) vcan0 100##0" + "00" * 9, "not a CAN FD length"),
    ("(1.0) vcan0 100##", "flags digit"),
    ("(1.0) vcan0 12345###80:00:11223344#00", "CAN XL"),
    ("(1.0) vcan0 100#R9", "0..8"),
    ("(1.0) vcan0 100#1122_9", "9..F"),
    ("(1.0) vcan0 100#11..22", "whole bytes"),
    ("(1.0) vcan0 100", "no '#'"),
    ("(1.0) vcan0 100#00 X", "fields"),
    ("1.0 vcan0 100#00", "parentheses"),
    ("(1,5) vcan0 100#00", "not a number"),
    ("(nan) vcan0 100#00", "not finite"),
    ("(inf) vcan0 100#00", "not finite"),
    ("(-Infinity) vcan0 100#00", "not finite"),
    ("(\ufffd1.0) vcan0 100#00", "not a number"),
])
def test_a_bad_line_names_its_number_reason_and_text(bad, reason):
    with pytest.raises(CandumpLineError) as raised:
        list(iter_frames([GOOD, "\n", bad + "\n", GOOD]))
    error = raised.value
    assert error.line == 3 and reason in error.reason and not error.truncated
    assert str(error).startswith("line 3: ") and bad.strip()[:20] in str(error)


def test_a_cut_off_last_line_is_flagged_truncated():
    cut = GOOD[:32]                       # "(1712345678.987654) vcan0 100#7B" parses as 1 byte
    assert one(cut).data == b"\x7b"
    with pytest.raises(CandumpLineError) as raised:
        list(iter_frames([GOOD, cut], require_eol=True))
    assert raised.value.truncated and raised.value.line == 2
    with pytest.raises(CandumpLineError) as raised:
        list(iter_frames([GOOD, "(17123"]))
    assert raised.value.truncated


def test_blank_lines_are_skipped_but_counted():
    frames = list(iter_frames(["\n", GOOD, "   \n", GOOD], first_line=10))
    assert [frame.line for frame in frames] == [11, 13]


@pytest.mark.parametrize("stamp, reason", [
    ("1e999999999", "is out of range (|t| < 1e+15 s)"),       # was decimal.Overflow
    ("9" * 5000 + ".5", "is out of range"),                   # was int()'s 4300-digit ValueError
    ("-1e15", "is out of range"), ("1e15", "is out of range")])
def test_a_timestamp_out_of_range_is_a_bad_line(stamp, reason):
    """Found by tests/unit/test_fuzz_logreader.py: both escaped as tracebacks from sbw-ecu replay."""
    with pytest.raises(CandumpLineError, match=re.escape(reason)) as caught:
        one(f"({stamp}) vcan0 123#00\n")
    assert caught.value.line == 1 and len(str(caught.value)) < 200


def test_timestamps_just_inside_the_range_and_below_a_nanosecond():
    assert one("(999999999999999.999999999) vcan0 123#00").time_ns == 10 ** 24 - 1
    assert one("(1e-999999999) vcan0 123#00").time_ns == 0


def test_a_remote_frame_with_a_dlc_above_8_is_written_as_candump_writes_it():
    """Found by the fuzz tests: 123#R8_F was written back as 123#R (DLC 0)."""
    frame = one("(1.5) vcan0 123#R8_F")
    field = format_frame(frame.arbitration_id, frame.data, is_remote_frame=True, dlc=frame.dlc)
    assert field == "123#R8_F" and one(f"(1.5) vcan0 {field}").dlc == 15
