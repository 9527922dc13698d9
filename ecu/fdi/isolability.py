"""Which fault sets can be reconstructed at the current speed: invariant zeros of the fault system.

A fault set F = S (sensor faults) + P (multiplicative faults, as free additive signals) acts on
the output as ``y = x + M_s f``, ``x' = A x + M_m[:, P] Delta``.  The Rosenbrock pencil loses
rank at ``s`` exactly when

    T(s) [f; Delta] = [(s I - A) M_s[:, S],  M_m[:, P]] [f; Delta] = 0

has a non-zero solution.  The set is *well posed* when ``T(s)`` has full column rank for every
``s`` with ``Re(s) >= 0``; a zero at 0 (e.g. any set with both dC_af and f_delta: a steering-angle
bias looks exactly like a cornering-stiffness change) or in the right half plane makes it
ill-posed.  The zeros depend on V, so they are computed for the speed in use.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import scipy.linalg

from ecu.fdi.model import FAULT_NAMES, SbwModel

_RANK_TOL = 1e-9


@dataclasses.dataclass(frozen=True)
class FaultSetPosedness:
    """Posedness of one fault set at one speed.

    Attributes
    ----------
    faults : tuple of str
        The fault set, in :data:`~ecu.fdi.model.FAULT_NAMES` order.
    zeros : tuple of complex
        Invariant zeros found (finite ones).
    normal_rank_deficient : bool
        ``T(s)`` is rank deficient for every ``s``: the set cannot be reconstructed at all.
    well_posed : bool
        Full normal rank and no zero with ``Re(s) >= -tolerance``.
    """

    faults: tuple[str, ...]
    zeros: tuple[complex, ...]
    normal_rank_deficient: bool
    well_posed: bool


def _pencil(model: SbwModel, faults: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(T0, T1)`` with ``T(s) = T0 + s T1``."""
    cols0, cols1 = [], []
    a = model.a_matrix
    for name in faults:
        index = FAULT_NAMES.index(name)
        if index < 2:                          # sensor fault: (s I - A) M_s e_j
            column = model.fault_map_sensor[:, index]
            cols0.append(-a @ column)
            cols1.append(column)
        else:                                  # multiplicative fault as a free additive signal
            cols0.append(model.fault_map_multiplicative[:, index - 2])
            cols1.append(np.zeros(4))
    return np.array(cols0).T, np.array(cols1).T


def fault_set_posedness(model: SbwModel, faults: tuple[str, ...], tolerance: float = 1e-6) -> FaultSetPosedness:
    """Invariant zeros of the fault set ``faults`` at the model's speed."""
    t0, t1 = _pencil(model, faults)
    k = t0.shape[1]
    probe = t0 + (0.37 + 0.51j) * t1        # a generic point: its rank is the normal rank
    scale = max(np.linalg.norm(t0), np.linalg.norm(t1), 1e-300)
    if np.linalg.matrix_rank(probe, tol=_RANK_TOL * scale) < k:
        return FaultSetPosedness(faults, (), True, False)
    candidates: list[complex] = []
    for rows in itertools.combinations(range(4), k):
        sub0, sub1 = t0[list(rows)], t1[list(rows)]
        for value in scipy.linalg.eigvals(sub0, -sub1):    # det(T0 + s T1) = 0 on the sub-pencil
            if np.isfinite(value):
                candidates.append(complex(value))
        if not sub1.any():                                 # constant sub-pencil: singular for all s?
            if np.linalg.matrix_rank(sub0, tol=_RANK_TOL * scale) < k:
                candidates.append(0j)
    zeros = []
    for s in candidates:
        sigma = np.linalg.svd(t0 + s * t1, compute_uv=False)
        if sigma[-1] <= 1e-8 * max(sigma[0], 1e-300) and not any(abs(s - z) < 1e-6 for z in zeros):
            zeros.append(s)
    well_posed = all(z.real < -tolerance for z in zeros)
    return FaultSetPosedness(faults, tuple(zeros), False, well_posed)
