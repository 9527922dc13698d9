"""Every interface python-can lists, through the real ``sbw-ecu`` and ``sbw-plant`` processes.

On this machine (no CAN drivers, no adapters, no CAN in the kernel) every interface but
``virtual`` fails to open, each in its own way: python-can passes on whatever the driver raises
(``NameError`` from kvaser without canlib, ``TypeError`` from socketcand without a host,
``ImportError``, ``OSError``, ``CanInterfaceNotImplementedError`` ...).  Each must end in exit 3
with one line ``prog: error: cannot open CAN bus interface=NAME channel=...: <its message>``,
never a traceback; every other line on stderr is one of the CLI's own ``prog: ...`` lines.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import can
import pytest

ROOT = Path(__file__).resolve().parents[2]
INTERFACES = sorted(can.VALID_INTERFACES)
#: Opens anywhere: the CLI runs for --duration and stops cleanly.
OPENS_HERE = frozenset({"virtual"})
#: Never started by a test.  udp_multicast does not fail here: it opens, joins an IP multicast
#: group on the host's network and sends every frame there; a test must not put frames on a
#: network.  Its open path is the same open_bus as everyone's (tests/component/test_app_bus.py).
NOT_STARTED = {"udp_multicast": "opens here and would send frames to the host's network"}
#: A channel that cannot exist, so that socketcan fails even where the kernel has CAN.
CHANNEL = {"socketcan": "sbwnone0"}
CLIS = {"sbw-ecu": ("ecu.cli", ["--no-table-cache"]),
        "sbw-plant": ("plant.cli", ["--scenario", "paper-fig8"])}


@pytest.fixture(scope="module")
def closed_port():
    """A local TCP port that refuses connections: bound, never listening (so nobody takes it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        yield sock.getsockname()[1]


def run_cli(prog: str, interface: str, extra: list[str], tmp_path: Path
            ) -> subprocess.CompletedProcess:
    module, own = CLIS[prog]
    env = {key: value for key, value in os.environ.items() if not key.startswith("CAN_")}
    env["HOME"] = str(tmp_path)            # no ~/can.conf of the host
    args = [sys.executable, "-m", module, "-i", interface, "-c", CHANNEL.get(interface, "0"),
            *extra, "--duration", "0.05", *own]
    return subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=90)


@pytest.mark.parametrize("prog", sorted(CLIS))
@pytest.mark.parametrize("interface", INTERFACES)
def test_every_interface_opens_or_exits_3_with_one_line(prog, interface, closed_port, tmp_path):
    if interface in NOT_STARTED:
        pytest.skip(f"{interface}: not started by a test: {NOT_STARTED[interface]}")
    # socketcand: a local port that refuses (python-can retries it for 10 s, then gives up)
    extra = (["--bus-kwargs", "host=127.0.0.1", f"port={closed_port}"]
             if interface == "socketcand" else [])
    done = run_cli(prog, interface, extra, tmp_path)
    lines = done.stderr.splitlines()
    assert "Traceback" not in done.stderr, done.stderr
    assert lines and all(line.startswith(f"{prog}: ") for line in lines), done.stderr
    if interface in OPENS_HERE:
        assert done.returncode == 0, done.stderr
        assert lines[-1].startswith(f"{prog}: stopped: ")
        return
    assert done.returncode == 3, done.stderr
    errors = [line for line in lines if line.startswith(f"{prog}: error: ")]
    assert errors == [lines[-1]], done.stderr
    head = f"{prog}: error: cannot open CAN bus interface={interface} channel="
    assert lines[-1].startswith(head), lines[-1]
    assert lines[-1].split(": ", 3)[3].strip(), lines[-1]       # the interface's own message


@pytest.mark.parametrize("prog", sorted(CLIS))
def test_socketcand_without_a_host_is_exit_3_not_a_type_error_traceback(prog, tmp_path):
    done = run_cli(prog, "socketcand", [], tmp_path)
    assert done.returncode == 3, done.stderr
    assert done.stderr.splitlines()[-1].startswith(
        f"{prog}: error: cannot open CAN bus interface=socketcand channel=0: TypeError: ")
    assert "Traceback" not in done.stderr


def test_not_started_interfaces_are_still_python_can_interfaces():
    """The exclusion list names real interfaces only (an interface renamed upstream shows)."""
    assert set(NOT_STARTED) <= can.VALID_INTERFACES
