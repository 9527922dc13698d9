"""Generated blocks of the README (and other markdown pages), written once.

A generated block is the text between a begin and an end marker line (HTML comments, invisible
on the rendered page).  Each generator (the signal table of :mod:`sbwbus.signaltable`, the DTC
and DID tables of :mod:`ecu.uds.dtctable`, the quality section of :mod:`sbwsim.qualityreport`,
the virtual-sensor block of :mod:`sbwsim.virtualsensors`) renders its block; these functions
read it back (a contract test compares the two) and rewrite it in place.

- :func:`block`: the stripped text between the markers;
- :func:`replace_block`: the text with a new block between the markers;
- :func:`update_file`: :func:`replace_block` on a file;
- :func:`print_or_update`: the main of ``python -m MODULE ARG... [--update FILE]``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path


def block(text: str, begin: str, end: str) -> str:
    """The text between the markers ``begin`` and ``end`` of ``text`` (stripped)."""
    start = text.index(begin) + len(begin)
    return text[start:text.index(end, start)].strip()


def replace_block(text: str, begin: str, end: str, content: str) -> str:
    """``text`` with ``content`` between the markers (on lines of its own); the rest unchanged."""
    start = text.index(begin) + len(begin)
    return text[:start] + "\n" + content + "\n" + text[text.index(end, start):]


def update_file(path: str | Path, begin: str, end: str, content: str) -> None:
    """Rewrite the block between the markers of the file at ``path`` with ``content``."""
    path = Path(path)
    path.write_text(replace_block(path.read_text(), begin, end, content))


def print_or_update(argv: Sequence[str] | None, render: Callable[[list[str]], str], begin: str,
                    end: str) -> int:
    """``python -m MODULE ARG... [--update FILE]``: print ``render(ARGS)``, or write it between the
    markers of ``FILE``; return the exit status (0).

    Parameters
    ----------
    argv:
        The command line (default ``sys.argv[1:]``); ``--update FILE`` may stand anywhere.
    render:
        Makes the block from the other arguments.
    begin, end:
        The markers of the block in ``FILE``.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    target = None
    if "--update" in args:
        index = args.index("--update")
        target = Path(args[index + 1])
        del args[index:index + 2]
    text = render(args)
    if target is None:
        print(text)
    else:
        update_file(target, begin, end, text)
    return 0
