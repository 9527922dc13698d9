"""Files of one ``sbw-sim`` run: the trace as CSV and the metrics as JSON.

CSV columns (SI units, one row per ECU period)::

    time_s,
    true_sideslip_rad, true_yaw_rate_rad_per_s, true_steering_angle_rad, true_steering_rate_rad_per_s,
    est_sideslip_rad, est_yaw_rate_rad_per_s, est_steering_angle_rad, est_steering_rate_rad_per_s,
    true_<fault>, est_<fault>, state_<fault>     for each fault of ecu.fdi.model.FAULT_NAMES
    candidates                                   fault names joined with '+', empty when none

``state_<fault>`` holds the :class:`ecu.fdi.monitor.FaultState` label (``ok``, ``suspected``,
``confirmed``, ``not_isolable``, ``not_estimable``).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from sbwsim.lockstep import STATE_FIELDS, Trace

#: Label of each fault-state code, indexed by the code.
STATE_LABELS = tuple(state.label for state in sorted(FaultState))


def trace_columns() -> list[str]:
    """Return the CSV header of a trace, in column order."""
    columns = ["time_s"]
    columns += [f"true_{field}" for field in STATE_FIELDS]
    columns += [f"est_{field}" for field in STATE_FIELDS]
    for name in FAULT_NAMES:
        columns += [f"true_{name}", f"est_{name}", f"state_{name}"]
    columns.append("candidates")
    return columns


def write_trace_csv(trace: Trace, path: Path) -> None:
    """Write ``trace`` to ``path`` as CSV (see the module docstring for the columns).

    Parameters
    ----------
    trace:
        The run to write.
    path:
        Destination file; its directory must exist.
    """
    numeric = [trace.time_s[:, None], trace.true_state, trace.estimated_state]
    numeric += [np.column_stack([trace.truth[name], trace.reconstructed[name]]) for name in FAULT_NAMES]
    text = np.char.mod("%.9g", np.column_stack(numeric)).tolist()
    labels = {name: [STATE_LABELS[code] for code in trace.states[name]] for name in FAULT_NAMES}
    fixed = 1 + 2 * len(STATE_FIELDS)
    with open(path, "w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream, lineterminator="\n")
        writer.writerow(trace_columns())
        for k, row in enumerate(text):
            out = row[:fixed]
            for i, name in enumerate(FAULT_NAMES):
                out += [row[fixed + 2 * i], row[fixed + 2 * i + 1], labels[name][k]]
            out.append("+".join(trace.candidates[k]))
            writer.writerow(out)


def read_trace_csv(path: Path) -> dict[str, list[str]]:
    """Read a trace CSV back as columns of strings keyed by header name.

    Parameters
    ----------
    path:
        A file written by :func:`write_trace_csv`.

    Returns
    -------
    dict
        ``{column: [cell, ...]}`` in file order.
    """
    with open(path, newline="", encoding="utf-8") as stream:
        reader = csv.reader(stream)
        header = next(reader)
        columns: dict[str, list[str]] = {name: [] for name in header}
        for row in reader:
            for name, cell in zip(header, row):
                columns[name].append(cell)
    return columns


def write_metrics_json(metrics: dict, command: str, path: Path) -> dict:
    """Write ``metrics`` plus a ``"command"`` field to ``path`` (indent 2); return what was written.

    Parameters
    ----------
    metrics:
        The dictionary of :meth:`Trace.metrics` (``metrics.json`` schema of :mod:`ecu.metrics`).
    command:
        The command line that produced the run.
    path:
        Destination file.
    """
    document = dict(metrics, command=command)
    with open(path, "w", encoding="utf-8") as stream:
        json.dump(document, stream, indent=2)
        stream.write("\n")
    return document
