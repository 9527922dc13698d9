"""The README's quality section, rendered from ``sbw-quality`` JSON reports (never typed by hand).

``python -m sbwsim.qualityreport out/quality-10ms.json [more.json ...] [--update README.md]``
merges the reports' summary rows, re-checks the targets of :data:`sbwsim.quality.TARGETS` on
the merged rows, and prints (or writes between the README's quality markers) the commands,
commit, machine, the table (delays, isolation and clearing p90, max cycles, stale
confirmations, rmse, false alarms and non-ok episodes per minute) and the PASS/FAIL/INFO/SKIP
lines.  A ``--mismatch-sweep`` report adds its totals, the runs that flagged anything and the
sweep's two targets.  Reports written before a statistic existed show ``n/a`` in the table and
SKIP ("not in report") for its targets.
"""

from __future__ import annotations

import json
from pathlib import Path

from sbwbus.readmeblock import print_or_update
from sbwsim.quality import (TARGETS, evaluate, format_sweep, format_table, format_verdict, sweep_targets,
                            verdict_counts)

BEGIN = "<!-- quality:begin -->"
END = "<!-- quality:end -->"


def render(paths: list[Path]) -> str:
    """Markdown for the reports at ``paths``."""
    documents = [json.loads(path.read_text()) for path in paths]
    rows = [row for document in documents for row in document["summary"]]
    sweeps = [document["sweep"] for document in documents if "sweep" in document]
    lines = ["Measured by:", ""]
    for path, document in zip(paths, documents):
        machine = document["machine"]
        lines.append(f"* `{document['command']}` — {len(document['runs'])} runs in "
                     f"{document['wall_time_s']:.0f} s on {machine['cpu_count']} CPUs "
                     f"({machine['platform']}, Python {machine['python']}), commit "
                     f"`{(document['git_commit'] or 'unknown')[:10]}`, report `{path}`")
    results = []
    if rows or not sweeps:
        results = evaluate(TARGETS, rows)
        lines += ["", "```", format_table(rows), "", *map(format_verdict, results), "```"]
    for sweep in sweeps:
        periods = tuple(row["period_s"] for row in sweep["summary"])
        sweep_results = evaluate(sweep_targets(periods), sweep["summary"])
        results += sweep_results
        lines += ["", f"Mismatch sweep ({sweep['duration_s']:g} s fault-free drives of `{sweep['base']}` at "
                      f"{', '.join(f'{v:g}' for v in sweep['speeds_m_per_s'])} m/s, every sign pattern of "
                      f"±{sweep['fraction'] * 100:g} % on {', '.join(sweep['parameters'])}):",
                  "", "```", format_sweep(sweep, flagged_only=True), "", *map(format_verdict, sweep_results), "```"]
    lines += ["", verdict_counts(results) + "."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the section rendered from the report files, or write it into ``--update FILE``."""
    return print_or_update(argv, lambda args: render([Path(arg) for arg in args]), BEGIN, END,
                           prog="python -m sbwsim.qualityreport", inputs="REPORT.json")


if __name__ == "__main__":
    raise SystemExit(main())
