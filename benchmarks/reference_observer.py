"""Straightforward numpy reference of one sliding mode observer step (the product must agree).

Same equations as :mod:`ecu.fdi.observer`, written plainly and with its own discretisation:

    e[k]   = y[k] - C z[k]                                  output error (C = I)
    v[k]   = e[k] / (||e[k]||_2 + delta)                    eq. (21), unit-vector form, v / rho
    nu[k]  = L e[k] + rho lambda v[k]                       total injection [state units / s]
    z[k+1] = Phi z[k] + Gamma u[k] + T_s Psi nu[k]

``Phi``, ``Gamma`` and ``T_s Psi`` come from one matrix exponential of the augmented matrix

    expm( [[A, B, I], [0, 0, 0], [0, 0, 0]] T_s ) = [[Phi, Gamma, T_s Psi], [0, I, 0], [0, 0, I]]

(independent of :meth:`ecu.fdi.model.SbwModel.discretize`, which exponentiates ``[[A, I], [0, 0]]``).
The gains ``L``, ``lambda``, ``rho`` and ``delta`` are taken from the design under test.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg

from ecu.fdi.observer import ObserverDesign


@dataclasses.dataclass(frozen=True)
class ReferenceStep:
    """Result of one reference step (same meaning as :class:`ecu.fdi.observer.ObserverOutput`)."""

    z_next: np.ndarray
    injection: np.ndarray
    output_error: np.ndarray
    sliding: bool


class ReferenceObserver:
    """The observer step of the design, computed with ``np.linalg.norm`` and plain products."""

    def __init__(self, design: ObserverDesign) -> None:
        continuous = design.model.continuous
        a, b = continuous.a_matrix, continuous.b_matrix
        n, m = a.shape[0], b.shape[1]
        period = design.period_s
        augmented = np.zeros((2 * n + m, 2 * n + m))
        augmented[:n, :n] = a
        augmented[:n, n:n + m] = b
        augmented[:n, n + m:] = np.eye(n)
        exponential = scipy.linalg.expm(augmented * period)
        self.phi = exponential[:n, :n]
        self.gamma = exponential[:n, n:n + m]
        self.t_psi = exponential[:n, n + m:]
        self.c = continuous.c_matrix
        self.gain_l = design.gain_l
        self.injection_map = design.injection_map
        self.rho = design.injection_gain
        self.delta = design.boundary_layer

    def step(self, z: np.ndarray, u: np.ndarray, y: np.ndarray) -> ReferenceStep:
        """One period: ``z[k], u[k], y[k] -> z[k+1]`` and the injection of period ``k``."""
        error = y - self.c @ z
        norm = np.linalg.norm(error)
        v = error / (norm + self.delta)
        injection = self.gain_l @ error + self.rho * (self.injection_map @ v)
        z_next = self.phi @ z + self.gamma @ u + self.t_psi @ injection
        return ReferenceStep(z_next, injection, error, bool(norm < self.delta))
