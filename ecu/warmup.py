"""``python -m ecu.warmup``: compile (or load) the ECU's numba kernels once, and say how long it took.

The install and test commands run it right after ``pip install``, so the first ``sbw-ecu`` does
not spend its start compiling.  Numba writes the machine code next to the sources
(``__pycache__``) or under ``NUMBA_CACHE_DIR``; a later run loads it in milliseconds.
"""

from __future__ import annotations

import sys
import time

from ecu.calibration import load_calibration
from ecu.fdi.core import EcuCore


def main() -> int:
    """Build the FDI core once (numba compiles and caches its kernels); return 0."""
    start = time.perf_counter()
    EcuCore(load_calibration())
    print(f"sbw-ecu: FDI kernels ready in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
