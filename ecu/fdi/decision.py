"""Sequential decisions on the bank's log-likelihoods: detect, isolate, clear -- thresholds from rates.

With ``l_0[k]`` the log-likelihood of the no-fault filter and ``l_j[k]`` that of hypothesis j's
active filter (running since its estimated onset ``tau_j``), the statistic of j is the CUSUM of
the Bayes factor, with a restart whenever a filter started *now* does better::

    W_j[k] = max( W_j[k-1] + l_j[k] - l_0[k],      (continue: onset tau_j stays)
                  l_j,fresh[k] - l_0[k] )          (restart: onset tau_j = k)

``W_j`` is the log-likelihood ratio of "fault set j since tau_j" against "no fault", with the
fault magnitudes integrated over their prior (the filter's marginal likelihood: the complexity
penalty is built in).  The pre-onset state of every fresh filter is the no-fault filter's, so all
hypotheses share what was known before the onset.

Thresholds from the declared rates (``M`` hypotheses including the empty one, period ``T``)::

    h_detect  = ln( (M - 1) * 3600 / (T * false_alarms_per_hour) )   (Lorden: ARL_0 >= e^h per CUSUM)
    h_exclude = ln( (M - 2) / mis_isolation_probability )           (Wald, M - 2 rivals)
    h_isolate = h_exclude + ln( separation_window_s / T )           (union over the onset candidates)
    h_clear   = ln( 3600 / (T * false_clears_per_hour) )

* **detected** when ``max_j W_j >= h_detect``;
* **confirmed** hypothesis j: ``W_j >= h_detect``, ``W_j - W_i >= h_isolate`` for every rival i
  that is neither a subset nor a superset of j and for every non-empty strict subset (the extra
  fault is justified), and no ill-posed superset S can still hide a fault of at least the declared
  ``minimum_fault`` (its expected separation ``1/2 (g_min / sigma_g)^2 < h_exclude``);
* **cleared** when the end statistic of the verdict, the same CUSUM of the "faults gone since
  tau_end" filter against the verdict's filter, reaches ``h_clear``: states and magnitudes return
  to ok / 0 together;
* **not isolable** and **not estimable** come from one rule, the separation the current excitation
  can give within ``horizon_s``: two explanations whose log-likelihood gap is projected to stay
  below ``h_isolate`` (or a best explanation that is not well posed) are not isolable; a confirmed
  multiplicative fault whose expected separation from "gone", ``1/2 theta^2 I_rate horizon``, is
  below ``h_clear`` is not estimable (magnitude held).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np


@dataclasses.dataclass(frozen=True)
class DecisionTuning:
    """Declared rates and horizons of the sequential test.

    Attributes
    ----------
    false_alarms_per_hour : float
        Declared rate of detections in fault-free driving [1/h].
    mis_isolation_probability : float
        Declared probability of confirming a wrong hypothesis.
    false_clears_per_hour : float
        Declared rate of clearing a fault that is still present [1/h].
    horizon_s : float
        Horizon of the expected-separation rule [s].
    separation_window_s : float
        Averaging window of the observed separation rates [s].
    minimum_fault : (4,) tuple
        Smallest fault an ill-posed superset must be able to rule out (order FAULT_NAMES;
        rad/s, rad, fraction, fraction).
    max_coast_s : float
        Longest input gap the filters predict through before the core restarts them [s].
    """

    false_alarms_per_hour: float = 1.0
    mis_isolation_probability: float = 0.01
    false_clears_per_hour: float = 1.0
    horizon_s: float = 2.0
    separation_window_s: float = 0.5
    minimum_fault: tuple[float, float, float, float] = (0.01, 0.003, 0.15, 0.2)
    max_coast_s: float = 0.5


@dataclasses.dataclass(frozen=True)
class Thresholds:
    """The thresholds [nats] derived from :class:`DecisionTuning` (see the module docstring).

    ``isolate`` bounds an *observed* log-likelihood gap, a maximum over the onsets each CUSUM
    may pick within the separation window (a union bound over those ``N = window / T_s``
    candidates); ``exclude`` bounds an *expected* separation (no maximum taken)."""

    detect: float
    isolate: float
    clear: float
    exclude: float

    @classmethod
    def from_rates(cls, tuning: DecisionTuning, hypotheses: int, period_s: float) -> "Thresholds":
        if hypotheses < 2:
            raise ValueError(f"hypotheses = {hypotheses!r}: the bank needs the empty set and at least one fault")
        alternatives = hypotheses - 1
        detect = math.log(alternatives * 3600.0 / (period_s * tuning.false_alarms_per_hour))
        exclude = math.log(max(alternatives - 1, 1) / tuning.mis_isolation_probability)
        onsets = max(1, round(tuning.separation_window_s / period_s))
        clear = math.log(3600.0 / (period_s * tuning.false_clears_per_hour))
        return cls(detect, exclude + math.log(onsets), clear, exclude)


def cusum_restart(score: np.ndarray | float, continued: np.ndarray | float, restarted: np.ndarray | float):
    """One step of the CUSUM with restart.

    ``W[k] = max(W[k-1] + continued, restarted)`` where ``continued = l_active - l_reference`` and
    ``restarted = l_fresh - l_reference``; returns ``(W[k], restart)`` with ``restart`` True where
    the fresh filter (onset now) won and must replace the active one.
    """
    cont = np.asarray(score, dtype=float) + continued
    rest = np.asarray(restarted, dtype=float)
    restart = rest > cont
    return np.where(restart, rest, cont), restart


def is_subset(a: tuple[str, ...], b: tuple[str, ...]) -> bool:
    """``a`` is a strict subset of ``b``."""
    return set(a) < set(b)


def confirmable(j: int, scores: np.ndarray, hypotheses: list[tuple[str, ...]], ill_posed: np.ndarray,
                hidden: Callable[[int], bool], thresholds: Thresholds) -> bool:
    """Whether hypothesis ``j`` can be confirmed on the statistics ``scores`` (``W``).

    ``hidden(i)`` is True when the ill-posed superset i can still hide a fault of the minimum
    size beyond those of ``j`` (its expected separation is below ``h_isolate``).
    """
    if j == 0 or ill_posed[j] or not scores[j] >= thresholds.detect:
        return False
    mine = hypotheses[j]
    for i in range(1, len(hypotheses)):
        if i == j:
            continue
        other = hypotheses[i]
        if is_subset(mine, other):
            if scores[i] - scores[j] >= thresholds.isolate:
                return False
            if ill_posed[i] and hidden(i):
                return False
        elif scores[j] - scores[i] < thresholds.isolate:
            return False
    return True
