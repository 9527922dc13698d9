"""kill -9 of a real ``sbw-ecu`` while its fault memory changes, then a restart: the NVM file
always holds a whole committed image, and the next start goes on from it.

The ECU is ``ecu.cli.main`` in a subprocess on python-can's virtual bus with a plant in the same
process that drops its messages in a rotating pattern (``tests/uds_crash_driver.py``): the
timeout DTCs fail and pass every few periods, and with ``--nvm-min-interval 0`` the image is
rewritten about every 80 ms, so a kill lands during writes.
"""

from __future__ import annotations

import os
import subprocess
import sys
import uuid
from pathlib import Path

from ecu.uds.dtc import DTC_TABLE, DtcKind
from ecu.uds.nvm import decode
from tests.vm.polling import wait_for

REPO = Path(__file__).resolve().parents[2]
TIMEOUT_DTCS = [d.number for d in DTC_TABLE if d.kind is DtcKind.TIMEOUT]


def _start(nvm: Path, log: Path, *flags: str) -> subprocess.Popen:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    with open(log, "ab") as stderr:
        return subprocess.Popen([sys.executable, "-m", "tests.uds_crash_driver", f"crash-{uuid.uuid4().hex}",
                                 str(nvm), "--nvm-min-interval", "0", *flags],
                                cwd=REPO, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=stderr)


def _occurrences(data: bytes) -> dict[int, int]:
    return {record.number: record.occurrences for record in decode(data).dtcs}


def test_kill_9_during_status_changes_then_restart_keeps_the_memory(tmp_path):
    nvm, log = tmp_path / "nvm.bin", tmp_path / "ecu.stderr"
    previous = {number: 0 for number in TIMEOUT_DTCS}
    for _ in range(3):
        process = _start(nvm, log)
        try:
            start = nvm.read_bytes() if nvm.exists() else b""
            seen: set[bytes] = set()

            def rewritten(start=start, seen=seen, process=process) -> bool:
                if nvm.exists():
                    data = nvm.read_bytes()
                    if data != start:
                        seen.add(data)
                return len(seen) >= 3 or process.poll() is not None
            wait_for(rewritten, 180.0, what="three rewrites of the fault memory", details=log.read_text)
            assert process.poll() is None, log.read_text()
        finally:
            process.kill()                        # SIGKILL: no clean-up of any kind
            process.wait(timeout=60)
        occurrences = _occurrences(nvm.read_bytes())    # a whole image: decodes, checksum good
        assert all(occurrences[n] >= previous[n] for n in TIMEOUT_DTCS), (occurrences, previous)
        assert sum(occurrences[n] for n in TIMEOUT_DTCS) > sum(previous.values())
        previous = {n: occurrences[n] for n in TIMEOUT_DTCS}
    before = log.read_text()
    final = _start(nvm, log, "--duration", "1.0")
    assert final.wait(timeout=180) == 0, log.read_text()
    text = log.read_text()[len(before):]
    assert "refused" not in text and "fault memory" not in text, text
    assert not list(tmp_path.glob("nvm.bin.bad*"))
    occurrences = _occurrences(nvm.read_bytes())
    assert all(occurrences[n] >= previous[n] for n in TIMEOUT_DTCS), (occurrences, previous)
