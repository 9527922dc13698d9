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
        self._scratch = (np.empty(4), np.empty(4))            # e_y and nu of :meth:`advance` (not returned)

    def step(self, z: np.ndarray, u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, ObserverOutput]:
        z_next, error, injection = np.empty(4), np.empty(4), np.empty(4)
        sliding = kernel.observer_step(np.ascontiguousarray(z, dtype=float), np.ascontiguousarray(y, dtype=float),
                                       float(u[0]), float(u[1]), self._phi, self._gamma, self._t_psi, self._gain_l,
                                       self._lambda_rho, self._delta, z_next, error, injection)
        return z_next, ObserverOutput(error, injection, bool(sliding))

    def advance(self, z: np.ndarray, torque_n_m: float, friction_n_m: float, y: np.ndarray) -> tuple[np.ndarray, bool]:
        """:meth:`step` with ``u = [torque_n_m, friction_n_m]``, returning only ``(z_next, sliding)``:
        one compiled call, no output object (``z`` and ``y`` contiguous float arrays)."""
        z_next = np.empty(4)
        error, injection = self._scratch
        sliding = kernel.observer_step(z, y, torque_n_m, friction_n_m, self._phi, self._gamma, self._t_psi,
                                       self._gain_l, self._lambda_rho, self._delta, z_next, error, injection)
        return z_next, sliding
