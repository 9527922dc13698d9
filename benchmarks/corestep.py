"""``python -m benchmarks.corestep [ROUNDS]``: the ``EcuCore.step`` row of the speed table, alone.

The same measurement as :func:`benchmarks.speed.bench_core` (paper-fig9-11, seed 1, 10 ms, every
step after the 3 s settling, each call timed on its own) repeated ``ROUNDS`` times (default 3) on
fresh deep copies of one core, with the start-up heap frozen as in the real-time loops; prints one
JSON line with the median of each round, the source directory of :mod:`ecu` and the load average.

Made for A/B comparisons in one sitting on a shared machine: run this file as a script against
another checkout (``PYTHONPATH=/path/to/other python benchmarks/corestep.py``: ``ecu`` and the
recording come from that checkout) and alternate it with this one's runs.
"""

from __future__ import annotations

from sbwbus.blas import limit_threads

limit_threads()  # before numpy: one BLAS thread (see sbwbus.blas)

import argparse
import copy
import gc
import json
import os
import time
from pathlib import Path

import numpy as np

import ecu.fdi.core
from benchmarks.recording import record_plant
from benchmarks.speed import STREAM_SCENARIO, _inputs
from ecu.calibration import load_calibration
from ecu.fdi.core import EcuCore
from sbwbus.shell import OneLineArgumentParser, positive_int, run_main

PROG = "python -m benchmarks.corestep"


def build_parser() -> OneLineArgumentParser:
    parser = OneLineArgumentParser(prog=PROG, description="The EcuCore.step row of the speed table, alone.")
    parser.add_argument("rounds", metavar="ROUNDS", type=positive_int, nargs="?", default=3,
                        help="rounds on fresh copies of one core (default 3)")
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_main(PROG, build_parser, _main, argv)


def _main(namespace: argparse.Namespace, argv: list[str]) -> int:
    rounds = namespace.rounds
    run = record_plant(STREAM_SCENARIO, 0.01, 1)
    template = EcuCore(load_calibration())
    inputs = _inputs(run)
    settle = int(round(3.0 / run.period_s))
    clock = time.perf_counter_ns
    medians = []
    gc.collect()
    gc.freeze()
    for _ in range(rounds):
        core = copy.deepcopy(template)
        for args in inputs[:settle]:
            core.step(*args)
        samples = np.empty(len(inputs) - settle)
        for k, args in enumerate(inputs[settle:]):
            start = clock()
            core.step(*args)
            samples[k] = clock() - start
        medians.append(float(np.median(samples)) / 1e3)
    print(json.dumps({"ecu": str(Path(ecu.fdi.core.__file__).parents[1]), "scenario": STREAM_SCENARIO,
                      "median_us": [round(m, 1) for m in medians], "best_median_us": round(min(medians), 1),
                      "load_average": [round(x, 2) for x in os.getloadavg()]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
