"""Which fault sets can be reconstructed at the current speed: invariant zeros of the fault system.

A fault set F = S (sensor faults) + P (multiplicative faults, as free additive signals) acts on
the output as ``y = x + M_s f``, ``x' = A x + M_m[:, P] Delta``.  The Rosenbrock pencil loses
rank at ``s`` exactly when

    T(s) [f; Delta] = [(s I - A) M_s[:, S],  M_m[:, P]] [f; Delta] = 0

has a non-zero solution.  The set is *well posed* when ``T(s)`` has full column rank for every
``s`` with ``Re(s) >= 0``; a zero at 0 (e.g. any set with both dC_af and f_delta: a steering-angle
bias looks exactly like a cornering-stiffness change) or in the right half plane makes it
ill-posed.  The zeros depend on V, so they are computed for the speed in use.

SciPy is imported on first use, not with the module: a core built from cached tables never
needs it (start-up, issue 9).
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence

import numpy as np

from ecu.fdi.model import FAULT_NAMES, SbwModel

_RANK_TOL = 1e-9
#: LAPACK workspace of ``dggev`` per pencil size, queried once (as scipy.linalg.eigvals does).
_GGEV_LWORK: dict[int, int] = {}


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


def _finite_pencil_eigvals(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The finite eigenvalues ``w`` of ``a v = w b v`` (LAPACK ``dggev``), in LAPACK's order.

    The same call and the same arithmetic as ``scipy.linalg.eigvals(a, b)`` followed by
    ``np.isfinite``, without its per-call validation (a few hundred pencils per start-up).
    """
    from scipy.linalg import LinAlgError
    from scipy.linalg.lapack import dggev

    n = a.shape[0]
    lwork = _GGEV_LWORK.get(n)
    if lwork is None:
        query = dggev(a, b, lwork=-1)
        lwork = _GGEV_LWORK[n] = int(query[-2][0].real.astype(np.int_))
    alphar, alphai, beta, _, _, _, info = dggev(a, b, 0, 0, lwork, 0, 0)
    if info != 0:
        raise LinAlgError(f"generalized eig algorithm (ggev) failed: info = {info} (limit 0)")
    alpha = alphar + 1j * alphai
    nonzero = beta != 0
    values = alpha[nonzero] / beta[nonzero]
    return values[np.isfinite(values)]


def fault_set_posedness(model: SbwModel, faults: tuple[str, ...], tolerance: float = 1e-6) -> FaultSetPosedness:
    """Invariant zeros of the fault set ``faults`` at the model's speed."""
    return fault_set_posedness_many((model,), faults, tolerance)[0]


def fault_set_posedness_many(models: Sequence[SbwModel], faults: tuple[str, ...], tolerance: float = 1e-6
                             ) -> tuple[FaultSetPosedness, ...]:
    """:func:`fault_set_posedness` of one fault set at every model (one per grid speed).

    Every sub-pencil's rank and every candidate zero's check is one batched SVD over all models
    (each matrix gets the same LAPACK call as alone); the generalized eigenvalues are one
    ``dggev`` per non-constant sub-pencil.

    Parameters
    ----------
    models : sequence of SbwModel
        The nominal models, one per grid speed.
    faults : tuple of str
        Names from :data:`~ecu.fdi.model.FAULT_NAMES`.
    tolerance : float
        A zero with ``Re(s) >= -tolerance`` makes the set ill-posed.

    Returns
    -------
    tuple of FaultSetPosedness
        In the order of ``models``.
    """
    pencils = [_pencil(model, faults) for model in models]
    t0 = np.stack([t for t, _ in pencils])
    t1 = np.stack([t for _, t in pencils])
    k = t0.shape[2]
    probe = t0 + (0.37 + 0.51j) * t1        # a generic point: its rank is the normal rank
    scale = np.array([max(np.linalg.norm(a), np.linalg.norm(b), 1e-300) for a, b in pencils])
    deficient = np.linalg.matrix_rank(probe, tol=_RANK_TOL * scale) < k
    combos = [list(rows) for rows in itertools.combinations(range(4), k)]
    # a constant sub-pencil has no finite eigenvalue (LAPACK's beta is exactly 0): is it singular
    # for all s?
    constant = np.array([[not t1[i][rows].any() for rows in combos] for i in range(len(models))], dtype=bool)
    singular = np.zeros(constant.shape, dtype=bool)
    where = np.nonzero(constant)
    if where[0].size:
        subs = np.stack([t0[i][combos[j]] for i, j in zip(*where)])
        singular[where] = np.linalg.matrix_rank(subs, tol=_RANK_TOL * scale[where[0]]) < k
    candidates: list[list[complex]] = []
    for i in range(len(models)):
        found: list[complex] = []
        if not deficient[i]:
            for j, rows in enumerate(combos):
                if not constant[i, j]:                     # det(T0 + s T1) = 0 on the sub-pencil
                    found.extend(complex(value) for value in _finite_pencil_eigvals(t0[i][rows], -t1[i][rows]))
                elif singular[i, j]:
                    found.append(0j)
        candidates.append(found)
    owners = [i for i, found in enumerate(candidates) for _ in found]
    sigmas = iter(())
    if owners:
        points = np.array([s for found in candidates for s in found])
        sigmas = iter(np.linalg.svd(t0[owners] + points[:, None, None] * t1[owners], compute_uv=False))
    results = []
    for i, found in enumerate(candidates):
        if deficient[i]:
            results.append(FaultSetPosedness(faults, (), True, False))
            continue
        zeros: list[complex] = []
        for s in found:
            sigma = next(sigmas)
            if sigma[-1] <= 1e-8 * max(sigma[0], 1e-300) and not any(abs(s - z) < 1e-6 for z in zeros):
                zeros.append(s)
        results.append(FaultSetPosedness(faults, tuple(zeros), False, all(z.real < -tolerance for z in zeros)))
    return tuple(results)
