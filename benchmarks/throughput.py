"""Replay throughput: observer steps per second of :func:`ecu.replay.replay` over a long bus log.

The log is made by :func:`sbwsim.buslockstep.run_bus_lockstep` (``no-fault-60s`` cut to
``seconds``, 10 ms, plant truth on), then replayed through a fresh ECU.  ``replay`` designs its
own :class:`ecu.core.EcuCore` (noise floor included) and scores the run; to time the ticks alone
the replay is run twice, on the whole log and on its first 10 %, and the rate is the
difference: ``(ticks_long - ticks_short) / (time_long - time_short)`` (each tick: drain, E2E,
one observer step and the whole hypothesis bank, encode, write the frames to ``ecu.log``).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from benchmarks.timing import Target
from ecu.calibration import load_calibration
from ecu.replay import replay
from plant.scenario import load_scenario
from sbwbus.codec import Codec
from sbwsim.buslockstep import BUS_LOG, run_bus_lockstep

REPLAY_TARGET = Target("steps_per_s", ">=", 200_000.0, "steps/s")
SCENARIO = "no-fault-60s"


def bench_replay(codec: Codec, work_dir: Path, seconds: float, period_s: float = 0.01) -> list[dict]:
    """Generate a ``seconds`` log, replay it, report steps/s (ticks / (replay time - design time))."""
    scenario = dataclasses.replace(load_scenario(SCENARIO), duration_s=float(seconds))
    log_dir = Path(work_dir) / "replay-log"
    run_bus_lockstep(scenario, period_s, out_dir=log_dir, seed=1, truth=True)
    calibration = load_calibration().with_period(period_s)
    full = log_dir / BUS_LOG
    lines = full.read_text(encoding="ascii").splitlines(keepends=True)
    short = log_dir / "short.log"
    short.write_text("".join(lines[: max(1, len(lines) // 10)]), encoding="ascii")
    timings = []
    for source in (short, full):
        started = time.perf_counter()
        outcome = replay(source, Path(work_dir) / f"replay-{source.stem}", codec, calibration)
        timings.append((outcome, time.perf_counter() - started))
    (short_out, short_s), (long_out, long_s) = timings
    ticks = long_out.ticks - short_out.ticks
    ticking = max(long_s - short_s, 1e-9)
    rate = ticks / ticking
    row = {"name": "replay throughput (ecu.replay)", "unit": "steps/s", "median": None, "p99": None,
           "steps_per_s": rate, "frames_per_s": (long_out.frames_read - short_out.frames_read) / ticking,
           "ticks": long_out.ticks, "frames": long_out.frames_read, "replay_s": long_s, "short_replay_s": short_s,
           "baseline": None, "target": REPLAY_TARGET.describe(), "verdict": REPLAY_TARGET.verdict(rate),
           "note": f"{seconds:g} s log at {period_s * 1000:g} ms, {long_s:.2f} s incl. design; "
                   f"rate from the difference to its first 10 %"}
    return [row]
