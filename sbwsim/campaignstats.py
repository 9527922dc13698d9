"""Statistics of a campaign's cells, each with a confidence interval.

* Rates (detection, isolation): Wilson score interval.
* Event rates per hour (confirmed false alarms, non-ok episodes): exact Poisson (Garwood)
  interval from the chi-square quantiles, over the summed run time.
* :func:`quantile`: numpy's linear-interpolation quantile that copes with ``inf`` (``sbw-quality``,
  the virtual-sensor summary, the benchmarks).
* Quantiles of delays and rmse: percentile bootstrap, seeded per cell (SHA-256 of the campaign
  seed and the cell), so the interval is the same whatever order the runs finished in.

A fault that is never detected (isolated) counts as an infinite delay, as in ``sbw-quality``: a
quantile or bound that reaches into the misses is ``inf`` (shown "never", JSON ``null``).
"""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
from scipy.stats import chi2, norm

CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 1000
#: Stands in for a miss (infinite delay) inside the bootstrap; results past it are ``inf``.
_MISS = 1e300


def wilson(successes: int, trials: int, confidence: float = CONFIDENCE) -> tuple[float, float] | None:
    """Wilson score interval of a proportion; None without trials."""
    if trials == 0:
        return None
    z = float(norm.ppf(0.5 + confidence / 2.0))
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z / (1 + z * z / trials) * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials))
    return max(0.0, centre - half), min(1.0, centre + half)


def poisson_rate(events: int, exposure_h: float, confidence: float = CONFIDENCE) -> dict | None:
    """Events per hour over ``exposure_h`` hours with its exact (Garwood) interval; None without exposure."""
    if exposure_h <= 0.0:
        return None
    alpha = 1.0 - confidence
    low = 0.0 if events == 0 else float(chi2.ppf(alpha / 2, 2 * events)) / 2.0
    high = float(chi2.ppf(1 - alpha / 2, 2 * events + 2)) / 2.0
    return {"value": events / exposure_h, "low": low / exposure_h, "high": high / exposure_h, "events": events}


def cell_seed(campaign_seed: int, cell: dict) -> int:
    """The bootstrap seed of ``cell``: 64 bits of SHA-256(campaign seed, cell as canonical JSON)."""
    text = f"{campaign_seed}:{json.dumps(cell, sort_keys=True, separators=(',', ':'))}"
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little")


def quantile(values: list[float], q: float) -> float | None:
    """Linear-interpolation quantile (numpy's default) that copes with ``inf``; None if empty."""
    xs = sorted(values)
    if not xs:
        return None
    position = q * (len(xs) - 1)
    low, high = xs[math.floor(position)], xs[math.ceil(position)]
    return low if low == high else low + (high - low) * (position - math.floor(position))


def _finite(value: float) -> float:
    return math.inf if value >= _MISS / 10 else float(value)


def quantile_ci(values: list[float], q: float, seed: int, resamples: int = BOOTSTRAP_RESAMPLES,
                confidence: float = CONFIDENCE) -> dict | None:
    """Quantile ``q`` (numpy's linear interpolation) of ``values`` (``inf`` = miss) with a bootstrap interval."""
    if not values:
        return None
    data = np.array([_MISS if math.isinf(v) else v for v in values], dtype=float)
    estimate = _finite(float(np.quantile(data, q)))
    rng = np.random.default_rng(seed)
    draws = np.quantile(data[rng.integers(0, data.size, size=(resamples, data.size))], q, axis=1)
    alpha = 1.0 - confidence
    low, high = np.quantile(draws, [alpha / 2, 1 - alpha / 2])
    return {"value": estimate, "low": _finite(float(low)), "high": _finite(float(high))}


def proportion(successes: int, trials: int) -> dict | None:
    """``successes / trials`` with its Wilson interval (:func:`wilson`); None without trials."""
    interval = wilson(successes, trials)
    if interval is None:
        return None
    return {"value": successes / trials, "low": interval[0], "high": interval[1], "successes": successes,
            "trials": trials}


def cell_statistics(cell: dict, records: list[dict], campaign_seed: int) -> dict:
    """The statistics of one cell (axis values ``cell``) over its run ``records``."""
    faults = [fault for record in records for fault in record["metrics"]["faults"]]
    detection = [math.inf if f["detection_delay_s"] is None else f["detection_delay_s"] for f in faults]
    isolation = [math.inf if f["isolation_delay_s"] is None else f["isolation_delay_s"] for f in faults]
    rmse = [f["rmse_rel"] for f in faults if f["rmse_rel"] is not None]
    hours = sum(record["metrics"]["duration_s"] for record in records) / 3600.0
    seed = cell_seed(campaign_seed, cell)
    return {
        "cell": cell, "runs": len(records), "injections": len(faults),
        "detection_rate": proportion(sum(f["detected"] for f in faults), len(faults)),
        "detection_median_s": quantile_ci(detection, 0.5, seed),
        "detection_p90_s": quantile_ci(detection, 0.9, seed + 1),
        "isolation_rate": proportion(sum(f["isolated"] for f in faults), len(faults)),
        "isolation_median_s": quantile_ci(isolation, 0.5, seed + 2),
        "isolation_p90_s": quantile_ci(isolation, 0.9, seed + 3),
        "rmse_median": quantile_ci(rmse, 0.5, seed + 4),
        "false_alarms_per_h": poisson_rate(sum(r["metrics"]["false_alarms"] for r in records), hours),
        "non_ok_episodes_per_h": poisson_rate(sum(len(r["metrics"]["non_ok_episodes"]) for r in records), hours),
    }


def group_cells(runs: list[tuple[dict, dict]]) -> list[tuple[dict, list[dict]]]:
    """``(cell without seed, records)`` per distinct cell of ``(cell, record)`` pairs, in first-seen order."""
    groups: dict[str, tuple[dict, list[dict]]] = {}
    for cell, record in runs:
        key = {name: value for name, value in cell.items() if name != "seed"}
        groups.setdefault(json.dumps(key, sort_keys=True), (key, []))[1].append(record)
    return list(groups.values())


def jsonable(value: object) -> object:
    """``value`` with every ``inf`` replaced by None (JSON ``null``: "never")."""
    if isinstance(value, float) and math.isinf(value):
        return None
    if isinstance(value, dict):
        return {key: jsonable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(item) for item in value]
    return value
