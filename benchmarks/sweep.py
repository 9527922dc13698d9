"""Detection delay against false-alarm rate as a method's detection threshold varies.

Every method exposes a scalar detection statistic ``s[k]`` normalised so that 1 is its operating
threshold (:mod:`benchmarks.baselines.decision`; the ECU: ``max_j W_j / h_detect``).
For a multiplier ``c`` of the operating threshold:

* an *alarm* is an episode of ``s > c`` lasting at least the confirmation window ``w``
  (``confirm_s`` of the baselines' debounce, 0.5 s) that starts after the settling time;
* false-alarm rate: alarms per minute over the fault-free runs (``no-fault-60s``);
* detection delay: on a faulty run (``paper-fig8``), the start of the first alarm at or after the
  fault start minus the fault start (an episode already running counts from the fault start and
  must last ``w`` from there); a run without one is an infinite delay.

Only the detection statistic enters (isolation does not), the same rule for every method.
"""

from __future__ import annotations

import math

import numpy as np

from sbwsim.campaignstats import quantile

#: Multipliers of the operating threshold swept (1 = as benchmarked); down to 1e-4 because the
#: peak-based threshold of the pointwise eq. (22)/(24) lies orders of magnitude above its noise.
MULTIPLIERS = tuple(float(c) for c in np.geomspace(1e-4, 4.0, 24))


def episodes(above: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) indices of the runs of True in ``above``."""
    padded = np.concatenate(([False], np.asarray(above, dtype=bool), [False]))
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return edges[0::2], edges[1::2]


def alarm_count(statistic: np.ndarray, multiplier: float, window_steps: int, skip_steps: int) -> int:
    """Alarms (episodes of ``s > c`` of at least ``w`` periods) after ``skip_steps``."""
    starts, ends = episodes(np.asarray(statistic)[skip_steps:] > multiplier)
    return int(np.count_nonzero(ends - starts >= window_steps))


def alarm_delay(statistic: np.ndarray, multiplier: float, window_steps: int, skip_steps: int,
                start_step: int, period_s: float) -> float:
    """Delay [s] of the first alarm at or after ``start_step``; ``inf`` when none.

    An episode that began earlier counts from ``start_step`` and must then last ``w`` periods.
    """
    s = np.asarray(statistic)
    first = max(skip_steps, start_step)
    starts, ends = episodes(s[first:] > multiplier)
    for begin, end in zip(starts, ends):
        if end - begin >= window_steps:
            return float(begin) * period_s
    return math.inf


def sweep_fault_free(statistic: np.ndarray, window_steps: int, skip_steps: int,
                     multipliers: tuple[float, ...] = MULTIPLIERS) -> list[int]:
    """Alarm counts of one fault-free run, per multiplier."""
    return [alarm_count(statistic, c, window_steps, skip_steps) for c in multipliers]


def sweep_faulty(statistic: np.ndarray, window_steps: int, skip_steps: int, start_step: int,
                 period_s: float, multipliers: tuple[float, ...] = MULTIPLIERS) -> list[float]:
    """Detection delays [s] of one faulty run, per multiplier (``inf``: never)."""
    return [alarm_delay(statistic, c, window_steps, skip_steps, start_step, period_s) for c in multipliers]


def summarize_sweep(fault_free: list[dict], faulty: list[dict],
                    multipliers: tuple[float, ...] = MULTIPLIERS) -> list[dict]:
    """One curve per (method, period): per multiplier the FA rate and the delay median / p90.

    ``fault_free`` items: ``{"method", "period_s", "alarms": [...], "minutes": float}``;
    ``faulty`` items: ``{"method", "period_s", "delays": [...]}`` (None or inf: never).
    """
    keys = sorted({(r["method"], r["period_s"]) for r in fault_free} | {(r["method"], r["period_s"]) for r in faulty})
    curves = []
    for method, period in keys:
        free = [r for r in fault_free if (r["method"], r["period_s"]) == (method, period)]
        bad = [r for r in faulty if (r["method"], r["period_s"]) == (method, period)]
        minutes = sum(r["minutes"] for r in free)
        points = []
        for i, c in enumerate(multipliers):
            alarms = sum(r["alarms"][i] for r in free)
            delays = [math.inf if r["delays"][i] is None else r["delays"][i] for r in bad]
            points.append({
                "multiplier": c,
                "false_alarms_per_min": alarms / minutes if minutes > 0 else None,
                "delay_median_s": _finite(quantile(delays, 0.5)),
                "delay_p90_s": _finite(quantile(delays, 0.9)),
            })
        curves.append({"method": method, "period_s": period, "minutes": minutes,
                       "faulty_runs": len(bad), "points": points})
    return curves


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None
