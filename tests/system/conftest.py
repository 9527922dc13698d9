"""System tier: real SocketCAN (vcan0) inside a QEMU VM, see ``tests/vm``.

Fixtures
--------
vcan_vm : session scope
    A booted :class:`tests.vm.VcanVirtualMachine`. The guest's root is the
    host's ``/`` (read-only), so the venv's console scripts (``sbw-ecu``,
    ``sbw-plant``), ``candump``/``cansend`` and ``ip`` run there with the
    repository as working directory; ``vcan_vm.shared_dir`` is writable and has
    the same path on host and guest (put capture files there). Booted once per
    session, powered off at the end.
vcan_guest : function scope
    The same VM; at teardown every background process the test spawned and
    left running is SIGKILLed and ``vcan0`` is set UP again, so one test
    cannot disturb the next.

vcan_report : session scope
    ``report(topic, text)``: measured numbers (cycle times, delays, counts) printed in the
    terminal summary under "vcan measurements".

Every test using these fixtures gets the ``vcan`` marker (``pytest -m vcan``).

Never skipped silently
----------------------
When QEMU, busybox or the kernel cannot be had, the tests FAIL (error at
setup) with a message naming what failed; run
``tests/vm/install-system-deps.sh`` as root to install the Debian packages.
The only opt-out is explicit: ``SBW_SKIP_VCAN=1`` in the environment skips
them with the reason "SBW_SKIP_VCAN=1 set by the user". CI never sets it.
Other values than ``1``, ``0`` or empty are rejected.

``SBW_VCAN_KEEP_RUN_DIR=1`` keeps the VM's run directory (console log, shared
files) after the session, for debugging.

The guest clock
---------------
By default the VM has one vCPU with an instruction-counted clock (:class:`tests.vm.QemuConfig`
``icount_shift=0``: 1 ns per guest instruction, a 1000 MIPS CPU, about a third of this host's
native speed): guest time advances with the work the guest does, so the programs' timing is
that of a 1000 MIPS machine whatever the host's load -- the tier is reproducible on a shared
2-core CI host.  ``SBW_VCAN_ICOUNT=N`` sets another shift (2**N ns per instruction: N=1 a
500 MIPS CPU, to show the margin).  ``SBW_VCAN_ICOUNT=realtime`` runs multi-threaded TCG in real
time instead (2 vCPUs, one host thread each): the guest loses every moment the host does not
run a vCPU thread and TCG executes ~20x slower than the host, so there sbw-ecu skipped ~66 %
and sbw-plant ~39 % of their 10 ms slots (measured on a quiet host with the compiled kernels).

Warm-up
-------
Before the first test: the numba cache of the guest (``~/.cache/sbw-vcan-vm/guest/numba``,
shared writable into the VM) is filled on the host (:func:`tests.vm.warmup.host_prewarm`,
native compile for the ``generic`` CPU the guest asks for), then the guest runs
``python -m tests.vm.warmup --product`` (imports the product, builds and steps the ECU core and
the plant, so their kernels are loaded once).  Both are timed in "vcan measurements"; a failed
warm-up is reported there and does not stop the session (the tests that need the product fail
on their own).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import pytest

_REPO = Path(__file__).resolve().parents[2]
if str(_REPO) not in sys.path:
    sys.path.insert(0, str(_REPO))

import tests.vm as _vm_pkg  # noqa: E402
from tests.vm import QemuConfig, VcanVirtualMachine, VmError  # noqa: E402
from tests.vm import warmup as _warmup  # noqa: E402
from tests.vm.image import guest_cache_dir  # noqa: E402

if Path(_vm_pkg.__file__).resolve().parent != _REPO / "tests" / "vm":
    raise ImportError(f"`tests.vm` resolved to {_vm_pkg.__file__}, not {_REPO}/tests/vm: "
                      "another top-level package named `tests` shadows the repository's")

SKIP_VARIABLE = "SBW_SKIP_VCAN"
ICOUNT_VARIABLE = "SBW_VCAN_ICOUNT"
#: 1 ns per guest instruction: a 1000 MIPS guest CPU.
DEFAULT_ICOUNT_SHIFT = 0
WARMUP_TIMEOUT_S = 1800.0
SKIP_REASON = "SBW_SKIP_VCAN=1 set by the user"
_STATS_KEY = pytest.StashKey[dict]()
_REPORT_KEY = pytest.StashKey[list]()


def _skip_requested() -> bool:
    value = os.environ.get(SKIP_VARIABLE, "")
    if value in ("", "0"):
        return False
    if value == "1":
        return True
    pytest.fail(f"{SKIP_VARIABLE}={value!r} is not understood: only {SKIP_VARIABLE}=1 skips "
                "the vcan VM tests (unset it or set 0 to run them)", pytrace=False)


def vm_config() -> QemuConfig:
    """The VM of the session: icount (default shift 0), or real-time MTTCG on request."""
    value = os.environ.get(ICOUNT_VARIABLE, "")
    if value == "realtime":
        return QemuConfig()
    try:
        shift = DEFAULT_ICOUNT_SHIFT if value == "" else int(value)
    except ValueError:
        shift = -1
    if not 0 <= shift <= 10:
        pytest.fail(f"{ICOUNT_VARIABLE}={value!r}: give the icount shift 0..10 (guest "
                    "instructions take 2**N ns; default 0) or 'realtime' for real-time MTTCG",
                    pytrace=False)
    return QemuConfig(cpus=1, icount_shift=shift)


def _warm_up(vm: VcanVirtualMachine, report) -> None:
    """Host pre-compile, then the guest warm-up; timings (or the failure) into the report."""
    start = time.monotonic()
    try:
        host = _warmup.host_prewarm(vm.cache_dir or guest_cache_dir())
        report("warm-up host", f"{_warmup.summary(host)} (wall {time.monotonic() - start:.1f} s, "
               f"load {os.getloadavg()[0]:.2f})")
    except (RuntimeError, OSError, ValueError) as exc:
        report("warm-up host", f"FAILED: {exc}")
    start = time.monotonic()
    try:
        result = vm.run(["python", "-m", "tests.vm.warmup", "--product"],
                        timeout=WARMUP_TIMEOUT_S)
        if result.returncode != 0:
            raise RuntimeError(f"exited {result.returncode}: {result.stderr[-3000:]}")
        guest = _warmup.parse(result.stdout)
        report("warm-up guest", f"{_warmup.summary(guest)} (host wall "
               f"{time.monotonic() - start:.1f} s, load {os.getloadavg()[0]:.2f})")
    except (VmError, RuntimeError, ValueError) as exc:
        report("warm-up guest", f"FAILED: {exc}")


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test that uses the VM with ``vcan`` (before ``-m`` selects)."""
    for item in items:
        if {"vcan_vm", "vcan_guest"} & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.vcan)


@pytest.fixture(scope="session")
def vcan_vm(request: pytest.FixtureRequest, vcan_report):
    """Session-wide VM with vcan0 UP, warmed up (see the module docstring)."""
    if _skip_requested():
        pytest.skip(SKIP_REASON)
    config = vm_config()
    capture = request.config.pluginmanager.getplugin("capturemanager")

    def log(message: str) -> None:
        if capture is None:  # -p no:capture
            print(f"\nsbw-vcan-vm: {message}", flush=True)
            return
        with capture.global_and_fixture_disabled():
            print(f"\nsbw-vcan-vm: {message}", flush=True)

    vm = VcanVirtualMachine(cwd=request.config.rootpath, log=log, config=config,
                            keep_run_dir=os.environ.get("SBW_VCAN_KEEP_RUN_DIR") == "1")
    try:
        vm.boot()
    except VmError as exc:
        vm.close()
        pytest.fail(f"the vcan VM could not be started: {type(exc).__name__}: {exc}\n"
                    f"(these tests are never skipped silently; {SKIP_VARIABLE}=1 opts out "
                    "explicitly)", pytrace=False)
    request.config.stash[_STATS_KEY] = {
        "image": vm.image, "boot": vm.boot_seconds, "hello": vm.hello,
        "config": config.describe(), "threads": vm.qemu_thread_names()}
    _warm_up(vm, vcan_report)
    yield vm
    vm.close()


@pytest.fixture
def vcan_guest(vcan_vm: VcanVirtualMachine):
    """The session VM, cleaned after the test (leftover processes killed, vcan0 UP)."""
    already = {p.handle for p in vcan_vm.background_processes()}
    yield vcan_vm
    if not vcan_vm.alive:
        pytest.fail(f"the vcan VM died during the test:\n{vcan_vm.console_tail()}",
                    pytrace=False)
    for proc in vcan_vm.background_processes():
        if proc.handle not in already and proc.poll() is None:
            proc.kill()
            proc.wait(10.0)
    vcan_vm.run(["ip", "link", "set", "vcan0", "up"], timeout=30.0, check=True)


@pytest.fixture(scope="session")
def vcan_report(request: pytest.FixtureRequest):
    """``report(topic, text)``: a measured number (cycle time, delay, count) printed in the
    terminal summary under "vcan measurements", so every run states what it saw."""
    lines = request.config.stash.setdefault(_REPORT_KEY, [])

    def report(topic: str, text: str) -> None:
        lines.append(f"{topic}: {text}")

    return report


def pytest_terminal_summary(terminalreporter, exitstatus, config: pytest.Config) -> None:
    """Report VM timings (image, boot) and the measurements of the tests at the end."""
    lines = config.stash.get(_REPORT_KEY, None)
    if lines:
        terminalreporter.write_sep("-", "vcan measurements")
        for line in lines:
            terminalreporter.write_line(line)
    stats = config.stash.get(_STATS_KEY, None)
    if not stats:
        return
    image = stats["image"]
    terminalreporter.write_sep("-", "vcan VM")
    terminalreporter.write_line(
        f"kernel {image.release} ({'built' if image.built else 'cached'} in "
        f"{image.seconds:.1f} s, {image.kernel.name}), boot {stats['boot']:.1f} s, "
        f"guest python {stats['hello'].get('python')}")
    terminalreporter.write_line(f"{stats['config']}; QEMU threads: "
                                f"{', '.join(stats['threads'])}")
