"""kill -9 of ``sbw-ecu`` on vcan0 while its fault memory changes, then a restart: the NVM file
always holds a whole committed image and the next start goes on from it (the VM counterpart of
tests/integration/test_uds_crash.py, with the real processes and the kernel's CAN)::

    python -m tests.system.flaky_plant vcan0          # input messages dropped in rotation
    sbw-ecu -i socketcan -c vcan0 --nvm <share>/crash-nvm.bin --nvm-min-interval 0   # x 3, kill -9
    sbw-ecu ... --duration 2                          # the clean restart

The flaky plant (tests/flakyplant.py) makes the ECU's timeout DTCs fail and pass every 80 ms;
with ``--nvm-min-interval 0`` every status change is written, so each SIGKILL lands in a burst
of writes.  Each kill comes after at least three rewrites of the file seen from the host.
"""

from __future__ import annotations

from ecu.uds.dtc import DTC_TABLE, DtcKind
from ecu.uds.nvm import decode
from tests.system.helpers import STARTUP_TIMEOUT_S, Product
from tests.vm import wait_for

TIMEOUT_DTCS = [d.number for d in DTC_TABLE if d.kind is DtcKind.TIMEOUT]
KILLS = 3
REWRITES_BEFORE_KILL = 3
REWRITE_TIMEOUT_S = 180.0


def _occurrences(data: bytes) -> dict[int, int]:
    """Occurrence counters of the timeout DTCs in an image (decoding checks its checksum)."""
    return {record.number: record.occurrences for record in decode(data).dtcs if record.number in TIMEOUT_DTCS}


def test_kill_9_of_the_ecu_during_status_changes_then_restart_keeps_the_memory(vcan_guest, vcan_report):
    vm = vcan_guest
    share = vm.shared_dir
    nvm = share / "crash-nvm.bin"
    ecu_argv = ["sbw-ecu", "-i", "socketcan", "-c", "vcan0", "--nvm", str(nvm), "--nvm-min-interval", "0"]
    plant = Product(vm, ["python", "-m", "tests.system.flaky_plant", "vcan0"], "flaky-plant")
    plant.wait_running(STARTUP_TIMEOUT_S)
    previous = dict.fromkeys(TIMEOUT_DTCS, 0)
    seen_counts = []
    for kill in range(KILLS):
        start = nvm.read_bytes() if nvm.exists() else b""
        ecu = Product(vm, ecu_argv, f"crash-ecu-{kill}")
        seen: set[bytes] = set()
        try:
            ecu.wait_running(STARTUP_TIMEOUT_S)

            def rewritten(start=start, seen=seen, ecu=ecu) -> bool:
                if nvm.exists():
                    data = nvm.read_bytes()
                    if data != start:
                        seen.add(data)
                return len(seen) >= REWRITES_BEFORE_KILL or not ecu.alive()
            wait_for(rewritten, REWRITE_TIMEOUT_S, what=f"{REWRITES_BEFORE_KILL} rewrites of the fault memory",
                     details=ecu.tail)
            assert ecu.alive(), ecu.tail()
        finally:
            ecu.proc.kill()                       # SIGKILL: no clean-up of any kind
            ecu.proc.wait(60.0)
        seen_counts.append(len(seen))
        occurrences = _occurrences(nvm.read_bytes())   # a whole image: decodes, checksum good
        assert all(occurrences[n] >= previous[n] for n in TIMEOUT_DTCS), (occurrences, previous)
        assert sum(occurrences.values()) > sum(previous.values()), (occurrences, previous)
        previous = occurrences
    final = Product(vm, [*ecu_argv, "--duration", "2.0"], "crash-ecu-final")
    assert final.proc.wait(STARTUP_TIMEOUT_S) == 0, final.tail()
    text = final.stderr()
    assert "refused" not in text and "fault memory" not in text, text
    assert not list(share.glob("crash-nvm.bin.bad*"))
    occurrences = _occurrences(nvm.read_bytes())
    assert all(occurrences[n] >= previous[n] for n in TIMEOUT_DTCS), (occurrences, previous)
    assert plant.alive(), plant.tail()
    vcan_report("uds kill -9", f"{KILLS} SIGKILLs of sbw-ecu after {seen_counts} rewrites seen each; the "
                               f"restart read the last image (timeout-DTC occurrences {sum(previous.values())} "
                               f"-> {sum(occurrences.values())}), nothing refused or kept aside")
