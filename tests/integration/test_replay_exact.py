"""``sbw-ecu replay`` on an integer time base: exact for any format and any time offset.

One bus-lockstep capture (yaw-rate-step cut to 4.6 s: the yaw-rate sensor fault from 4 s) is
written again with python-can's writers as ``.log``/``.asc``/``.blf``/``.trc``, shifted by 0,
1.7e9 s (epoch time, where a double's spacing is 0.24 µs) and an odd offset; every copy must give
the same ECU frames at the same relative times and the same ``metrics.json``, and those
verdicts must confirm the injected fault.  Then the bad timestamps: NaN/inf, going back, gaps.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math

import can
import pytest

from ecu.calibration import load_calibration
from ecu.cli import main
from ecu.replay import MAX_BACKWARD_S, MAX_GAP_S, Restart, replay
from plant.scenario import load_scenario
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.errors import ConfigError
from sbwsim.buslockstep import run_bus_lockstep

PERIOD = 0.01
OFFSETS = (0.0, 1.7e9, 1712345678.987654)
FORMATS = ("log", "asc", "blf", "trc")
ECU_IDS = ("200", "201", "202", "203", "210", "211")
#: Lines of the capture per tick: 6 plant frames (with truth) + 6 ECU frames.
PER_TICK = 12


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    """(lockstep trace, candump bus.log) of yaw-rate-step cut to 4.6 s, 10 ms."""
    out = tmp_path_factory.mktemp("capture")
    scenario = dataclasses.replace(load_scenario("yaw-rate-step"), duration_s=4.6)
    trace = run_bus_lockstep(scenario, PERIOD, out)
    return trace, out / "bus.log"


@pytest.fixture(scope="module")
def codec():
    return load_database(DEFAULT_DBC_PATH)


def stamp_us(line: str) -> int:
    """The candump stamp of ``line`` in integer µs, read from its digits."""
    seconds, micros = line.split()[0][1:-1].split(".")
    return int(seconds) * 1_000_000 + int(micros)


def with_stamp(line: str, us: int) -> str:
    rest = line.split(" ", 1)[1]
    return f"({'-' if us < 0 else ''}{abs(us) // 1_000_000}.{abs(us) % 1_000_000:06d}) {rest}"


def relative(ecu_log) -> list[str]:
    """ecu.log as ``<µs from its first line> <interface> <frame> <flag>`` lines."""
    lines = ecu_log.read_text().splitlines()
    t0 = stamp_us(lines[0])
    return [f"{stamp_us(line) - t0} {line.split(' ', 1)[1]}" for line in lines]


def write_copy(source, path, offset: float) -> None:
    """``source`` rewritten by python-can's writer for ``path``'s suffix, ``offset`` s later."""
    with can.LogReader(source) as reader, can.Logger(path) as writer:
        for message in reader:
            shifted = copy.copy(message)
            shifted.timestamp = message.timestamp + offset
            writer.on_message_received(shifted)


@pytest.fixture(scope="module")
def reference(capture, codec, tmp_path_factory):
    """The replay of the capture itself: (relative ecu.log, metrics.json bytes, result)."""
    out = tmp_path_factory.mktemp("reference")
    result = replay(capture[1], out, codec, load_calibration())
    return relative(result.ecu_log), (out / "metrics.json").read_bytes(), result


@pytest.mark.parametrize("offset", OFFSETS)
@pytest.mark.parametrize("fmt", FORMATS)
def test_every_format_at_every_offset_gives_the_same_outputs(capture, reference, codec,
                                                             tmp_path, fmt, offset):
    log = tmp_path / f"bus.{fmt}"              # same stem: metrics.json names the scenario "bus"
    write_copy(capture[1], log, offset)
    result = replay(log, tmp_path / "out", codec, load_calibration())
    lines, metrics, first = reference
    assert (result.ticks, result.frames_read) == (first.ticks, first.frames_read) == (460, 460 * PER_TICK)
    assert (result.out_of_order, result.restarts, result.truncated) == (0, (), 0)
    assert relative(result.ecu_log) == lines
    assert (tmp_path / "out" / "metrics.json").read_bytes() == metrics
    # ecu.log is on the log's own time base (python-can reads .asc back relative to its start)
    start = "(0.000000)" if fmt == "asc" else f"({offset:.6f})"
    assert result.start == start
    assert result.ecu_log.read_text().startswith(start + " vcan0 200#")


def test_replayed_verdicts_confirm_the_injected_fault(capture, reference):
    trace, _ = capture
    (injected,) = trace.scenario.faults
    metrics = json.loads(reference[1])
    (scored,) = metrics["faults"]
    (live,) = trace.metrics()["faults"]
    assert scored["target"] == injected.target == "yaw_rate_sensor"
    assert scored["start"] == pytest.approx(injected.start_s)
    assert scored["detected"] and scored["isolated"]
    assert metrics["false_alarms"] == 0 and metrics["wrong_confirmations"] == 0
    assert (scored["detection_delay_s"], scored["isolation_delay_s"]) == \
        (live["detection_delay_s"], live["isolation_delay_s"])


def test_ticks_follow_the_exact_boundaries_of_a_jittered_log(capture, codec, tmp_path):
    """Frames 1 µs after a boundary go to the next tick, at or before it to this one."""
    lines = capture[1].read_text().splitlines(keepends=True)[:50 * PER_TICK]   # 50 ticks
    t0 = 1_712_345_678_987_654
    late = [with_stamp(line, t0 + stamp_us(line) + (1 if n % PER_TICK == 3 else 0))
            for n, line in enumerate(lines)]
    (tmp_path / "late.log").write_text("".join(late))
    result = replay(tmp_path / "late.log", tmp_path / "out", codec, load_calibration())
    assert result.ticks == 51            # the last tick's 4th frame, 1 µs late, needs one more
    status = [line for line in result.ecu_log.read_text().splitlines() if " 200#" in line]
    assert stamp_us(status[-1]) - t0 == 50 * 10_000


def head(capture, ticks: int) -> list[str]:
    """The lines of the capture's first ``ticks`` ticks (:data:`PER_TICK` frames each)."""
    return capture[1].read_text().splitlines(keepends=True)[:PER_TICK * ticks]


def test_a_gap_restarts_the_ecu_as_if_the_rest_were_replayed_alone(capture, codec, tmp_path,
                                                                   capsys):
    lines = head(capture, 60)
    cut = 30 * PER_TICK
    first, rest = lines[:cut], [with_stamp(line, stamp_us(line) + 10 ** 18) for line in lines[cut:]]
    parts = {"a": first, "b": rest, "gap": first + rest}
    for name, text in parts.items():
        (tmp_path / f"{name}.log").write_text("".join(text))
    alone = [replay(tmp_path / f"{name}.log", tmp_path / name, codec, load_calibration())
             for name in ("a", "b")]
    assert main(["replay", str(tmp_path / "gap.log"), "--out", str(tmp_path / "gap")]) == 0
    err = capsys.readouterr().err
    assert f"line {cut + 1}: no frame for 1e+12 s (> 60 s): not ticked through, the ECU restarts at " \
           "(1000000000000.300000)" in err
    assert f"60 ticks, {60 * PER_TICK} frames read from (0.000000); 1 restarts at gaps > 60 s" in err
    joined = (tmp_path / "gap" / "ecu.log").read_text()
    assert joined == alone[0].ecu_log.read_text() + alone[1].ecu_log.read_text()
    assert alone[0].ticks + alone[1].ticks == 60


@pytest.mark.parametrize("extra_us, restarts", [(0, 0), (1, 1)])
def test_a_gap_up_to_the_bound_is_ticked_through(capture, codec, tmp_path, extra_us, restarts):
    lines = head(capture, 60)
    shift = 490_000 + extra_us           # 0.29 s -> 0.79 s: a gap of exactly 0.5 s (+ 1 µs)
    cut = 30 * PER_TICK
    gapped = lines[:cut] + [with_stamp(line, stamp_us(line) + shift) for line in lines[cut:]]
    (tmp_path / "gap.log").write_text("".join(gapped))
    result = replay(tmp_path / "gap.log", tmp_path / "out", codec, load_calibration(),
                    max_gap_s=0.5)
    assert len(result.restarts) == restarts
    assert result.ticks == (109 if not restarts else 60)
    if restarts:
        assert result.restarts == (Restart(f"line {cut + 1}", 0.500001, "(0.790001)"),)


def test_the_default_gap_bound_is_a_minute():
    assert MAX_GAP_S == 60.0 and MAX_BACKWARD_S == 1.0


def test_a_frame_back_within_the_tolerance_is_fed_to_the_pending_tick(capture, codec, tmp_path):
    """Five YrsYawRate frames 0.3 s early: dropped, the input would time out (3 cycles)."""
    lines = head(capture, 50)
    moved = list(lines)
    for k in range(40, 45):
        assert " 110#" in moved[k * PER_TICK + 2]
        moved[k * PER_TICK + 2] = with_stamp(moved[k * PER_TICK + 2], k * 10_000 - 300_000)
    for name, text in (("in-order", lines), ("moved", moved)):
        (tmp_path / f"{name}.log").write_text("".join(text))
    results = [replay(tmp_path / f"{name}.log", tmp_path / name, codec, load_calibration())
               for name in ("in-order", "moved")]
    assert [r.out_of_order for r in results] == [0, 5]
    assert results[1].ecu_log.read_bytes() == results[0].ecu_log.read_bytes()


@pytest.mark.parametrize("back_us, status", [(1_000_000, 0), (1_000_001, 2)])
def test_a_frame_further_back_than_the_tolerance_exits_2(capture, tmp_path, capsys, back_us,
                                                         status):
    lines = head(capture, 20)
    latest = stamp_us(lines[-1])
    log = tmp_path / "back.log"
    log.write_text("".join(lines) + with_stamp(lines[-1], latest - back_us))
    assert main(["replay", str(log), "--out", str(tmp_path / "out")]) == status
    err = capsys.readouterr().err.strip()
    if status:
        assert err.splitlines()[-1] == (
            f"sbw-ecu: error: {log}: line {20 * PER_TICK + 1}: timestamp (-0.810001) is 1.000001 s before an "
            f"earlier "
            f"frame's (more than 1 s)")
    else:
        assert "1 frames out of order" in err


@pytest.mark.parametrize("value", ["nan", "NaN", "inf", "-inf", "Infinity"])
def test_a_non_finite_candump_timestamp_exits_2_naming_line_and_value(capture, tmp_path,
                                                                      capsys, value):
    lines = head(capture, 10)
    lines[57] = with_stamp(lines[57], 0).replace("(0.000000)", f"({value})")
    log = tmp_path / "nan.log"
    log.write_text("".join(lines))
    assert main(["replay", str(log), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and err[0].startswith("sbw-ecu: replay ")
    assert err[1].startswith(f"sbw-ecu: error: {log}: cannot read log: line 58: timestamp "
                             f"'{value}' is not finite")


def test_a_non_finite_timestamp_of_a_python_can_format_exits_2(tmp_path, capsys):
    log = tmp_path / "nan.trc"
    with can.Logger(log) as writer:
        for ts in (0.0, 0.01, math.nan, 0.03):
            writer.on_message_received(can.Message(timestamp=ts, arbitration_id=0x100,
                                                   is_extended_id=False, data=bytes(8)))
    assert main(["replay", str(log), "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.strip().endswith(
        f"{log}: frame 3: timestamp nan is not a finite time")


def test_a_cut_off_last_line_is_counted_and_skipped(capture, codec, tmp_path, capsys):
    lines = head(capture, 10)
    (tmp_path / "whole.log").write_text("".join(lines))
    (tmp_path / "cut.log").write_text("".join(lines) + lines[0][:32])
    whole = replay(tmp_path / "whole.log", tmp_path / "whole", codec, load_calibration())
    assert main(["replay", str(tmp_path / "cut.log"), "--out", str(tmp_path / "cut")]) == 0
    assert "0 restarts at gaps > 60 s, 0 frames out of order, 1 truncated lines" in \
        capsys.readouterr().err
    assert (tmp_path / "cut" / "ecu.log").read_bytes() == whole.ecu_log.read_bytes()


def test_a_garbage_line_exits_2_naming_it(capture, tmp_path, capsys):
    lines = head(capture, 10)
    lines.insert(41, "(0.030000) vcan0 100#7B000500F2FF00ZZ R\n")
    log = tmp_path / "garbage.log"
    log.write_text("".join(lines))
    assert main(["replay", str(log), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"sbw-ecu: error: {log}: cannot read log: line 42: data ")
    assert "7B000500F2FF00ZZ" in err


def test_error_extended_fd_and_remote_frames_reach_the_ecu(capture, codec, tmp_path):
    lines = head(capture, 10)
    stamp = lines[-1].split()[0]
    odd = ["20000004#0004000000000000", "12345678#00", "100##1" + "00" * 8, "101#R8"]
    (tmp_path / "odd.log").write_text("".join(lines) + "".join(f"{stamp} vcan0 {frame}\n"
                                                               for frame in odd))
    result = replay(tmp_path / "odd.log", tmp_path / "out", codec, load_calibration())
    last = {}
    for line in result.ecu_log.read_text().splitlines():
        ident, data = line.split()[2].split("#")
        last[ident] = bytes.fromhex(data)
    health = dict(zip(codec["EcuHealth"].names, codec["EcuHealth"].decode(last["210"])))
    errors = dict(zip(codec["EcuRxErrors"].names, codec["EcuRxErrors"].decode(last["211"])))
    assert health["RxErrorFrames"] == 1
    assert (errors["RxUnknownIds"], errors["RxBadDlc"]) == (1, 2)


def test_a_period_of_no_whole_nanoseconds_is_refused(capture, codec, tmp_path):
    calibration = load_calibration().with_period(0.0100000004)
    with pytest.raises(ConfigError, match=r"period 0.0100000004 s is not a whole number of "
                                          r"nanoseconds"):
        replay(capture[1], tmp_path, codec, calibration)


def test_a_binary_log_exits_2_naming_line_1(tmp_path, capsys):
    log = tmp_path / "binary.log"
    log.write_bytes(b"\x00\xff\xfe\x80 not text\n")
    assert main(["replay", str(log), "--out", str(tmp_path / "out")]) == 2
    assert f"{log}: cannot read log: line 1: " in capsys.readouterr().err.strip().splitlines()[-1]


def test_an_empty_log_replays_nothing(tmp_path, capsys):
    log = tmp_path / "empty.log"
    log.write_text("\n")
    assert main(["replay", str(log), "--out", str(tmp_path / "out")]) == 0
    assert "0 ticks, 0 frames read from -;" in capsys.readouterr().err
    assert (tmp_path / "out" / "ecu.log").read_text() == ""
