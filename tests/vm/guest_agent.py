"""Agent that runs INSIDE the vcan test VM (standard library only).

Started by ``boot.sh`` after the initramfs chroots into the host's ``/``. It
talks to the host over the virtio-serial port named ``sbw.agent`` with one JSON
object per line:

* request  ``{"id": 7, "op": "run", ...}``
* reply    ``{"id": 7, "ok": true, ...}`` or ``{"id": 7, "ok": false, "error": "..."}``
* on start ``{"id": 0, "ok": true, "hello": {...}}``

Operations (handled one at a time, in order):

``ping``
    Liveness check.
``run``  (``argv`` or ``shell``, ``cwd``, ``env``, ``timeout``, ``input``)
    Run to completion in a new session; output goes to tmpfs files, so a
    grandchild holding stdout open cannot hang the agent. At the timeout the
    whole process group is SIGKILLed and ``timed_out`` is true.
``spawn`` (``argv`` or ``shell``, ``cwd``, ``env``, ``stdout``, ``stderr``)
    Start in the background in a new session; returns a ``handle`` and ``pid``.
``signal`` (``handle``, ``signal``, ``group``), ``poll`` (``handle``),
``wait`` (``handle``, ``timeout``)
    Act on a spawned process; exit statuses are Popen's (``-15`` = SIGTERM).
``read`` (``path``, ``max_bytes``)
    Content of a guest file (e.g. under ``/proc``) without starting a process.
``kill_all``
    SIGKILL every spawned process group still running.
``shutdown``
    ``kill_all``, reply, exit; the initramfs then powers the VM off.

When the host closes the channel the agent behaves as on ``shutdown``.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import subprocess
import sys
import tempfile
import time

MAX_OUTPUT = 16 * 1024 * 1024


def log(message: str) -> None:
    """Write a line to the guest console (the host keeps it for diagnostics)."""
    print(f"sbw-agent: {message}", file=sys.stderr, flush=True)


def find_port(name: str, timeout: float = 30.0) -> str:
    """Return ``/dev/vportNpM`` of the virtio-serial port called *name*."""
    deadline = time.monotonic() + timeout
    base = "/sys/class/virtio-ports"
    while True:
        if os.path.isdir(base):
            for port in sorted(os.listdir(base)):
                with open(os.path.join(base, port, "name")) as handle:
                    if handle.read().strip() == name:
                        return f"/dev/{port}"
        if time.monotonic() > deadline:
            raise RuntimeError(f"virtio-serial port {name!r} not found in {base}")
        time.sleep(0.05)


def wait_pid(proc: subprocess.Popen, timeout: float | None) -> int | None:
    """Wait for *proc* up to *timeout* seconds (pidfd, no polling); None if running."""
    if timeout is None:
        return proc.wait()
    try:
        fd = os.pidfd_open(proc.pid)
    except (AttributeError, OSError):
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None
    try:
        poller = select.poll()
        poller.register(fd, select.POLLIN)
        if not poller.poll(max(0.0, timeout) * 1000.0):
            return None
        return proc.wait()
    finally:
        os.close(fd)


def kill_group(pid: int, sig: int) -> bool:
    """Signal process group *pid*; False if it no longer exists."""
    try:
        os.killpg(pid, sig)
    except ProcessLookupError:
        return False
    return True


def _read_output(handle) -> str:
    handle.seek(0)
    data = handle.read(MAX_OUTPUT + 1)
    text = data[:MAX_OUTPUT].decode("utf-8", errors="replace")
    if len(data) > MAX_OUTPUT:
        text += f"\n[sbw-agent: output truncated at {MAX_OUTPUT} bytes]\n"
    return text


class Agent:
    """Request dispatcher; one instance per guest boot."""

    def __init__(self) -> None:
        self.procs: dict[int, subprocess.Popen] = {}
        self.next_handle = 1
        self.running = True

    @staticmethod
    def _argv(req: dict) -> list[str]:
        if req.get("shell") is not None:
            return ["/bin/sh", "-c", req["shell"]]
        argv = req.get("argv")
        if not argv:
            raise ValueError("request has neither 'argv' nor 'shell'")
        return list(argv)

    def op_ping(self, req: dict) -> dict:
        with open("/proc/uptime") as handle:
            return {"uptime": float(handle.read().split()[0])}

    def op_run(self, req: dict) -> dict:
        timeout = float(req.get("timeout", 60.0))
        start = time.monotonic()
        with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
            stdin = subprocess.DEVNULL
            if req.get("input") is not None:
                stdin = tempfile.TemporaryFile()
                stdin.write(req["input"].encode())
                stdin.seek(0)
            try:
                proc = subprocess.Popen(self._argv(req), cwd=req.get("cwd"), env=req.get("env"),
                                        stdin=stdin, stdout=out, stderr=err,
                                        start_new_session=True)
            finally:
                if stdin is not subprocess.DEVNULL:
                    stdin.close()
            code = wait_pid(proc, timeout)
            timed_out = code is None
            if timed_out:
                kill_group(proc.pid, signal.SIGKILL)
                code = wait_pid(proc, 10.0)
                if code is None:
                    raise RuntimeError(f"pid {proc.pid} survived SIGKILL for 10 s")
            return {"returncode": code, "timed_out": timed_out,
                    "stdout": _read_output(out), "stderr": _read_output(err),
                    "seconds": time.monotonic() - start}

    def op_spawn(self, req: dict) -> dict:
        def target(key: str):
            path = req.get(key)
            return open(path, "wb") if path else subprocess.DEVNULL

        out = target("stdout")
        err = subprocess.STDOUT if req.get("stderr_to_stdout") else target("stderr")
        try:
            proc = subprocess.Popen(self._argv(req), cwd=req.get("cwd"), env=req.get("env"),
                                    stdin=subprocess.DEVNULL, stdout=out, stderr=err,
                                    start_new_session=True)
        finally:
            for stream in (out, err):
                if hasattr(stream, "close"):
                    stream.close()
        handle_id = self.next_handle
        self.next_handle += 1
        self.procs[handle_id] = proc
        return {"handle": handle_id, "pid": proc.pid}

    def _proc(self, req: dict) -> subprocess.Popen:
        try:
            return self.procs[int(req["handle"])]
        except KeyError:
            raise ValueError(f"unknown process handle {req.get('handle')!r}") from None

    def op_signal(self, req: dict) -> dict:
        proc = self._proc(req)
        sig = int(req.get("signal", signal.SIGTERM))
        code = proc.poll()
        if req.get("group", True):
            # even when the leader is gone, other members of its group may live
            delivered = kill_group(proc.pid, sig)
        elif code is None:
            proc.send_signal(sig)
            delivered = True
        else:
            delivered = False
        return {"delivered": delivered, "returncode": proc.poll()}

    def op_poll(self, req: dict) -> dict:
        return {"returncode": self._proc(req).poll()}

    def op_wait(self, req: dict) -> dict:
        return {"returncode": wait_pid(self._proc(req), float(req.get("timeout", 30.0)))}

    def op_read(self, req: dict) -> dict:
        with open(req["path"], "rb") as handle:
            data = handle.read(int(req.get("max_bytes", MAX_OUTPUT)))
        return {"text": data.decode("utf-8", errors="replace")}

    def op_kill_all(self, req: dict) -> dict:
        killed = []
        for handle_id, proc in self.procs.items():
            if proc.poll() is None:
                kill_group(proc.pid, signal.SIGKILL)
                killed.append(handle_id)
        for handle_id in killed:
            wait_pid(self.procs[handle_id], 5.0)
        return {"killed": killed}

    def op_shutdown(self, req: dict) -> dict:
        reply = self.op_kill_all(req)
        os.sync()
        self.running = False
        return reply

    def handle(self, req: dict) -> dict:
        """Dispatch one request; exceptions become ``ok: false`` replies."""
        method = getattr(self, f"op_{req.get('op')}", None)
        if method is None:
            return {"id": req.get("id"), "ok": False, "error": f"unknown op {req.get('op')!r}"}
        try:
            result = method(req)
        except (OSError, ValueError, KeyError, RuntimeError, subprocess.SubprocessError) as exc:
            return {"id": req.get("id"), "ok": False,
                    "error": f"{type(exc).__name__}: {exc}"}
        result.update(id=req.get("id"), ok=True)
        return result


def write_all(fd: int, data: bytes) -> None:
    """Write *data* completely to *fd*."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def serve(fd: int) -> None:
    """Read requests from *fd* until shutdown or end of file."""
    agent = Agent()
    with open("/proc/uptime") as handle:
        uptime = float(handle.read().split()[0])
    hello = {"pid": os.getpid(), "uptime": uptime, "kernel": os.uname().release,
             "python": sys.version.split()[0]}
    write_all(fd, json.dumps({"id": 0, "ok": True, "hello": hello}).encode() + b"\n")
    buffer = b""
    while agent.running:
        chunk = os.read(fd, 1 << 16)
        if not chunk:
            log("host closed the channel; stopping")
            agent.op_kill_all({})
            return
        buffer += chunk
        while b"\n" in buffer and agent.running:
            line, buffer = buffer.split(b"\n", 1)
            try:
                req = json.loads(line)
            except ValueError as exc:
                reply = {"id": None, "ok": False, "error": f"bad JSON request: {exc}"}
            else:
                reply = agent.handle(req)
            write_all(fd, json.dumps(reply).encode() + b"\n")


def set_process_name(name: bytes) -> None:
    """Rename the agent (``comm``) so ``pkill python`` in a test does not hit it."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
    except (ImportError, OSError) as exc:
        log(f"cannot rename the agent process ({exc}); continuing as python")
        return
    if libc.prctl(15, ctypes.c_char_p(name), 0, 0, 0) != 0:  # PR_SET_NAME
        log(f"prctl(PR_SET_NAME) failed with errno {ctypes.get_errno()}")


def main() -> int:
    """Entry point: ``python -I -S guest_agent.py --port-name sbw.agent``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--port-name", default="sbw.agent")
    args = parser.parse_args()
    set_process_name(b"sbw-agent")
    path = find_port(args.port_name)
    fd = os.open(path, os.O_RDWR)
    log(f"serving on {path}")
    serve(fd)
    return 0


if __name__ == "__main__":
    sys.exit(main())
