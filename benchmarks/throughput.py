"""Replay throughput: observer steps per second of :func:`ecu.replay.replay` over a long bus log.

The log is made by :func:`sbwsim.buslockstep.run_bus_lockstep` (``no-fault-60s`` cut to
``seconds``, 10 ms, plant truth on), then replayed through a fresh ECU.  ``replay`` designs its
own :class:`ecu.core.EcuCore` (noise floor included); that construction is timed separately
and subtracted, so the rate is of the ticks alone (each tick: drain, E2E, one observer step and
the whole hypothesis bank, encode, write the frames to ``ecu.log``).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from benchmarks.timing import Target
from ecu.calibration import load_calibration
from ecu.core import EcuCore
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
    started = time.perf_counter()
    EcuCore(calibration)
    design_s = time.perf_counter() - started
    started = time.perf_counter()
    outcome = replay(log_dir / BUS_LOG, Path(work_dir) / "replay-out", codec, calibration)
    elapsed = time.perf_counter() - started
    ticking = max(elapsed - design_s, 1e-9)
    rate = outcome.ticks / ticking
    row = {"name": "replay throughput (ecu.replay)", "unit": "steps/s", "median": None, "p99": None,
           "steps_per_s": rate, "frames_per_s": outcome.frames_read / ticking, "ticks": outcome.ticks,
           "frames": outcome.frames_read, "replay_s": elapsed, "design_s": design_s,
           "baseline": None, "target": REPLAY_TARGET.describe(),
           "verdict": REPLAY_TARGET.verdict(rate),
           "note": f"{seconds:g} s log at {period_s * 1000:g} ms; core design ({design_s:.2f} s) subtracted"}
    return [row]
