"""How close the ECU's virtual sensors (``EcuVirtualSensors``) come to the plant's truth.

Per injected sensor fault (``yaw_rate_sensor`` → the corrected yaw rate, ``steering_angle_sensor``
→ the corrected steering angle), over the fault window ``[start, end)`` of one run:

* ``rmse_corrected``: rms of (corrected − true) over the samples qualified ``corrected``
  [rad/s or rad];
* ``rmse_measured``: rms of (reading − true) over the same samples: what the vehicle would have
  used without the correction;
* ``rmse_available``: rms of (signal − true) over every sample qualified ``measured`` or
  ``corrected`` in the window: what a consumer that uses the signal whenever it is available
  gets, the faulty readings before the fault is detected included;
* ``corrected_fraction`` and ``not_available_fraction`` of the window's samples.

``None`` where no sample qualifies.  :func:`summarize_virtual` takes the median and p90 of each
over the runs of a (scenario, period, fault); :func:`format_virtual` prints them (``sbw-quality``
prints the table and writes the rows to its JSON report as ``virtual_sensors``).

``python -m sbwsim.virtualsensors REPORT.json [--update README.md]`` renders the README's
virtual-sensor block from such a report (``tests/contract/test_readme.py`` checks it is).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ecu.fdi.virtual import SENSOR_FAULTS, Qualifier
from sbwbus.readmeblock import block, print_or_update
from sbwsim.campaignstats import quantile

#: The corrected signal of each sensor fault: (signal name, index in the state, unit).
SIGNAL_OF_FAULT = {fault: (signal, index, "rad/s" if signal == "yaw_rate" else "rad")
                   for signal, (fault, index) in SENSOR_FAULTS.items()}
STATISTICS = ("rmse_corrected", "rmse_measured", "rmse_available", "corrected_fraction",
              "not_available_fraction")


def _rms(errors: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(errors ** 2))) if errors.size else None


def virtual_sensor_metrics(trace) -> list[dict]:
    """One entry per injected sensor fault of ``trace`` (a :class:`~sbwsim.lockstep.Trace`)."""
    entries = []
    for fault in trace.scenario.faults:
        if fault.target not in SIGNAL_OF_FAULT:
            continue
        signal, index, unit = SIGNAL_OF_FAULT[fault.target]
        window = (trace.time_s >= fault.start_s) & (trace.time_s < fault.end_s)
        qualifier = trace.virtual_qualifiers[signal]
        corrected = window & (qualifier == Qualifier.CORRECTED)
        available = window & (qualifier != Qualifier.NOT_AVAILABLE)
        true = trace.true_state[:, index]
        count = int(np.count_nonzero(window))
        entries.append({
            "target": fault.target, "signal": signal, "unit": unit, "start": fault.start_s,
            "end": fault.end_s, "samples": count,
            "rmse_corrected": _rms(trace.virtual[signal][corrected] - true[corrected]),
            "rmse_measured": _rms(trace.measured_state[corrected, index] - true[corrected]),
            "rmse_available": _rms(trace.virtual[signal][available] - true[available]),
            "corrected_fraction": float(np.count_nonzero(corrected)) / count if count else None,
            "not_available_fraction": float(np.count_nonzero(window & ~available)) / count if count else None,
        })
    return entries


def summarize_virtual(records: list[dict]) -> list[dict]:
    """One row per (scenario, period, sensor fault) of the run ``records`` that carry
    ``"virtual_sensors"`` entries: median and p90 of each of :data:`STATISTICS`."""
    groups: dict[tuple[str, float, str], list[dict]] = {}
    for record in records:
        for entry in record.get("virtual_sensors", ()):
            key = (record["scenario"], record["period_s"], entry["target"])
            groups.setdefault(key, []).append(entry)
    rows = []
    for (scenario, period, target), entries in groups.items():
        row = {"scenario": scenario, "period_s": period, "fault": target, "signal": entries[0]["signal"],
               "unit": entries[0]["unit"], "injections": len(entries)}
        for name in STATISTICS:
            values = [entry[name] for entry in entries if entry[name] is not None]
            row[f"{name}_median"] = quantile(values, 0.5)
            row[f"{name}_p90"] = quantile(values, 0.9)
        rows.append(row)
    return rows


def _cell(value: float | None, percent: bool = False) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{value * 100:.1f}" if percent else f"{value:.2e}"


def format_virtual(rows: list[dict]) -> str:
    """Fixed-width table of :func:`summarize_virtual` rows (rms in the signal's unit)."""
    head = (f"{'scenario':<26}{'period':>7}  {'signal':<15}{'unit':<6}{'runs':>5}"
            f"{'corr_med':>10}{'corr_p90':>10}{'raw_med':>10}{'avail_med':>10}{'corr%':>7}{'n/a%':>7}")
    lines = [head]
    for row in rows:
        lines.append(
            f"{row['scenario']:<26}{row['period_s'] * 1000:>5g}ms  {row['signal']:<15}{row['unit']:<6}"
            f"{row['injections']:>5}{_cell(row['rmse_corrected_median']):>10}"
            f"{_cell(row['rmse_corrected_p90']):>10}{_cell(row['rmse_measured_median']):>10}"
            f"{_cell(row['rmse_available_median']):>10}{_cell(row['corrected_fraction_median'], True):>7}"
            f"{_cell(row['not_available_fraction_median'], True):>7}")
    return "\n".join(lines)


BEGIN = "<!-- virtual-sensors:begin (generated by python -m sbwsim.virtualsensors) -->"
END = "<!-- virtual-sensors:end -->"


def render(path: Path) -> str:
    """Markdown for the README from the ``sbw-quality`` report at ``path``."""
    document = json.loads(Path(path).read_text())
    rows = document["virtual_sensors"]
    machine = document["machine"]
    return "\n".join([
        f"Measured by `{document['command']}` ({len(document['runs'])} runs on {machine['cpu_count']} CPUs, "
        f"commit `{(document['git_commit'] or 'unknown')[:10]}`, report `{Path(path).as_posix()}`); rms "
        "over the fault window in the signal's unit, median (`corr_med`) and p90 over the runs: `corr` the "
        "corrected signal where qualified corrected, `raw` the reading over the same samples, `avail` "
        "the signal wherever it is not qualified not-available (the faulty reading before detection "
        "included); `corr%` and `n/a%` of the window's samples:",
        "", "```", format_virtual(rows), "```"])


def readme_block(text: str) -> str:
    """The README's text between the markers (stripped)."""
    return block(text, BEGIN, END)


def main(argv: list[str] | None = None) -> int:
    """Print the block rendered from ``REPORT.json``, or write it into ``--update FILE``."""
    return print_or_update(argv, lambda args: render(Path(args[0])), BEGIN, END,
                           prog="python -m sbwsim.virtualsensors", inputs="REPORT.json", nargs=1)


if __name__ == "__main__":
    raise SystemExit(main())
