"""Build the gzip'ed initramfs: static busybox, kernel modules, ``/init``.

The archive only depends on the kernel's modules, busybox and ``init.sh``;
everything host-specific (Python path, share path) is decided at boot time
(kernel argument ``sbw_share=`` and the ``boot.sh`` the host writes).
"""

from __future__ import annotations

import gzip
import hashlib
import os
from pathlib import Path
from typing import Sequence

from .cpio import CpioWriter
from .errors import ImageError

INIT_SCRIPT = Path(__file__).with_name("init.sh")
BUSYBOX_CANDIDATES = ("/bin/busybox", "/usr/bin/busybox")
#: Bump when the archive layout produced below changes.
LAYOUT_VERSION = "1"


def find_static_busybox() -> Path:
    """Return the host's busybox, checking it is statically linked.

    Raises
    ------
    ImageError
        If busybox is missing or dynamically linked (the initramfs has no libc).
    """
    for name in BUSYBOX_CANDIDATES:
        path = Path(name)
        if path.is_file():
            if _has_interpreter(path.read_bytes()):
                raise ImageError(f"{path} is dynamically linked; install busybox-static "
                                 "(tests/vm/install-system-deps.sh)")
            return path
    raise ImageError("busybox not found; install busybox-static "
                     "(tests/vm/install-system-deps.sh)")


def _has_interpreter(elf: bytes) -> bool:
    """True when a 64-bit little-endian ELF has a PT_INTERP program header."""
    if elf[:4] != b"\x7fELF" or elf[4] != 2:
        raise ImageError("busybox is not a 64-bit ELF executable")
    phoff = int.from_bytes(elf[32:40], "little")
    phentsize = int.from_bytes(elf[54:56], "little")
    phnum = int.from_bytes(elf[56:58], "little")
    for i in range(phnum):
        start = phoff + i * phentsize
        if int.from_bytes(elf[start:start + 4], "little") == 3:  # PT_INTERP
            return True
    return False


def initramfs_key(modules: Sequence[Path], busybox: Path) -> str:
    """Hash of every input of the archive; names the cached file."""
    digest = hashlib.sha256(LAYOUT_VERSION.encode())
    digest.update(INIT_SCRIPT.read_bytes())
    digest.update(busybox.read_bytes())
    for module in modules:
        digest.update(module.name.encode() + b"\0" + module.read_bytes())
    return digest.hexdigest()[:16]


def build_initramfs(modules: Sequence[Path], busybox: Path, dest: Path) -> None:
    """Write the initramfs to *dest* (atomically, via a temporary name).

    Parameters
    ----------
    modules : sequence of Path
        Plain ``.ko`` files in load order (dependencies first).
    busybox : Path
        Static busybox binary.
    dest : Path
        Output ``.img`` (gzip'ed newc cpio).
    """
    tmp = dest.with_name(dest.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as gz:
        cpio = CpioWriter(gz)
        for directory in ("bin", "dev", "lib", "lib/modules", "newroot",
                          "proc", "sys", "tmp", "usr", "usr/bin", "usr/sbin"):
            cpio.directory(directory)
        cpio.char_device("dev/console", 5, 1)
        cpio.char_device("dev/null", 1, 3, mode=0o666)
        cpio.file("bin/busybox", busybox.read_bytes(), mode=0o755)
        cpio.symlink("bin/sh", "busybox")
        cpio.symlink("sbin", "bin")
        cpio.file("init", INIT_SCRIPT.read_bytes(), mode=0o755)
        order = "".join(f"{m.name}\n" for m in modules)
        cpio.file("modules.order", order.encode())
        for module in modules:
            cpio.file(f"lib/modules/{module.name}", module.read_bytes())
        cpio.close()
    os.replace(tmp, dest)
