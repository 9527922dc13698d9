"""The command-line shell every ``sbw-*`` program shares, written once.

- :func:`run_main`: the skeleton of every main: parse the command line with a
  :class:`OneLineArgumentParser`, run the program's body, map its errors to exit codes;
- :func:`exit_status` runs a CLI body: :class:`~sbwbus.errors.ConfigError` is exit 2 and
  :class:`~sbwbus.errors.BusOpenError` exit 3 (a program adds its own, e.g. ``sbw-campaign``'s
  unreachable scheduler), each one line ``prog: error: ...`` on stderr;
- :class:`OneLineArgumentParser`: ``argparse`` whose usage errors are a ConfigError (one line,
  exit 2) instead of the usage text; :func:`parse_args` returns ``--help``'s exit status instead
  of raising ``SystemExit``;
- :func:`say`: one line ``prog: text`` on stderr (white space folded);
- the ``argparse`` types of the flags: :func:`positive_seconds` (``--period``, ``--duration``),
  :func:`seed_value` (integer >= 0), :func:`positive_int` (integer >= 1).

Imports neither python-can's drivers nor numerics (import-linter contract of ``sbwbus``).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence

from sbwbus.busopen import route_python_can_log
from sbwbus.errors import BusOpenError, ConfigError, one_line

#: Largest ``--duration`` / ``--period`` [s] (31.7 years): ``duration / period`` slots must
#: stay an integer (1e308 s overflowed to inf).
MAX_FLAG_SECONDS = 1e9


def say(prog: str, text: str) -> None:
    """Print ``prog: text`` on stderr as one line (runs of white space folded to one space)."""
    # one write of the whole line: the compile notice's timer thread may print concurrently
    sys.stderr.write(f"{prog}: {' '.join(text.split())}\n")
    sys.stderr.flush()


#: More errors a program maps to exit codes: (exception class, exit status) pairs.
ExitStatuses = Sequence[tuple[type[Exception], int]]


def exit_status(run: Callable[[], int], prog: str, more: ExitStatuses = ()) -> int:
    """Run a CLI body; map :class:`ConfigError` to exit 2, :class:`BusOpenError` to exit 3 and
    each exception class of ``more`` to its status, each with one line ``prog: error: ...`` on
    stderr.  python-can's own warnings are routed to stderr as one line each
    (:func:`~sbwbus.busopen.route_python_can_log`)."""
    route_python_can_log(prog)
    try:
        return run()
    except ConfigError as error:
        message, status = error, 2
    except BusOpenError as error:
        message, status = error, 3
    except tuple(kind for kind, _ in more) as error:
        message, status = error, next(code for kind, code in more if isinstance(error, kind))
    say(prog, f"error: {message}")
    return status


#: The body of a main: the parsed flags and the command line (e.g. to record it) -> exit status.
MainBody = Callable[[argparse.Namespace, list[str]], int]


def run_main(prog: str, build_parser: Callable[[], argparse.ArgumentParser], body: MainBody,
             argv: Sequence[str] | None = None, more: ExitStatuses = ()) -> int:
    """The skeleton of every main, written once: parse ``argv`` (default ``sys.argv[1:]``) with
    ``build_parser()`` (a :class:`OneLineArgumentParser`), run ``body(namespace, argv)`` and
    return its exit status, all under :func:`exit_status` (a bad flag or a ConfigError is exit 2
    with one line on stderr, ``more`` as there); ``--help`` is exit 0 without running the body."""
    args = list(sys.argv[1:] if argv is None else argv)

    def run() -> int:
        namespace = parse_args(build_parser(), args)
        return namespace if isinstance(namespace, int) else body(namespace, args)

    return exit_status(run, prog, more)


class OneLineArgumentParser(argparse.ArgumentParser):
    """``argparse`` whose errors raise :class:`ConfigError` (one line, CLI exit 2) instead of
    printing the usage and exiting; its sub-command parsers are of the same class."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise ConfigError(one_line(message), "command line")


def parse_args(parser: argparse.ArgumentParser, args: Sequence[str]) -> argparse.Namespace | int:
    """``parser.parse_args(args)``, or the exit status of ``--help`` (which raises SystemExit)."""
    try:
        return parser.parse_args(list(args))
    except SystemExit as done:             # --help
        return int(done.code or 0)


def positive_seconds(text: str) -> float:
    """``argparse`` type: a finite number of seconds > 0 and <= :data:`MAX_FLAG_SECONDS`."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds > 0, got {text!r}") \
            from None
    if not (value > 0.0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text!r}")
    if value > MAX_FLAG_SECONDS:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_FLAG_SECONDS:g} s, got {text!r}")
    return value


def _integer(text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        value = minimum - 1
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}, got {text!r}")
    return value


def seed_value(text: str) -> int:
    """``argparse`` type: an integer >= 0 (a noise seed)."""
    return _integer(text, 0)


def positive_int(text: str) -> int:
    """``argparse`` type: an integer >= 1."""
    return _integer(text, 1)
