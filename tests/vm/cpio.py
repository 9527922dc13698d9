"""Minimal writer for the ``newc`` cpio format the kernel unpacks as initramfs.

Written in Python so that device nodes (``/dev/console``) can be put in the
archive without ``mknod`` and the archive is byte-for-byte reproducible.
"""

from __future__ import annotations

import stat
from typing import BinaryIO

_MAGIC = b"070701"


class CpioWriter:
    """Append entries to a ``newc`` archive.

    Parameters
    ----------
    out : binary file
        Destination (e.g. a :class:`gzip.GzipFile`).

    Examples
    --------
    >>> import io
    >>> buf = io.BytesIO()
    >>> w = CpioWriter(buf)
    >>> w.directory("bin")
    >>> w.file("bin/hello", b"hi", mode=0o755)
    >>> w.close()
    """

    def __init__(self, out: BinaryIO) -> None:
        self._out = out
        self._ino = 1

    def _entry(self, name: str, mode: int, data: bytes = b"",
               rdev: tuple[int, int] = (0, 0)) -> None:
        encoded = name.encode() + b"\0"
        fields = (self._ino, mode, 0, 0, 1, 0, len(data), 0, 0,
                  rdev[0], rdev[1], len(encoded), 0)
        self._ino += 1
        header = _MAGIC + b"".join(b"%08X" % f for f in fields)
        self._out.write(header + encoded)
        self._out.write(b"\0" * (-(len(header) + len(encoded)) % 4))
        self._out.write(data)
        self._out.write(b"\0" * (-len(data) % 4))

    def directory(self, name: str, mode: int = 0o755) -> None:
        """Add a directory entry."""
        self._entry(name, stat.S_IFDIR | mode)

    def file(self, name: str, data: bytes, mode: int = 0o644) -> None:
        """Add a regular file."""
        self._entry(name, stat.S_IFREG | mode, data)

    def symlink(self, name: str, target: str) -> None:
        """Add a symbolic link pointing at *target*."""
        self._entry(name, stat.S_IFLNK | 0o777, target.encode())

    def char_device(self, name: str, major: int, minor: int, mode: int = 0o600) -> None:
        """Add a character device node."""
        self._entry(name, stat.S_IFCHR | mode, rdev=(major, minor))

    def close(self) -> None:
        """Write the trailer (does not close the underlying file)."""
        self._entry("TRAILER!!!", 0)
