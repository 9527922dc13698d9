"""Aggregation of the detection records and the two tables (plain text and Markdown).

Detection rows reuse :func:`sbwsim.quality.summarize` per method (a missed detection or
isolation counts as an infinite delay; rmse over the isolated runs only) and add

* ``wrong_runs``: runs in which a fault that was not injected got ``confirmed`` (a false alarm
  of :func:`ecu.metrics.score`, e.g. a misisolation during the fault);
* ``isolation_rate``: injections whose own fault got ``confirmed`` before its end;
* ``not_isolable`` (from ``summarize``): runs that at least once reported the fault among the
  candidates of a not-isolable pattern, transient ones at an onset included (the right answer,
  held, for ``ill-posed-caf-delta-bias``).
"""

from __future__ import annotations

import math

from sbwsim.quality import summarize

SPEED_HEAD = ("benchmark", "median", "p99", "unit", "baseline", "base med", "base p99", "target", "verdict", "detail")
DETECTION_HEAD = ("scenario", "period", "fault", "method", "det_med", "det_p90", "isolated", "rmse_med%",
                  "FA/min", "wrong", "not_isol")


def summarize_detection(records: list[dict], methods: tuple[str, ...], scenarios: tuple[str, ...]) -> list[dict]:
    """One row per (scenario, period, fault, method), methods adjacent, in the given orders."""
    rows = []
    for method in methods:
        mine = [r for r in records if r["method"] == method]
        for row in summarize(mine):
            runs = [r for r in mine if r["scenario"] == row["scenario"] and r["period_s"] == row["period_s"]]
            row["method"] = method
            row["wrong_runs"] = sum(1 for r in runs if r["metrics"]["false_alarms"] > 0)
            rows.append(row)
    order = {name: i for i, name in enumerate(scenarios)}
    rank = {name: i for i, name in enumerate(methods)}
    return sorted(rows, key=lambda r: (order.get(r["scenario"], len(order)), -r["period_s"],
                                       str(r["fault"]), rank[r["method"]]))


def _number(value: float | None, scale: float = 1.0, digits: int = 3, missing: str = "-") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return missing
    return f"{value * scale:.{digits}f}"


def detection_cells(row: dict) -> tuple[str, ...]:
    """The cells of one detection row."""
    never = "never" if row["fault"] else "-"
    rmse = row["rmse_median"]
    return (row["scenario"], f"{row['period_s'] * 1000:g}ms", row["fault"] or "-", row["method"],
            _number(row["detection_median"], missing=never), _number(row["detection_p90"], missing=never),
            f"{row['isolated']}/{row['injections']}" if row["fault"] else "-",
            "-" if rmse is None else (f"{rmse * 100:.1f}" if rmse < 100 else f"{rmse * 100:.2g}"),
            f"{row['false_alarms_per_min']:.2f}", f"{row['wrong_runs']}/{row['runs']}",
            f"{row['not_isolable']}/{row['runs']}")


def speed_cells(row: dict) -> tuple[str, ...]:
    """The cells of one speed row (``detail``: overruns, rates, memory)."""
    baseline = row.get("baseline") or {}
    detail = row.get("note", "")
    median, p99 = _number(row.get("median"), digits=2), _number(row.get("p99"), digits=2)
    if "overrun_percent" in row:
        detail = f"overruns {row['overruns']}/{row['slots']} ({row['overrun_percent']:.2f} %), max {row['max']:.0f} µs"
    elif "steps_per_s" in row:
        median = f"{row['steps_per_s']:,.0f}"
        detail = f"{row['frames_per_s']:,.0f} frames/s; {row['note']}"
    elif "end_mib" in row:
        median = f"{row['end_mib']:.1f}"
        detail = (f"start {row['start_mib']:.1f}, end {row['end_mib']:.1f}, max {row['max_mib']:.1f} MiB, "
                  f"growth after 10 % {row['growth_after_10pct_mib']:+.2f} MiB; {row['note']}")
    return (row["name"], median, p99, row["unit"], baseline.get("name") or "",
            _number(baseline.get("median"), digits=2, missing=""), _number(baseline.get("p99"), digits=2, missing=""),
            row.get("target") or "", row.get("verdict") or "", detail)


def text_table(head: tuple[str, ...], lines: list[tuple[str, ...]]) -> str:
    """Left-aligned columns separated by two spaces."""
    rows = [head, *lines]
    widths = [max(len(line[i]) for line in rows) for i in range(len(head))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(line, widths)).rstrip() for line in rows)


def markdown_table(head: tuple[str, ...], lines: list[tuple[str, ...]]) -> str:
    """A GitHub Markdown table (``|`` in cells escaped)."""
    def row(cells):
        return "| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |"
    return "\n".join([row(head), row(tuple("---" for _ in head)), *map(row, lines)])


def format_speed(rows: list[dict], markdown: bool = False) -> str:
    lines = [speed_cells(row) for row in rows]
    return markdown_table(SPEED_HEAD, lines) if markdown else text_table(SPEED_HEAD, lines)


def format_detection(rows: list[dict], markdown: bool = False) -> str:
    lines = [detection_cells(row) for row in rows]
    return markdown_table(DETECTION_HEAD, lines) if markdown else text_table(DETECTION_HEAD, lines)


def format_thresholds(thresholds: dict[str, dict[str, list[float]]], channels: dict[str, tuple[str, ...]]) -> str:
    """One line per (period, method): the calibrated thresholds by channel."""
    lines = []
    for period, by_method in thresholds.items():
        for method, values in by_method.items():
            pairs = ", ".join(f"{name}={value:.4g}" for name, value in zip(channels[method], values))
            lines.append(f"{float(period) * 1000:g} ms {method}: {pairs}")
    return "\n".join(lines)
