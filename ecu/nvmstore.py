"""The NVM file's writer of the ECU process: inline, or on one writer thread (I/O).

:class:`NvmStore` writes the fault-memory image with :func:`ecu.uds.nvmfile.write_atomic`.  On
its writer thread an fsync never lengthens a period: :meth:`NvmStore.submit` returns a
generation at once, :meth:`NvmStore.status` tells when that image (or a later one, which holds
every earlier change) is on disk.
"""

from __future__ import annotations

import threading
from pathlib import Path

from ecu.uds.nvmfile import LoadResult, load, write_atomic


class NvmStore:
    """Writes of the NVM image to ``path``: inline, or on one writer thread.

    Parameters
    ----------
    path:
        The NVM file; None keeps nothing (every write succeeds at once).
    background:
        True: :meth:`submit` hands the bytes to a writer thread that keeps only the latest
        image (a later image holds every earlier change); False: written inline.

    Attributes
    ----------
    errors : int
        Failed writes (``OSError``); the last message in :attr:`last_error`.
    writes : int
        Completed writes.
    """

    def __init__(self, path: str | Path | None, background: bool = False) -> None:
        self.path = None if path is None else Path(path)
        self.errors = 0
        self.writes = 0
        self.last_error: str | None = None
        self._submitted = 0
        self._written = 0
        self._failed = 0
        self._latest: tuple[int, bytes] | None = None
        self._closing = False
        self._condition = threading.Condition()
        self._thread = None
        if self.path is not None and background:
            self._thread = threading.Thread(target=self._loop, name="uds-nvm-writer", daemon=True)
            self._thread.start()

    def load(self) -> LoadResult:
        """Read the image (:func:`ecu.uds.nvmfile.load`; creates the directory)."""
        if self.path is None:
            return LoadResult(None)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            return LoadResult(None, f"fault memory {self.path}: directory cannot be created "
                                    f"({error.strerror}); starting a fresh memory")
        return load(self.path)

    def submit(self, data: bytes) -> int:
        """Write ``data``; return its generation for :meth:`status`."""
        with self._condition:
            self._submitted += 1
            generation = self._submitted
            if self.path is None:
                self._written = generation
                return generation
            if self._thread is None:
                self._write(generation, data)
            else:
                self._latest = (generation, bytes(data))
                self._condition.notify_all()     # the writer and any wait_idle
            return generation

    def status(self, generation: int) -> bool | None:
        """True once ``generation`` (or a later image) is on disk, False when its write failed,
        None while pending."""
        with self._condition:
            if self._written >= generation:
                return True
            if self._failed >= generation:
                return False
            return None

    @property
    def idle(self) -> bool:
        """No write pending."""
        with self._condition:
            return max(self._written, self._failed) >= self._submitted

    def wait_idle(self, timeout_s: float) -> bool:
        """Block until no write is pending or ``timeout_s`` [s] passed; True when idle.  For
        callers that step time themselves (lockstep tests, shutdown), never in a period."""
        with self._condition:
            return self._condition.wait_for(
                lambda: max(self._written, self._failed) >= self._submitted, timeout_s)

    def _write(self, generation: int, data: bytes) -> None:
        try:
            write_atomic(self.path, data)
        except OSError as error:
            self.errors += 1
            self.last_error = f"{self.path}: {error.strerror or error}"
            self._failed = max(self._failed, generation)
            return
        self.writes += 1
        self._written = max(self._written, generation)

    def _loop(self) -> None:
        with self._condition:
            while True:
                while self._latest is None and not self._closing:
                    self._condition.wait()
                if self._latest is None:
                    return
                generation, data = self._latest
                self._latest = None
                self._condition.release()
                try:
                    write_atomic(self.path, data)
                    error = None
                except OSError as failure:
                    error = failure
                finally:
                    self._condition.acquire()
                if error is None:
                    self.writes += 1
                    self._written = max(self._written, generation)
                else:
                    self.errors += 1
                    self.last_error = f"{self.path}: {error.strerror or error}"
                    self._failed = max(self._failed, generation)
                self._condition.notify_all()        # wait_idle

    def close(self) -> None:
        """Finish the pending write and stop the writer thread."""
        if self._thread is not None:
            with self._condition:
                self._closing = True
                self._condition.notify_all()     # the writer and any wait_idle
            self._thread.join()
            self._thread = None
