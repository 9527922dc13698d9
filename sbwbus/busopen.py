"""The one boundary where python-can's drivers are called: opening a bus, and their log lines.

:func:`open_bus` turns *any* failure of ``can.Bus(**config)`` into :class:`BusOpenError` (the
CLIs' exit 3), with the interface's own message on one line; :func:`route_python_can_log`
prints python-can's warnings as ``prog: python-can: ...`` lines, each distinct text once.  The
two deliberately wide exception handlers of the project live here, each with its reason
(tests/contract/test_source_rules.py allows them in this module only).
"""

from __future__ import annotations

import gc
import logging
import sys
from collections.abc import Mapping
from typing import Any

import can

from sbwbus.errors import BusOpenError


def one_line(error: BaseException) -> str:
    """The message of ``error`` on one line (its type name when the message is empty)."""
    return " ".join(str(error).split()) or type(error).__name__



def open_bus(config: Mapping[str, Any]) -> can.BusABC:
    """Open ``can.Bus(**config)`` from a resolved configuration (:func:`resolve_bus_config`).

    Raises
    ------
    BusOpenError
        The interface refused, for any reason: its own message (with the exception's type
        when it is not a CAN or OS error), prefixed by interface and channel.
    """
    try:
        return can.Bus(ignore_config=True, **config)     # resolved: read no source again
    # The one deliberately wide catch of the project.  can.Bus imports the interface's module
    # and calls its driver, and python-can passes on whatever that raises: CanError and
    # OSError, but also NameError (kvaser without canlib), TypeError (socketcand without a
    # host), AttributeError, RuntimeError ...  At this boundary any of them means "this bus
    # cannot be opened here": it is reported with the interface's own message and exit 3,
    # never swallowed.  Everything else in the project lets such errors through.
    except Exception as error:  # noqa: BLE001
        kind = "" if isinstance(error, (can.CanError, OSError)) else f"{type(error).__name__}: "
        message = (f"cannot open CAN bus interface={config.get('interface')} "
                   f"channel={config.get('channel')}: {kind}{one_line(error)}")
        error.__traceback__ = None          # free the half-built bus now: python-can's
        gc.collect()                        # "... was not properly shut down" comes before
        raise BusOpenError(message) from error          # our error line, not after it



class _PythonCanLog(logging.Handler):
    """python-can's warnings as ``prog: python-can: ...`` lines, each distinct text once.

    python-can logs from its drivers (``Kvaser canlib is unavailable.`` at import); its
    socketcand interface logs one warning per connection attempt, thousands a second for 10 s.
    """

    def __init__(self, prog: str) -> None:
        super().__init__(logging.WARNING)
        self.prog = prog
        self.seen: set[str] = set()

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = " ".join(record.getMessage().split())
        except Exception:  # noqa: BLE001  (a broken log call of a driver must not stop us)
            text = " ".join(str(record.msg).split())
        if text in self.seen:
            return
        self.seen.add(text)
        print(f"{self.prog}: python-can: {text}", file=sys.stderr)


#: The loggers of python-can: its modules' (``can.*``) and the seeedstudio interface's.
PYTHON_CAN_LOGGERS = ("can", "seeedbus")


def route_python_can_log(prog: str) -> None:
    """Send python-can's warnings to stderr as one-line ``prog: python-can: ...`` (each once)."""
    handler = _PythonCanLog(prog)
    for name in PYTHON_CAN_LOGGERS:
        logger = logging.getLogger(name)
        for old in [h for h in logger.handlers if isinstance(h, _PythonCanLog)]:
            logger.removeHandler(old)
        logger.addHandler(handler)
        logger.propagate = False
