"""The product's sliding mode observer step, compiled (:func:`ecu.fdi.kernel.observer_step`).

Same design, state and outputs as :class:`~ecu.fdi.observer.SlidingModeObserver` (its numpy
oracle, equal to 1e-12).
"""

from __future__ import annotations

import numpy as np

from ecu.fdi import kernel
from ecu.fdi.observer import ObserverOutput, SlidingModeObserver


class CompiledSlidingModeObserver(SlidingModeObserver):
    """:class:`SlidingModeObserver` whose ``step`` is one compiled call."""

    def __init__(self, design) -> None:
        super().__init__(design)
        self._delta = float(self._delta)
        # [Phi, Gamma (2 columns, zero-padded), T Psi, L, lambda rho]: the kernel's ``matrices``
        self._matrices = np.zeros((5, 4, 4))
        self._matrices[0] = self._phi
        self._matrices[1, :, :2] = self._gamma
        self._matrices[2] = self._t_psi
        self._matrices[3] = self._gain_l
        self._matrices[4] = self._lambda_rho

    def step(self, z: np.ndarray, u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, ObserverOutput]:
        out = np.empty((3, 4))
        sliding = kernel.observer_step(np.ascontiguousarray(z, dtype=float), np.ascontiguousarray(y, dtype=float),
                                       float(u[0]), float(u[1]), self._matrices, self._delta, out)
        return out[0], ObserverOutput(out[1], out[2], bool(sliding))

    def advance(self, z: np.ndarray, torque_n_m: float, friction_n_m: float, y: np.ndarray) -> tuple[np.ndarray, bool]:
        """:meth:`step` with ``u = [torque_n_m, friction_n_m]``, returning only ``(z_next, sliding)``:
        one compiled call, no output object (``z`` and ``y`` contiguous float arrays)."""
        out = np.empty((3, 4))
        sliding = kernel.observer_step(z, y, torque_n_m, friction_n_m, self._matrices, self._delta, out)
        return out[0], sliding
