"""``python -m benchmarks.speedtable [--quick] [--out PATH] [--doc PATH]``: the speed table alone.

The speed rows of :func:`benchmarks.speed.run_speed` (codec, observer, ``EcuCore.step`` next to
cantools' ``decode_message``, lockstep, ``EcuApp.tick`` next to the virtual-bus floor, real-time
loops, replay, memory) without the detection comparison of :mod:`benchmarks.run`, so a full speed
run takes minutes: every figure is printed next to its target, with the machine's load average
(other work on a shared machine skews the timings).  Writes ``benchmarks/speed.json`` and
``docs/speed.md``.  Exit 0 whether or not targets pass (they are reported, not enforced); 2 on a
bad flag (one line on stderr).
"""

from __future__ import annotations

from sbwbus.blas import limit_threads

limit_threads()  # before numpy: one BLAS thread (see sbwbus.blas)

import argparse
import json
import os
import shlex
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.report import ROOT, machine_info
from benchmarks.speed import run_speed
from ecu.calibration import load_calibration
from ecu.fdi.core import EcuCore
from sbwbus.shell import OneLineArgumentParser, run_main

PROG = "python -m benchmarks.speedtable"


def _value(row: dict) -> str:
    target = row.get("target")
    if not target:
        return ""
    statistic = target.split()[0]
    value = row.get(statistic)
    return "-" if value is None else f"{value:,.3g}"


def format_rows(rows: list[dict]) -> str:
    """A markdown table: name, median, p99, the target's statistic, target, verdict, note."""
    lines = ["| benchmark | median | p99 | measured | target | verdict | note |", "|---|---|---|---|---|---|---|"]
    for row in rows:
        unit = row.get("unit", "")
        median = "" if row.get("median") is None else f"{row['median']:,.2f} {unit}"
        p99 = "" if row.get("p99") is None else f"{row['p99']:,.2f} {unit}"
        baseline = row.get("baseline") or {}
        note = row.get("note", "")
        if baseline.get("median") is not None:
            note = f"baseline {baseline['name']}: {baseline['median']:,.2f} {unit}; " + note
        lines.append(f"| {row['name']} | {median} | {p99} | {_value(row)} | {row.get('target') or ''} | "
                     f"{row.get('verdict') or ''} | {note} |")
    return "\n".join(lines)


def build_parser() -> OneLineArgumentParser:
    parser = OneLineArgumentParser(prog=PROG, description="The speed table alone.")
    parser.add_argument("--quick", action="store_true", help="shorter loops and logs (about a minute)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "speed.json", metavar="PATH")
    parser.add_argument("--doc", type=Path, default=ROOT / "docs" / "speed.md", metavar="PATH")
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    started = time.perf_counter()
    machine = machine_info()
    load_before = os.getloadavg()
    calibration = load_calibration()
    templates = {period: EcuCore(calibration.with_period(period)) for period in (0.01, 0.001)}
    with tempfile.TemporaryDirectory(prefix="sbw-speed-") as work:
        rows = run_speed(templates, args.quick, Path(work),
                         progress=lambda text: print(f"benchmarks: {text}", file=sys.stderr, flush=True))
    command = shlex.join([*PROG.split(), *argv])
    document = {"command": command, "machine": machine,
                "load_average": {"before": [round(x, 2) for x in load_before],
                                 "after": [round(x, 2) for x in os.getloadavg()]},
                "wall_time_s": round(time.perf_counter() - started, 1), "speed": rows}
    args.out.write_text(json.dumps(document, indent=1) + "\n", encoding="utf-8")
    table = format_rows(rows)
    args.doc.write_text(f"# Speed table\n\n`{command}` on {machine.get('git_commit', '?')}, load average before "
                        f"{document['load_average']['before']}, after {document['load_average']['after']} "
                        f"({document['wall_time_s']} s).\n\n{table}\n", encoding="utf-8")
    print(table)
    print(f"\nwall time {document['wall_time_s']} s -> {args.out}, {args.doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
