"""Real SocketCAN for the test suite: a small QEMU guest with vcan0.

The host kernel has no CAN, so :class:`VcanVirtualMachine` boots a Debian
kernel under QEMU/TCG whose root filesystem is the host's ``/`` (read-only
9p), creates ``vcan0`` and runs commands through an agent, with the host's venv
on PATH and the repository as working directory.

Modules
-------
image          kernel + initramfs cache (``~/.cache/sbw-vcan-vm/<release>/``)
kernel_package apt-get download / dpkg -x / module selection
initramfs      cpio   initramfs archive (busybox, modules, ``init.sh``)
qemu           QEMU command line and process
channel        host side of the agent protocol
guest_agent    the agent running in the guest (stdlib only)
guest_env      environment passed to guest commands
process        CommandResult and GuestProcess
machine        VcanVirtualMachine
polling        wait_for(): bounded polling helper for tests

``python -m tests.vm build|bench|run`` prebuilds the cache, measures, or runs a
command. System packages: ``tests/vm/install-system-deps.sh`` (as root).
"""

from .errors import (GuestCommandError, GuestDiedError, GuestTimeoutError, ImageError,
                     VmBootError, VmError)
from .image import VmImage, cache_root, ensure_image
from .machine import VcanVirtualMachine
from .polling import wait_for
from .process import CommandResult, GuestProcess
from .qemu import QemuConfig

__all__ = [
    "CommandResult", "GuestCommandError", "GuestDiedError", "GuestProcess",
    "GuestTimeoutError", "ImageError", "QemuConfig", "VcanVirtualMachine", "VmBootError",
    "VmError", "VmImage", "cache_root", "ensure_image", "wait_for",
]
