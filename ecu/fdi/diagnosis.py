"""Detection and isolation: a bank of fault-set hypotheses scored by their consistency residuals.

Each hypothesis H (the empty set, each single fault, each well-posed pair at the current speed)
runs a :class:`~ecu.fdi.reconstruct.HypothesisEstimator`.  Its normalised consistency score is

    n_H[k] = (1 / |R_H|) sum_{i in R_H} (eps_H,i[k] / sigma_H,i)^2,    S_H = EWMA(n_H, window)

where ``sigma_H,i`` is the fault-free noise floor of row i of that residual, measured at
construction by a seeded noise-only run of the very same filters (so ``S_H ~ 1`` when H is
true), and ``R_H`` the rows the hypothesis leaves as a check.

* detection: ``S_empty > detection_threshold``;
* isolation: among hypotheses with ``S_H < consistency_threshold`` the smallest set wins if
  its score is clearly the best among sets of its size (ratio ``ambiguity_ratio``); otherwise,
  or when no well-posed hypothesis explains the data, the pattern is *not isolable* and the
  candidate set is reported.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from ecu.fdi.isolability import fault_set_posedness
from ecu.fdi.model import FAULT_NAMES, SbwModel
from ecu.fdi.noisefloor import residual_noise_floor
from ecu.fdi.observer import ObserverDesign
from ecu.fdi.reconstruct import ReconstructionTuning
from ecu.fdi.vectorbank import VectorisedReconstruction


#: Well posed but too ill-conditioned under the reference noise to be reported as isolated.
ILL_CONDITIONED = (("yaw_rate_sensor", "cornering_stiffness"),)


@dataclasses.dataclass(frozen=True)
class DiagnosisTuning:
    """Thresholds of the hypothesis test (dimensionless, in units of the noise floor)."""

    score_window_s: float = 0.2
    detection_threshold: float = 8.0
    consistency_threshold: float = 3.0
    relative_consistency: float = 0.1
    penalty: float = 3.0
    persistence_penalty: float = 0.5
    ambiguity_margin: float = 0.3


@dataclasses.dataclass(frozen=True)
class Diagnosis:
    """Outcome of one period.

    Attributes
    ----------
    detected : bool
        The fault-free hypothesis is rejected.
    isolated : tuple of str or None
        The isolated fault set, when there is exactly one convincing explanation.
    candidates : tuple of str
        Faults that may be present when the pattern is not isolable (empty otherwise).
    scores : dict
        ``S_H`` per hypothesis (for traces and tests).
    """

    detected: bool
    isolated: tuple[str, ...] | None
    candidates: tuple[str, ...]
    scores: dict[tuple[str, ...], float]


def hypothesis_bank(model: SbwModel) -> list[tuple[str, ...]]:
    """The empty set, every single fault and every pair.

    Well-posed pairs can be isolated; the ill-posed and ill-conditioned ones (see
    :func:`ill_posed_pairs`) are kept as *ambiguous* explanations: when one of them explains the
    data best, the verdict is "not isolable" with its faults as candidates, never one of them.
    """
    bank: list[tuple[str, ...]] = [()]
    bank += [(name,) for name in FAULT_NAMES]
    bank += list(itertools.combinations(FAULT_NAMES, 2))
    return bank


def ill_posed_pairs(model: SbwModel) -> list[tuple[str, ...]]:
    """Pairs that cannot be told apart at the model's speed (e.g. dC_af with f_delta), plus the
    ill-conditioned ones (dC_af with f_gamma: separable only through the aligning-torque row)."""
    return [pair for pair in itertools.combinations(FAULT_NAMES, 2)
            if not fault_set_posedness(model, pair).well_posed or pair in ILL_CONDITIONED]


class HypothesisBank:
    """Run every hypothesis estimator and decide, one period at a time."""

    def __init__(self, design: ObserverDesign, reconstruction: ReconstructionTuning,
                 tuning: DiagnosisTuning, noise_sigma: tuple[float, float, float, float]) -> None:
        self.design = design
        self.tuning = tuning
        self.reconstruction = reconstruction
        model = design.model
        self.hypotheses = hypothesis_bank(model.continuous)
        self.ill_posed = ill_posed_pairs(model.continuous)
        self.engine = VectorisedReconstruction(self.hypotheses, model, reconstruction)
        self.estimators = [HypothesisView(self.engine, index) for index in range(len(self.hypotheses))]
        self._ewma = 1.0 - math.exp(-model.period_s / tuning.score_window_s)
        self.row_sigma, self.weights = residual_noise_floor(design, self.hypotheses, reconstruction, noise_sigma)
        # rows each hypothesis leaves as a check (the others it absorbs), and their count
        self._check = self.row_sigma > 0.05 * self.row_sigma[0]
        self._check_count = self._check.sum(axis=1)
        self._sigma2 = np.where(self._check, self.row_sigma ** 2, 1.0)
        self.scores = np.ones(len(self.hypotheses))

    def reset(self) -> None:
        self.engine.reset()
        self.scores[:] = 1.0

    def restart_least_squares(self) -> None:
        """At a detected onset: restart every fit and compare the explanations afresh."""
        self.engine.restart_least_squares()
        self.scores[1:] = 1.0

    def step(self, r: np.ndarray, z: np.ndarray, u: np.ndarray | None = None,
             confirmed: frozenset[str] = frozenset()) -> Diagnosis:
        """Advance every hypothesis with the equivalent injection ``r`` and observer state ``z``
        of the same period (see :meth:`SlidingModeObserver.equivalent_injection`)."""
        engine = self.engine
        engine.step(r, z, self.weights, np.zeros(2) if u is None else u)
        variance = self._sigma2 + engine.parameter_variance_floor()
        normalised = ((engine.residual ** 2 / variance) * self._check).sum(axis=1) / np.maximum(self._check_count, 1)
        self.scores += self._ewma * (normalised - self.scores)
        return self._decide(confirmed)

    def idle(self) -> Diagnosis:
        """The first period after a (re)start: no equivalent injection yet."""
        return Diagnosis(False, None, (), {h: float(s) for h, s in zip(self.hypotheses, self.scores)})

    def _decide(self, confirmed: frozenset[str] = frozenset()) -> Diagnosis:
        """Penalised likelihood-ratio choice among the hypotheses.

        ``cost_H = S_H + penalty |H|``; the cheapest non-empty H is the explanation if it
        explains (``S_H`` below ``max(consistency_threshold, relative_consistency S_empty)``)
        and no hypothesis that is neither its subset nor its superset comes within
        ``ambiguity_margin`` of its cost.  Otherwise the pattern is not isolable and the
        faults of the close explanations are the candidates.
        """
        tuning = self.tuning
        scores = {h: float(s) for h, s in zip(self.hypotheses, self.scores)}
        if not self.scores[0] > tuning.detection_threshold:
            return Diagnosis(False, None, (), scores)
        costs = sorted((s + self._penalty(h, confirmed), h) for h, s in scores.items() if h)
        best_cost, best = costs[0]
        limit = best_cost * (1.0 + tuning.ambiguity_margin)
        rivals = [h for c, h in costs[1:] if c <= limit and not (set(h) <= set(best) or set(best) <= set(h))]
        bound = max(tuning.consistency_threshold, tuning.relative_consistency * float(self.scores[0]))
        if scores[best] < bound and not rivals and best not in self.ill_posed:
            return Diagnosis(True, best, (), scores)
        involved = set(best).union(*rivals)
        return Diagnosis(True, None, tuple(name for name in FAULT_NAMES if name in involved), scores)

    def _penalty(self, faults: tuple[str, ...], confirmed: frozenset[str]) -> float:
        """Complexity penalty: a fault already confirmed costs only ``persistence_penalty``
        (it is likely still there), a new one ``penalty``."""
        tuning = self.tuning
        known = sum(1 for name in faults if name in confirmed)
        return tuning.penalty * (len(faults) - known) + tuning.persistence_penalty * known

    def best_holding(self, name: str) -> "HypothesisView | None":
        """The estimator of the lowest-scoring well-posed hypothesis containing fault ``name``."""
        best = None
        for index, faults in enumerate(self.hypotheses):
            if name in faults and faults not in self.ill_posed:
                if best is None or self.scores[index] < self.scores[best]:
                    best = index
        return None if best is None else self.estimators[best]

    def magnitudes(self, faults: tuple[str, ...]) -> dict[str, float]:
        """Reconstructed magnitudes of ``faults`` from the estimator of exactly that set."""
        index = self.hypotheses.index(faults)
        return self.estimators[index].magnitudes()


class HypothesisView:
    """Read access to one hypothesis of the vectorised bank (magnitudes, theta, excitation)."""

    def __init__(self, engine: VectorisedReconstruction, index: int) -> None:
        self._engine = engine
        self.index = index
        self.faults = engine.hypotheses[index]

    def magnitudes(self) -> dict[str, float]:
        return self._engine.magnitudes(self.index)

    @property
    def theta(self) -> np.ndarray:
        return self._engine.theta[self.index]

    @property
    def excitation(self) -> np.ndarray:
        return self._engine.excitation[self.index]

    @property
    def residual(self) -> np.ndarray:
        return self._engine.residual[self.index]
