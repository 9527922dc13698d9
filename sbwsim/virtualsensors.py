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
over the runs of a (scenario, period, fault); :func:`format_virtual` prints them.
"""

from __future__ import annotations

import math

import numpy as np

from ecu.fdi.virtual import SENSOR_FAULTS, Qualifier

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
            "corrected_fraction": np.count_nonzero(corrected) / count if count else None,
            "not_available_fraction": np.count_nonzero(window & ~available) / count if count else None,
        })
    return entries


def _quantile(values: list[float], q: float) -> float | None:
    return float(np.quantile(values, q)) if values else None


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
            row[f"{name}_median"] = _quantile(values, 0.5)
            row[f"{name}_p90"] = _quantile(values, 0.9)
        rows.append(row)
    return rows


def _cell(value: float | None, scale: float = 1.0, digits: int = 4) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value * scale:.{digits}f}"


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
            f"{_cell(row['rmse_available_median']):>10}{_cell(row['corrected_fraction_median'], 100, 1):>7}"
            f"{_cell(row['not_available_fraction_median'], 100, 1):>7}")
    return "\n".join(lines)
