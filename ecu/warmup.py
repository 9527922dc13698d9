"""``python -m ecu.warmup``: compile (or load) the ECU's numba kernels once, and say how long it took.

The install and test commands run it right after ``pip install``, so the first ``sbw-ecu`` does
not spend its start compiling.  Numba writes the machine code next to the sources
(``__pycache__``) or under ``NUMBA_CACHE_DIR``; a later run loads it in milliseconds.
"""

from __future__ import annotations

import argparse
import sys
import time

from ecu.calibration import load_calibration
from ecu.fdi.core import EcuCore
from sbwbus.shell import OneLineArgumentParser, run_main

PROG = "python -m ecu.warmup"


def build_parser() -> OneLineArgumentParser:
    """Return the ``python -m ecu.warmup`` argument parser (no flags but ``--help``)."""
    return OneLineArgumentParser(prog=PROG, description="Compile (or load) the ECU's numba kernels once.")


def main(argv: list[str] | None = None) -> int:
    """Build the FDI core once (numba compiles and caches its kernels); return 0."""
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    start = time.perf_counter()
    EcuCore(load_calibration())
    print(f"sbw-ecu: FDI kernels ready in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
