"""One BLAS thread per process, set before numpy is imported.

The ECU's and the plant's matrices are 4x4 to 13x13: a multi-threaded BLAS only adds hand-over
cost, and on a loaded 2-core machine its spinning threads made the start-up tables ~9x slower
(11.3 s against 1.3 s measured) and every small ``expm``/``solve`` ~10 ms.  The entry points
call :func:`limit_threads` first; a value the user already exported wins (``setdefault``).
"""

from __future__ import annotations

import os

_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def limit_threads(count: int = 1) -> None:
    """Default every BLAS/OpenMP thread-count variable to ``count`` (no effect once numpy is loaded)."""
    for name in _VARIABLES:
        os.environ.setdefault(name, str(count))
