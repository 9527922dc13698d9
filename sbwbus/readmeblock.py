"""Generated blocks of the README (and other markdown pages), written once.

A generated block is the text between a begin and an end marker line (HTML comments, invisible
on the rendered page).  Each generator (the signal table of :mod:`sbwbus.signaltable`, the DTC
and DID tables of :mod:`ecu.uds.dtctable`, the quality section of :mod:`sbwsim.qualityreport`,
the virtual-sensor block of :mod:`sbwsim.virtualsensors`) renders its block; these functions
read it back (a contract test compares the two) and rewrite it in place.

- :func:`block`: the stripped text between the markers;
- :func:`replace_block`: the text with a new block between the markers;
- :func:`update_file`: :func:`replace_block` on a file;
- :func:`print_or_update`: the main of ``python -m MODULE ARG... [--update FILE]`` (on the shared
  shell, :func:`sbwbus.shell.run_main`).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from pathlib import Path

from sbwbus.shell import OneLineArgumentParser, run_main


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


class _IntermixedParser(OneLineArgumentParser):
    """A :class:`~sbwbus.shell.OneLineArgumentParser` whose flags may stand between the
    positional arguments (``A.json --update README.md B.json``)."""

    def parse_args(self, args=None, namespace=None):  # type: ignore[override]
        return self.parse_intermixed_args(args, namespace)


def print_or_update(argv: Sequence[str] | None, render: Callable[[list[str]], str], begin: str,
                    end: str, *, prog: str, inputs: str = "FILE", nargs: str | int = "+") -> int:
    """``prog INPUT... [--update FILE]``: print ``render(INPUTS)``, or write it between the
    markers of ``FILE``; return the exit status (0; a bad command line is exit 2 with one line on
    stderr, ``--help`` exit 0: :func:`sbwbus.shell.run_main`).

    Parameters
    ----------
    argv:
        The command line (default ``sys.argv[1:]``); ``--update FILE`` may stand anywhere.
    render:
        Makes the block from the other arguments.
    begin, end:
        The markers of the block in ``FILE``.
    prog:
        The program's name in its usage and error lines (``python -m MODULE``).
    inputs, nargs:
        The metavar and the ``argparse`` ``nargs`` of the other arguments (``"+"``: one or more;
        ``1``: exactly one).
    """
    def build_parser() -> OneLineArgumentParser:
        parser = _IntermixedParser(prog=prog, description="Print the generated block, or write it between "
                                                          "its markers in FILE.")
        parser.add_argument("inputs", nargs=nargs, metavar=inputs, help="what the block is rendered from")
        parser.add_argument("--update", type=Path, metavar="FILE",
                            help="write the block between the markers of FILE instead of printing it")
        return parser

    def body(namespace: argparse.Namespace, _argv: list[str]) -> int:
        text = render(list(namespace.inputs))
        if namespace.update is None:
            print(text)
        else:
            update_file(namespace.update, begin, end, text)
        return 0

    return run_main(prog, build_parser, body, argv)
