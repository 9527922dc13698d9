"""Exceptions shared by the plant and the ECU.

Exception tree::

    SbwError                      base of every error this project raises on purpose
     ├── ConfigError              a bad DBC, calibration, scenario, flag or tuning at start-up;
     │                            names the file, the key, the limit and the value.  CLI → exit 2
     └── BusOpenError             the CAN interface could not be opened;
                                  carries the interface's own message.            CLI → exit 3

Bad frames at run time are *data*, not exceptions: they are counted and reported in the ECU
status frames.  Our own bugs (``TypeError``, ``KeyError`` …) are never caught.
"""

from __future__ import annotations


#: What ``str.splitlines`` breaks at, written as escapes so that a message stays one line.
_LINE_BREAKS = str.maketrans({c: repr(c)[1:-1] for c in
                              "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"})


def one_line(text: str) -> str:
    r"""``text`` with its line breaks escaped (a key ``"a\nb"`` from a file shows as ``a\nb``)."""
    return text.translate(_LINE_BREAKS)


class SbwError(Exception):
    """Base class of every error raised on purpose by this project."""


class ConfigError(SbwError):
    """A configuration, calibration, scenario, DBC or tuning problem detected at start-up.

    Parameters
    ----------
    message:
        What is wrong, naming the key, the limit and the value.
    source:
        The file (or ``"<flag --period>"`` style origin) the bad value came from, if any.
    """

    def __init__(self, message: str, source: str | None = None) -> None:
        self.message = one_line(message)
        self.source = source
        super().__init__(f"{one_line(source)}: {self.message}" if source else self.message)


class BusOpenError(SbwError):
    """The CAN bus could not be opened; ``str()`` carries the interface's own message."""
