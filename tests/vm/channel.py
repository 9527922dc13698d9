"""Host side of the agent channel: JSON lines over QEMU's Unix socket.

One job: send a request and wait, with a deadline, for the reply carrying the
same id, while checking that QEMU is still alive.
"""

from __future__ import annotations

import json
import select
import socket
import time
from pathlib import Path
from typing import Callable

from .errors import GuestDiedError, GuestTimeoutError, VmBootError

_TICK = 0.2  # seconds between liveness checks while waiting for a reply


class AgentChannel:
    """Connection to the guest agent.

    Parameters
    ----------
    sock : socket.socket
        Connected to QEMU's chardev socket.
    alive : callable
        Returns False once QEMU has exited.
    describe : callable
        Returns the console tail, appended to death/timeout errors.
    """

    def __init__(self, sock: socket.socket, alive: Callable[[], bool],
                 describe: Callable[[], str]) -> None:
        self._sock = sock
        self._alive = alive
        self._describe = describe
        self._buffer = b""
        self._next_id = 1

    @classmethod
    def connect(cls, path: Path, alive: Callable[[], bool], describe: Callable[[], str],
                timeout: float) -> "AgentChannel":
        """Connect to the socket QEMU creates at *path* (bounded retry)."""
        deadline = time.monotonic() + timeout
        while True:
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                sock.connect(str(path))
            except (FileNotFoundError, ConnectionRefusedError) as exc:
                sock.close()
                if not alive():
                    raise VmBootError(f"QEMU exited before opening {path}:\n{describe()}") \
                        from exc
                if time.monotonic() > deadline:
                    raise VmBootError(f"QEMU did not open {path} within {timeout:.0f} s:\n"
                                      f"{describe()}") from exc
                time.sleep(0.02)
                continue
            return cls(sock, alive, describe)

    def _read_message(self, deadline: float, what: str) -> dict:
        while b"\n" not in self._buffer:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise GuestTimeoutError(f"no reply from the guest agent to {what} in time "
                                        f"(agent stuck or guest overloaded):\n"
                                        f"{self._describe()}")
            readable, _, _ = select.select([self._sock], [], [], min(_TICK, remaining))
            if readable:
                chunk = self._sock.recv(1 << 16)
                if not chunk:
                    raise GuestDiedError(f"guest agent closed its channel during {what}:\n"
                                         f"{self._describe()}")
                self._buffer += chunk
            elif not self._alive():
                raise GuestDiedError(f"QEMU exited during {what}:\n{self._describe()}")
        line, self._buffer = self._buffer.split(b"\n", 1)
        return json.loads(line)

    def hello(self, timeout: float) -> dict:
        """Wait for the agent's greeting (sent once it has started)."""
        message = self._read_message(time.monotonic() + timeout, "boot (waiting for hello)")
        if message.get("id") != 0 or "hello" not in message:
            raise VmBootError(f"unexpected first message from the guest agent: {message}")
        return message["hello"]

    def request(self, op: str, reply_timeout: float, **fields) -> dict:
        """Send ``{"op": op, **fields}`` and return the matching reply.

        Parameters
        ----------
        op : str
            Agent operation (see :mod:`tests.vm.guest_agent`).
        reply_timeout : float
            Seconds to wait for the reply.

        Returns
        -------
        dict
            The reply; ``reply["ok"]`` is False when the agent reported an error.
        """
        req_id = self._next_id
        self._next_id += 1
        payload = json.dumps({"id": req_id, "op": op, **fields}).encode() + b"\n"
        try:
            self._sock.sendall(payload)
        except OSError as exc:
            raise GuestDiedError(f"cannot send {op!r} to the guest agent ({exc}):\n"
                                 f"{self._describe()}") from exc
        deadline = time.monotonic() + reply_timeout
        while True:
            reply = self._read_message(deadline, f"request {op!r}")
            if reply.get("id") == req_id:
                return reply

    def close(self) -> None:
        """Close the socket (the agent then shuts the guest down)."""
        self._sock.close()
