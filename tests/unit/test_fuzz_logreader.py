"""Property-based fuzzing of the log reader of ``sbw-ecu replay`` (sbwbus/candumplog.py and
ecu/replay.py): truncated, garbage and mixed-format lines.

The reader either yields frames or raises :class:`CandumpLineError` (one line naming the line
number); the replay either counts what it read (a cut-off last line is ``truncated``) or stops
with one line and exit 2.  Nothing else may escape.  Deterministic (``derandomize=True``).
"""

from __future__ import annotations

import contextlib
import io
import re

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from ecu.calibration import load_calibration
from ecu.cli import main
from ecu.replay import replay
from sbwbus.candumplog import (FD_LENGTHS, CandumpFrame, CandumpLineError, format_frame,
                               iter_frames, parse_line)
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.errors import ConfigError

SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
CODEC = load_database(DEFAULT_DBC_PATH)
HEX = "0123456789abcdefABCDEF"

digits = st.text("0123456789", min_size=1, max_size=12)
stamps = st.one_of(
    st.builds(lambda s, f: f"({s}.{f})", digits, st.text("0123456789", max_size=12)),
    st.builds(lambda s: f"({s})", st.sampled_from((
        "nan", "inf", "-inf", "1e999999999", "-1e999999999", "1e-999999999", "9" * 5000,
        "1" + "0" * 4400 + ".5", "0." + "1" * 5000, "1.5e3", "-2.5", "+3", ".5", "5.", "",
        "1_000.0", "１２.５", "1e18", "1e15", "-0", "0x10", "1.2.3", "12:00")) ),
    st.builds(lambda s: f"({s})", st.text(max_size=8)),
    st.text(max_size=10))
channels = st.one_of(st.sampled_from(("vcan0", "can1", "any")), st.text(min_size=1, max_size=6))
idents = st.one_of(st.text(HEX, min_size=3, max_size=3), st.text(HEX, min_size=8, max_size=8),
                   st.sampled_from(("7FF", "800", "FFF", "1FFFFFFF", "20000080", "3FFFFFFF",
                                    "40000000", "FFFFFFFF")),
                   st.text(HEX, max_size=10), st.text(max_size=4))
hexbytes = st.integers(0, 130).flatmap(lambda n: st.text(HEX, min_size=n, max_size=n))
payloads = st.one_of(
    hexbytes, st.builds(lambda d: "#" + d, hexbytes),
    st.builds(lambda f, d: f"#{f}{d}", st.sampled_from("0123456789ABCDEFxg"), hexbytes),
    st.builds(lambda d: "##" + d, hexbytes),
    st.builds(lambda r: "R" + r, st.sampled_from(("", "0", "8", "9", "8_F", "8_9", "3_A", "x"))),
    st.builds(lambda d, s: d + "_" + s, hexbytes, st.text("0123456789ABCDEFG", max_size=2)),
    st.builds(lambda d: ".".join(d[i:i + 2] for i in range(0, len(d), 2)), hexbytes),
    st.text(max_size=12))
lines = st.one_of(
    st.builds(lambda t, c, i, p, d: f"{t} {c} {i}#{p}{d}\n", stamps, channels, idents, payloads,
              st.sampled_from(("", " R", " T", " r", " t", " X", " R extra"))),
    st.builds(lambda text: text + "\n", st.text(max_size=40)),
    st.just("\n"), st.just("   \n"), st.just("(1.0) vcan0 123#00\r\n"))


def mangle(text: str, cut: int | None, garbage: str) -> str:
    """Cut ``text`` at ``cut`` (a truncated capture) and/or splice garbage into it."""
    if cut is not None:
        text = text[:cut % (len(text) + 1)]
    if garbage:
        text = text + garbage
    return text


documents = st.builds(lambda body, cut, garbage: mangle("".join(body), cut, garbage),
                      st.lists(lines, max_size=20), st.one_of(st.none(), st.integers(0, 10 ** 6)),
                      st.one_of(st.just(""), st.text(max_size=12)))


def assert_one_line(error: BaseException) -> None:
    assert len(str(error).splitlines()) == 1 and str(error).strip()


@settings(max_examples=2000, **SETTINGS)
@given(text=documents, require_eol=st.booleans())
def test_the_reader_yields_frames_or_one_line_errors(text, require_eol):
    count = 0
    try:
        for frame in iter_frames(io.StringIO(text), require_eol=require_eol):
            count += 1
            assert isinstance(frame.time_ns, int) and isinstance(frame.data, bytes)
            assert 0 <= frame.arbitration_id <= 0x1FFFFFFF
            assert len(frame.data) <= (64 if frame.is_fd else 8)
            frame.to_message()                     # a can.Message of it, too
    except CandumpLineError as error:
        assert_one_line(error)
        assert str(error).startswith(f"line {error.line}: ")
        assert error.line >= count + 1


@settings(max_examples=2000, **SETTINGS)
@given(line=lines)
def test_each_line_parses_or_is_a_value_error(line):
    try:
        frame = parse_line(line, 7)
    except ValueError as error:                         # the documented refusal
        assert_one_line(error)
        return
    if frame is not None:
        again = parse_line(f"{line.split()[0]} {frame.channel} {format_frame(frame.arbitration_id, frame.data, is_extended_id=frame.is_extended_id, is_remote_frame=frame.is_remote_frame, is_error_frame=frame.is_error_frame, is_fd=frame.is_fd, bitrate_switch=frame.bitrate_switch, error_state_indicator=frame.error_state_indicator, dlc=frame.dlc)}", 7)  # noqa: E501
        assert again == frame._replace(is_rx=True)      # what is written reads back the same


frames = st.builds(
    lambda kind, ident, data, dlc, flags, ns: CandumpFrame(
        ns, 1, "vcan0", ident & (0x1FFFFFFF if kind in ("ext", "error") else 0x7FF),
        b"" if kind == "remote" else (data if kind == "fd" else data[:8]),
        dlc if kind == "remote" else (len(data) if kind == "fd" else len(data[:8])),
        kind == "ext", kind == "remote", kind == "error", kind == "fd",
        kind == "fd" and flags[0], kind == "fd" and flags[1]),
    st.sampled_from(("std", "ext", "remote", "fd", "error")), st.integers(0, 0x1FFFFFFF),
    st.sampled_from(sorted(FD_LENGTHS)).flatmap(lambda n: st.binary(min_size=n, max_size=n)),
    st.integers(0, 15), st.tuples(st.booleans(), st.booleans()), st.integers(0, 10 ** 19))


@settings(max_examples=1000, **SETTINGS)
@given(frame=frames)
def test_every_frame_written_reads_back(frame):
    field = format_frame(frame.arbitration_id, frame.data, is_extended_id=frame.is_extended_id,
                         is_remote_frame=frame.is_remote_frame,
                         is_error_frame=frame.is_error_frame, is_fd=frame.is_fd,
                         bitrate_switch=frame.bitrate_switch,
                         error_state_indicator=frame.error_state_indicator, dlc=frame.dlc)
    seconds, fraction = divmod(frame.time_ns, 10 ** 9)
    (back,) = iter_frames([f"({seconds}.{fraction:09d}) vcan0 {field}\n"])
    assert back == frame


# ------------------------------------------------------------------------------- the replay


@pytest.fixture(scope="module")
def calibration():
    return load_calibration()


def good_log(count: int) -> list[str]:
    """``count`` frames of a plausible capture, 10 ms apart, as candump -L lines."""
    out = []
    for k in range(count):
        for name in ("SasSteering", "SasTorque", "YrsYawRate", "InsSideslip", "InsSpeed"):
            message = CODEC[name]
            values = [1 if spec.name == "SideslipValid" else 0.0 for spec in message.signals]
            data = message.encode_protected(values, k % 15)
            out.append(f"(1712345678.{10_000 * k:06d}) vcan0 {message.frame_id:03X}#"
                       f"{data.hex().upper()}\n")
    return out


@settings(max_examples=200, **SETTINGS)
@given(extra=st.lists(st.tuples(st.integers(0, 30), lines), max_size=4),
       cut=st.one_of(st.none(), st.integers(0, 200)), suffix=st.sampled_from((".log", ".LOG")))
def test_the_replay_counts_or_exits_2_in_one_line(tmp_path_factory, calibration, extra, cut,
                                                  suffix):
    body = good_log(6)
    for where, line in extra:
        body.insert(where % (len(body) + 1), line)
    text = "".join(body)
    if cut is not None:
        text = text[:len(text) - cut % (len(text) + 1)]
    folder = tmp_path_factory.mktemp("replay")
    log = folder / f"fuzz{suffix}"
    log.write_text(text, encoding="utf-8")
    try:
        result = replay(log, folder / "out", CODEC, calibration)
    except ConfigError as error:
        assert_one_line(error)
        assert str(error).startswith(str(log))
        event("refused (exit 2)")
        return
    event(f"replayed, {result.truncated} truncated")
    assert result.truncated in (0, 1)
    assert result.frames_read <= text.count("\n") + 1


@settings(max_examples=200, **SETTINGS)
@given(kind=st.sampled_from((".asc", ".trc", ".blf", ".csv", ".log")),
       content=st.one_of(st.binary(max_size=300), st.builds(
           lambda parts: "".join(parts).encode(),
           st.lists(st.one_of(lines, st.sampled_from((
               "date Mon Apr 8 10:00:00.000 am 2024\n", "base hex  timestamps absolute\n",
               "   0.010000 1  123             Rx   d 8 00 11 22 33 44 55 66 77\n",
               ";$FILEVERSION=2.1\n", ";$STARTTIME=45000.5\n",
               "      1)        10.000 DT 0123 Rx 8  00 11 22 33 44 55 66 77\n",
               "LOGG\x90\x00\x00\x00", "timestamp,arbitration_id,extended,remote,error,dlc,data\n",
               "1.0,0x123,0,0,0,8,AAECAwQFBgc=\n"))), max_size=12))))
def test_the_cli_exits_0_or_2_in_one_line_on_any_file(tmp_path_factory, kind, content):
    folder = tmp_path_factory.mktemp("cli")
    log = folder / f"fuzz{kind}"
    log.write_bytes(content)
    stderr = io.StringIO()
    with contextlib.redirect_stderr(stderr):
        status = main(["replay", str(log), "--out", str(folder / "out")])
    err = stderr.getvalue()
    assert status in (0, 2), err
    event(f"exit {status}")
    assert "Traceback" not in err
    if status == 2:
        errors = [line for line in err.splitlines() if "error:" in line]
        assert len(errors) == 1 and errors[0].startswith("sbw-ecu: error: "), err
    else:
        assert re.search(r"\d+ ticks, \d+ frames read", err), err
