"""Replay I/O: the candump reader against python-can's, and the replay's end-to-end step rate.

``python -m benchmarks.replayio [--seconds S] [--repeat N]`` records a bus-lockstep log
(``no-fault-60s`` cut to ``S`` s, 10 ms, truth on, seed 1) and writes two more copies of it:
shifted to epoch time (``+1712345678.987654`` s) with a seeded 0–5 µs jitter plus 13 µs per
frame within each tick (every stamp distinct, as in a real capture), and that copy as ``.asc``.
Then, in process CPU time (``time.process_time``: single-threaded work, not counting other
processes on a shared machine), best of ``N``:

- reader µs per line: :func:`sbwbus.candumplog.iter_frames` alone, with a ``can.Message`` made
  of every frame, and ``can.LogReader`` (``CanutilsLogReader``) on the same file;
- replay steps/s of :func:`ecu.replay.replay` over the epoch ``.log`` and its ``.asc`` copy:
  ``(ticks_long - ticks_short) / (cpu_long - cpu_short)`` with the first 10 % as the short
  log, which leaves the ECU core's one-off design out (as :mod:`benchmarks.throughput`).

Prints one table; nothing is written outside a temporary directory.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import random
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import can

from ecu.calibration import load_calibration
from ecu.replay import replay
from plant.scenario import load_scenario
from sbwbus.candumplog import iter_frames
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.shell import OneLineArgumentParser, positive_int, positive_seconds, run_main
from sbwsim.buslockstep import BUS_LOG, run_bus_lockstep

PROG = "python -m benchmarks.replayio"
SCENARIO = "no-fault-60s"
EPOCH_OFFSET_S = 1712345678.987654
PERIOD_S = 0.01


def record(work: Path, seconds: float) -> dict[str, Path]:
    """The lockstep log, its jittered epoch copy and that copy as ``.asc``."""
    scenario = dataclasses.replace(load_scenario(SCENARIO), duration_s=float(seconds))
    run_bus_lockstep(scenario, PERIOD_S, out_dir=work, seed=1, truth=True)
    rng = random.Random(1)
    epoch = work / "epoch.log"
    with can.LogReader(work / BUS_LOG) as reader, can.Logger(epoch) as writer, \
            can.Logger(work / "epoch.asc") as asc:
        previous, within = None, 0
        for message in reader:
            within = within + 1 if message.timestamp == previous else 0
            previous = message.timestamp
            moved = copy.copy(message)
            moved.timestamp = message.timestamp + EPOCH_OFFSET_S + (13 * within
                                                                    + rng.randrange(6)) * 1e-6
            writer.on_message_received(moved)
            asc.on_message_received(moved)
    return {"lockstep.log": work / BUS_LOG, "epoch.log": epoch, "epoch.asc": work / "epoch.asc"}


def best_cpu(run: Callable[[], object], repeat: int) -> float:
    """The least process CPU time of ``repeat`` calls [s]."""
    times = []
    for _ in range(repeat):
        start = time.process_time()
        run()
        times.append(time.process_time() - start)
    return min(times)


def _ours(path: Path) -> None:
    with open(path, encoding="utf-8", errors="replace") as stream:
        for _ in iter_frames(stream, require_eol=True):
            pass


def _ours_messages(path: Path) -> None:
    with open(path, encoding="utf-8", errors="replace") as stream:
        for frame in iter_frames(stream, require_eol=True):
            frame.to_message()


def _python_can(path: Path) -> None:
    with can.LogReader(path) as reader:
        for _ in reader:
            pass


def reader_rows(logs: dict[str, Path], repeat: int) -> list[tuple[str, ...]]:
    """µs per line of each reader on each candump log."""
    rows = []
    for name in ("lockstep.log", "epoch.log"):
        path = logs[name]
        lines = sum(1 for _ in open(path, encoding="ascii"))
        per = {label: best_cpu(lambda r=reader, path=path: r(path), repeat) / lines * 1e6
               for label, reader in (("ours", _ours), ("ours+Message", _ours_messages),
                                     ("can.LogReader", _python_can))}
        rows.append((f"reader {name}", f"{lines}", f"{per['ours']:.2f}",
                     f"{per['ours+Message']:.2f}", f"{per['can.LogReader']:.2f}",
                     f"{per['can.LogReader'] / per['ours']:.1f}x"))
    return rows


def replay_rows(logs: dict[str, Path], work: Path) -> list[tuple[str, ...]]:
    """End-to-end replay steps/s (CPU), the core's design excluded by the short/long difference."""
    codec, calibration = load_database(DEFAULT_DBC_PATH), load_calibration()
    replay(logs["lockstep.log"], work / "warm", codec, calibration)      # compile, design, cache
    rows = []
    for name in ("epoch.log", "epoch.asc"):
        full = logs[name]
        short = _first_tenth(full, work)
        runs = []
        for source in (short, full):
            start = time.process_time()
            result = replay(source, work / f"out-{source.name}", codec, calibration)
            runs.append((result, time.process_time() - start))
        (short_result, short_cpu), (long_result, long_cpu) = runs
        ticks = long_result.ticks - short_result.ticks
        frames = long_result.frames_read - short_result.frames_read
        cpu = max(long_cpu - short_cpu, 1e-9)
        rows.append((f"replay {name}", f"{long_result.frames_read}", f"{ticks / cpu:,.0f}",
                     f"{frames / cpu:,.0f}", f"{cpu / ticks * 1e6:.0f}", ""))
    return rows


def _first_tenth(path: Path, work: Path) -> Path:
    """The first 10 % of the frames of ``path``, in the same format."""
    with can.LogReader(path) as reader:
        messages = list(reader)
    short = work / f"short-{path.name}"
    if path.suffix == ".log":
        lines = path.read_text(encoding="ascii").splitlines(keepends=True)
        short.write_text("".join(lines[: len(lines) // 10]), encoding="ascii")
        return short
    with can.Logger(short) as writer:
        for message in messages[: len(messages) // 10]:
            writer.on_message_received(message)
    return short


def build_parser() -> OneLineArgumentParser:
    parser = OneLineArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=positive_seconds, default=20.0, help="log length [s]")
    parser.add_argument("--repeat", type=positive_int, default=3, help="best of N for the readers")
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    with tempfile.TemporaryDirectory(prefix="replayio-") as tmp:
        work = Path(tmp)
        logs = record(work, args.seconds)
        readers = reader_rows(logs, args.repeat)
        replays = replay_rows(logs, work)
    print("| reader: file | lines | candumplog µs/line | + can.Message µs/line "
          "| can.LogReader µs/line | speed-up |")
    print("|---|---:|---:|---:|---:|---:|")
    for row in readers:
        print("| " + " | ".join(row) + " |")
    print()
    print("| replay: file | frames | steps/s (CPU) | frames/s (CPU) | µs/step | |")
    print("|---|---:|---:|---:|---:|---|")
    for row in replays:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
