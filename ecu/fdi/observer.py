"""Discrete-time sliding mode observer with equivalent output injection (paper section 3, corrected).

Continuous design (eq. 7, 11, 13, 14, 21):

    z' = A z + B u + L e_y + lambda v,        e_y = y - C z
    N = A - L C,   N^T P + P N = -Q,   lambda = P^{-1} C^T
    v = rho e_y / (||e_y|| + delta)           (unit-vector form, Euclidean norm, eq. 21)

Discrete implementation on the exact ZOH of the plant (model.md, "Discrete time"):

    nu[k]   = L e[k] + lambda v[k]                          total injection [state units / s]
    z[k+1]  = Phi z[k] + Gamma u[k] + T_s Psi nu[k]

In sliding ``nu`` is the equivalent output injection: ``nu ~ M_m Delta - A M_s f_s + M_s f_s'``.
The boundary layer must satisfy ``delta >= kappa rho lambda_max T_s`` with ``kappa >= 1``:
below that the discrete observer falls into a period-2 limit cycle.  Both this rule and the
stability of the discrete error dynamics are checked at construction.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.linalg
import scipy.signal

from ecu.fdi.parameters import ObserverCalibration
from ecu.fdi.model import DiscreteSbwModel, SbwModel
from sbwbus.errors import ConfigError

#: Smallest boundary-layer factor kappa accepted (model.md: below ~0.5 the loop chatters).
MIN_BOUNDARY_LAYER_FACTOR = 1.0


@dataclasses.dataclass(frozen=True)
class ObserverDesign:
    """Gains of the sliding mode observer, all derived at construction.

    Attributes
    ----------
    model : DiscreteSbwModel
        The discretised nominal model (carries ``period_s``).
    gain_l : (4, 4) ndarray
        Luenberger gain ``L`` placing ``eig(A - L C)`` at the calibrated poles [1/s].
    lyapunov_p : (4, 4) ndarray
        ``P`` solving ``N^T P + P N = -Q`` (positive definite).
    injection_map : (4, 4) ndarray
        ``lambda = P^{-1} C^T``.
    injection_gain : float
        ``rho``.
    boundary_layer : float
        ``delta`` of eq. (21), in output units.
    spectral_radius : float
        Of the discrete error dynamics inside the boundary layer (< 1).
    """

    model: DiscreteSbwModel
    gain_l: np.ndarray
    lyapunov_p: np.ndarray
    injection_map: np.ndarray
    injection_gain: float
    boundary_layer: float
    spectral_radius: float

    @property
    def period_s(self) -> float:
        return self.model.period_s

    @classmethod
    def design(cls, model: SbwModel, tuning: ObserverCalibration, source: str = "<calibration>") -> "ObserverDesign":
        """Place poles, solve the Lyapunov equation, check boundary layer and stability.

        Raises
        ------
        ConfigError
            Naming the bound that failed and by how much.
        """
        period = tuning.period_s
        if not 0.5e-3 <= period <= 50e-3:
            raise ConfigError(f"observer.period_s = {period!r} s is outside [0.0005, 0.05] s", source)
        poles = np.asarray(tuning.poles_rad_per_s, dtype=float)
        if len(set(poles.tolist())) != poles.size:
            raise ConfigError(f"observer.poles_rad_per_s = {tuning.poles_rad_per_s!r} must be distinct", source)
        placed = scipy.signal.place_poles(model.a_matrix.T, model.c_matrix.T, poles)
        gain_l = placed.gain_matrix.T                        # L = K^T of the dual problem
        n_matrix = model.a_matrix - gain_l @ model.c_matrix  # N = A - L C
        q_matrix = np.diag(tuning.lyapunov_q)
        p_matrix = scipy.linalg.solve_continuous_lyapunov(n_matrix.T, -q_matrix)  # N^T P + P N = -Q
        p_matrix = 0.5 * (p_matrix + p_matrix.T)
        p_min = float(np.linalg.eigvalsh(p_matrix).min())
        if p_min <= 0.0:
            raise ConfigError(f"Lyapunov solution P is not positive definite (smallest eigenvalue {p_min:.3g})", source)
        injection = np.linalg.solve(p_matrix, model.c_matrix.T)  # lambda = P^{-1} C^T
        lambda_max = float(np.abs(np.linalg.eigvals(injection)).max())
        rho = tuning.injection_gain
        kappa = tuning.boundary_layer_factor
        if kappa < MIN_BOUNDARY_LAYER_FACTOR:
            raise ConfigError(
                f"observer.boundary_layer_factor = {kappa!r} is below the limit {MIN_BOUNDARY_LAYER_FACTOR} "
                f"(delta = {kappa * rho * lambda_max * period:.4g} < rho lambda_max T_s = "
                f"{rho * lambda_max * period:.4g}): the discrete observer would chatter", source)
        delta = kappa * rho * lambda_max * period          # delta = kappa rho lambda_max T_s
        discrete = model.discretize(period)
        t_psi = period * discrete.psi
        linear_gain = gain_l + injection * (rho / delta)     # inside the layer v = (rho/delta) e
        closed = discrete.phi - t_psi @ linear_gain @ model.c_matrix
        radius = float(np.abs(np.linalg.eigvals(closed)).max())
        if radius >= 1.0:
            raise ConfigError(
                f"discrete observer unstable at observer.period_s = {period!r} s: spectral radius "
                f"{radius:.4f} exceeds the limit 1 by {radius - 1.0:.4f} (poles {tuning.poles_rad_per_s!r})",
                source)
        return cls(discrete, gain_l, p_matrix, injection, rho, delta, radius)


@dataclasses.dataclass(frozen=True)
class ObserverOutput:
    """One observer step: the output error ``e_y`` and the injection ``nu`` (state units / s)."""

    output_error: np.ndarray
    injection: np.ndarray
    sliding: bool


class SlidingModeObserver:
    """Step function of the discrete sliding mode observer; the state ``z`` is explicit.

    ``step(z, u, y) -> (z_next, ObserverOutput)`` with ``u = [tau_s, tau_f]`` [N m].
    """

    def __init__(self, design: ObserverDesign) -> None:
        self.design = design
        model = design.model
        self._phi = model.phi
        self._gamma = model.gamma
        self._t_psi = model.period_s * model.psi
        self._gain_l = design.gain_l
        self._lambda_rho = design.injection_map * design.injection_gain
        self._delta = design.boundary_layer

    def equivalent_injection(self, previous: ObserverOutput, error: np.ndarray) -> np.ndarray:
        """Discrete equivalent injection of period k-1, once ``e[k]`` is known [state units].

        ``r[k-1] = T_s Psi nu[k-1] + e[k] - Phi e[k-1]``.  Inside a boundary layer the observer
        leaves part of the fault in the output error (``e`` does not reach 0: with a fast
        steering mode, ``|Phi44|`` close to the per-period gain, the injection alone shows only
        ~70 % of a damping fault at 10 ms).  The correction term is exactly that remainder, so
        ``r`` is what the ideal sliding mode (``e = 0``) would inject: the reconstruction uses it.
        """
        return self._t_psi @ previous.injection + error - self._phi @ previous.output_error

    def initial_state(self, y: np.ndarray) -> np.ndarray:
        """Start on the measurement: ``z[0] = y[0]`` (C = I)."""
        return np.array(y, dtype=float)

    def step(self, z: np.ndarray, u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, ObserverOutput]:
        error = y - z                                            # e_y = y - C z
        norm = math.sqrt(float(error @ error))
        v = error / (norm + self._delta)                         # v / rho = e_y / (||e_y|| + delta)
        injection = self._gain_l @ error + self._lambda_rho @ v  # nu = L e_y + lambda v
        z_next = self._phi @ z + self._gamma @ u + self._t_psi @ injection  # z+ = Phi z + Gamma u + T Psi nu
        return z_next, ObserverOutput(error, injection, norm < self._delta)
