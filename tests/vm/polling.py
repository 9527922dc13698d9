"""Bounded polling for tests: wait for a condition instead of sleeping blindly."""

from __future__ import annotations

import time
from typing import Callable, TypeVar

T = TypeVar("T")


def wait_for(condition: Callable[[], T], timeout: float, *, interval: float = 0.05,
             what: str = "condition", details: Callable[[], str] | None = None) -> T:
    """Call *condition* until it returns something truthy, at most *timeout* seconds.

    Parameters
    ----------
    condition : callable
        Polled; its first truthy return value is returned.
    timeout : float
        Upper bound in seconds.
    interval : float
        Pause between polls.
    what : str
        Named in the error message.
    details : callable, optional
        Called on timeout; its text is appended to the error (e.g. a file's content).

    Raises
    ------
    TimeoutError
        If the condition is still falsy at the deadline.
    """
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            extra = f"\n{details()}" if details else ""
            raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}{extra}")
        time.sleep(min(interval, max(0.0, deadline - time.monotonic())))
