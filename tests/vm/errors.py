"""Exceptions raised by the vcan test VM.

Every error names what failed; errors about a dead or stuck guest carry the
last lines of the guest console so the pytest report shows why.
"""

from __future__ import annotations


class VmError(RuntimeError):
    """Base class of every error raised by :mod:`tests.vm`."""


class ImageError(VmError):
    """The kernel or the initramfs could not be fetched or built."""


class AptError(ImageError):
    """apt could not resolve or download the kernel package (stale or missing
    package lists are the usual cause; ``apt-get update`` fixes them)."""


class VmBootError(VmError):
    """QEMU could not be started or the guest agent never said hello."""


class GuestDiedError(VmError):
    """The QEMU process exited, or the guest agent closed its channel."""


class GuestTimeoutError(VmError):
    """A guest command, or the agent's reply to a request, exceeded its timeout.

    Attributes
    ----------
    stdout, stderr : str
        Output captured before the command was killed (empty when the agent
        itself stopped answering).
    """

    def __init__(self, message: str, stdout: str = "", stderr: str = "") -> None:
        super().__init__(message)
        self.stdout = stdout
        self.stderr = stderr


class GuestCommandError(VmError):
    """A guest command exited non-zero where success was required, or the
    agent rejected a request (bad handle, unknown executable, ...)."""
