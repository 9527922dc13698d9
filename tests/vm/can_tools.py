"""CAN helpers for tests running in the vcan VM: readiness of listeners, candump logs.

A listener (``candump``, a python-can bus) only sees frames sent after its
socket is bound; :func:`start_candump` therefore waits until the kernel has
registered the new receiver on the interface before returning.
"""

from __future__ import annotations

import os
from pathlib import Path

import can

from .machine import VcanVirtualMachine
from .polling import wait_for
from .process import GuestProcess

_RCVLISTS = ("all", "fil", "inv", "sff", "eff", "err")


def can_receivers(vm: VcanVirtualMachine, interface: str = "vcan0") -> int:
    """Number of CAN receivers registered on *interface* (``/proc/net/can/rcvlist_*``)."""
    count = 0
    for name in _RCVLISTS:
        text = vm.read_guest_file(f"/proc/net/can/rcvlist_{name}")
        count += sum(1 for line in text.splitlines()
                     if line.split()[:1] == [interface])
    return count


def wait_for_can_receivers(vm: VcanVirtualMachine, at_least: int, interface: str = "vcan0",
                           timeout: float = 30.0) -> int:
    """Wait until *interface* has at least *at_least* receivers; return the count."""
    return wait_for(lambda: (n := can_receivers(vm, interface)) >= at_least and n,
                    timeout, what=f"{at_least} CAN receiver(s) on {interface}",
                    details=lambda: f"receivers now: {can_receivers(vm, interface)}")


def start_candump(vm: VcanVirtualMachine, log_path: str | os.PathLike,
                  interface: str = "vcan0", *, extra_args: tuple[str, ...] = (),
                  timeout: float = 30.0) -> GuestProcess:
    """Run ``candump -L <interface> > log_path`` in the background, once listening.

    Parameters
    ----------
    vm : VcanVirtualMachine
    log_path : path
        Inside ``vm.shared_dir`` so the host can read it.
    interface : str
    extra_args : tuple of str
        More candump options (before the interface).
    timeout : float
        Bound on the wait for candump's socket to be registered.

    Returns
    -------
    GuestProcess
        Stop it with ``.terminate()`` + ``.wait()`` (candump exits 0 on SIGTERM).
    """
    before = can_receivers(vm, interface)
    proc = vm.spawn(["candump", "-L", *extra_args, interface], stdout=log_path,
                    name=f"candump-{interface}")

    def ready() -> bool:
        if proc.poll() is not None:
            raise AssertionError(f"candump exited {proc.returncode} before listening\n"
                                 f"{proc.output_tail()}")
        return can_receivers(vm, interface) > before

    wait_for(ready, timeout, what=f"candump listening on {interface}",
             details=proc.output_tail)
    return proc


def read_candump_log(path: str | os.PathLike) -> list[can.Message]:
    """Parse a ``candump -L`` log into python-can messages (host side)."""
    return list(can.CanutilsLogReader(Path(path)))
