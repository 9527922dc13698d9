"""``python -I -S at_phase.py PERIOD PHASE CMD...``: exec CMD at a phase of the wall clock.

Waits (``CLOCK_REALTIME``, the base of candump's timestamps) until the first instant ``t`` at
least :data:`MARGIN_S` from now with ``t = PHASE + n * PERIOD``, prints ``due=<t>`` on stdout and ``execvp``s CMD.  The
canplayer test starts the playback with it so that the played bursts reach the ECU away from
the instant its tick drains the socket (standard library only: it runs in the guest).
"""

from __future__ import annotations

import math
import os
import sys
import time

MARGIN_S = 1.0
SPIN_S = 0.002


def main(argv: list[str]) -> int:
    if len(argv) < 3:
        print(__doc__.splitlines()[0], file=sys.stderr)
        return 2
    period, phase, command = float(argv[0]), float(argv[1]), argv[2:]
    now = time.time()
    due = phase + math.ceil((now + MARGIN_S - phase) / period) * period
    if due - now > SPIN_S:
        time.sleep(due - now - SPIN_S)
    while time.time() < due:
        pass
    print(f"due={due:.6f}", flush=True)     # the instant, for the caller's calibration
    os.execvp(command[0], command)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
