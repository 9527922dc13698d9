"""Exact two-sided confidence intervals of :mod:`benchmarks.rates`: Poisson rates (Garwood) and
binomial proportions (Clopper-Pearson)."""

from __future__ import annotations

from scipy import stats

CONFIDENCE = 0.95


def garwood(events: int, exposure: float, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Exact (Garwood) two-sided interval of a Poisson rate: ``events`` over ``exposure`` (e.g. hours).

    ``[chi2(a/2; 2k) / 2, chi2(1 - a/2; 2k + 2) / 2] / T``; the lower bound is 0 for ``k = 0``
    (then the upper is ``-ln(a/2) / T``, 3.689 / T at 95 %).
    """
    if events < 0 or not exposure > 0.0:
        raise ValueError(f"garwood: events = {events!r} must be >= 0 and exposure = {exposure!r} > 0")
    alpha = 1.0 - confidence
    lower = 0.0 if events == 0 else float(stats.chi2.ppf(alpha / 2.0, 2 * events)) / 2.0
    upper = float(stats.chi2.ppf(1.0 - alpha / 2.0, 2 * events + 2)) / 2.0
    return lower / exposure, upper / exposure


def clopper_pearson(successes: int, trials: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Exact (Clopper-Pearson) two-sided interval of a binomial proportion ``successes / trials``.

    Beta quantiles ``[B(a/2; k, n - k + 1), B(1 - a/2; k + 1, n - k)]``, 0 and 1 at the ends
    (``k = 0``: upper ``1 - (a/2)^(1/n)``).
    """
    if trials <= 0 or not 0 <= successes <= trials:
        raise ValueError(f"clopper_pearson: need 0 <= successes = {successes!r} <= trials = {trials!r}, trials > 0")
    alpha = 1.0 - confidence
    lower = 0.0 if successes == 0 else float(stats.beta.ppf(alpha / 2.0, successes, trials - successes + 1))
    upper = 1.0 if successes == trials else float(stats.beta.ppf(1.0 - alpha / 2.0, successes + 1,
                                                                 trials - successes))
    return lower, upper

