"""Results of guest commands and handles of background guest processes."""

from __future__ import annotations

import signal as _signal
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Iterator, Sequence

from .errors import GuestCommandError, GuestTimeoutError

if TYPE_CHECKING:
    from .machine import VcanVirtualMachine


def describe(command: str | Sequence[str]) -> str:
    """Render a command for error messages."""
    return command if isinstance(command, str) else " ".join(map(str, command))


@dataclass(frozen=True)
class CommandResult:
    """Outcome of :meth:`VcanVirtualMachine.run`.

    Unpacks as ``(returncode, stdout, stderr)``.

    Attributes
    ----------
    command : str or sequence of str
    returncode : int
        Exit status; negative when killed by a signal (``-15`` = SIGTERM).
    stdout, stderr : str
    seconds : float
        Time the command took inside the guest.
    """

    command: str | Sequence[str]
    returncode: int
    stdout: str
    stderr: str
    seconds: float

    def __iter__(self) -> Iterator:
        return iter((self.returncode, self.stdout, self.stderr))

    def check(self) -> "CommandResult":
        """Return self if the exit status is 0, else raise :class:`GuestCommandError`."""
        if self.returncode != 0:
            raise GuestCommandError(
                f"guest command `{describe(self.command)}` exited {self.returncode}\n"
                f"--- stdout ---\n{self.stdout}\n--- stderr ---\n{self.stderr}")
        return self


class GuestProcess:
    """A background process started by :meth:`VcanVirtualMachine.spawn`.

    It runs in its own session/process group in the guest; signals go to the
    whole group by default, so a shell and the program it started both get them.

    Attributes
    ----------
    handle : int
        Agent-side handle.
    pid : int
        Guest pid (= process group id).
    command : str or sequence of str
    stdout_path, stderr_path : Path or None
        Files receiving the output (host-visible when inside ``vm.shared_dir``;
        :meth:`read_stdout` reads other paths through the agent).
    returncode : int or None
        Last exit status seen (None while running).
    """

    def __init__(self, vm: "VcanVirtualMachine", handle: int, pid: int,
                 command: str | Sequence[str], stdout_path: Path | None,
                 stderr_path: Path | None) -> None:
        self.vm = vm
        self.handle = handle
        self.pid = pid
        self.command = command
        self.stdout_path = stdout_path
        self.stderr_path = stderr_path
        self.returncode: int | None = None

    def __repr__(self) -> str:
        return (f"<GuestProcess {self.handle} pid={self.pid} rc={self.returncode} "
                f"`{describe(self.command)}`>")

    def send_signal(self, sig: int = _signal.SIGTERM, *, group: bool = True) -> bool:
        """Send *sig*; True if something received it.

        Parameters
        ----------
        sig : int
            Signal number (``signal.SIGTERM``, ``signal.SIGINT``, ...).
        group : bool
            Signal the whole process group (default) or only the process.
        """
        reply = self.vm._request("signal", 30.0, handle=self.handle, signal=int(sig),
                                 group=group)
        self.returncode = reply["returncode"]
        return bool(reply["delivered"])

    def terminate(self) -> bool:
        """Send SIGTERM to the process group."""
        return self.send_signal(_signal.SIGTERM)

    def kill(self) -> bool:
        """Send SIGKILL to the process group."""
        return self.send_signal(_signal.SIGKILL)

    def poll(self) -> int | None:
        """Exit status, or None while running."""
        self.returncode = self.vm._request("poll", 30.0, handle=self.handle)["returncode"]
        return self.returncode

    def wait(self, timeout: float = 30.0) -> int:
        """Wait for exit and return the status.

        Raises
        ------
        GuestTimeoutError
            If the process is still running after *timeout* seconds.
        """
        reply = self.vm._request("wait", timeout + self.vm.reply_grace, handle=self.handle,
                                 timeout=timeout)
        self.returncode = reply["returncode"]
        if self.returncode is None:
            raise GuestTimeoutError(f"guest process {self!r} still running after "
                                    f"{timeout:g} s\n{self.output_tail()}")
        return self.returncode

    def stop(self, timeout: float = 10.0) -> int:
        """SIGTERM, wait up to *timeout*, then SIGKILL; return the exit status."""
        if self.poll() is not None:
            return self.returncode
        self.terminate()
        try:
            return self.wait(timeout)
        except GuestTimeoutError:
            self.kill()
            return self.wait(10.0)

    def read_stdout(self) -> str:
        """Current content of the stdout file ('' if none yet)."""
        return self._read(self.stdout_path)

    def read_stderr(self) -> str:
        """Current content of the stderr file ('' if none yet)."""
        return self._read(self.stderr_path)

    def _read(self, path: Path | None) -> str:
        """Read on the host when *path* is in the share, else through the agent."""
        if path is None:
            return ""
        if path.is_relative_to(self.vm.shared_dir):
            try:
                return path.read_text(errors="replace")
            except FileNotFoundError:
                return ""
        return self.vm.read_guest_file(path)

    def output_tail(self, chars: int = 2000) -> str:
        """Tail of stdout and stderr, for error messages."""
        return (f"--- stdout ({self.stdout_path}) ---\n{self.read_stdout()[-chars:]}\n"
                f"--- stderr ({self.stderr_path}) ---\n{self.read_stderr()[-chars:]}")

