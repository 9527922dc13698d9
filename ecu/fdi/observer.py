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

Closed forms (start-up, issue 9): with ``C = I`` the pole placement has the unique solution
``L = A - diag(p)`` (the poles in ascending order, as ``scipy.signal.place_poles`` orders them:
its full-rank branch ``K = B^+ (diag(p) - A^T)`` with ``B = C^T = I``), so ``N = diag(n)`` exactly,
and with a diagonal ``N`` and ``Q`` the Lyapunov equation is ``P_ij = -Q_ij / (n_i + n_j)``.  Both
agree with ``place_poles`` and ``solve_continuous_lyapunov`` to 1e-12 (checked over several
calibrations' grids in tests/unit/test_fdi_tables.py; on the development machine to the bit); any
other ``C`` or ``N`` goes through SciPy, imported on first use.  :func:`design_observers`
designs a whole speed grid in one batched pass.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from ecu.fdi.parameters import ObserverCalibration
from ecu.fdi.model import DiscreteSbwModel, SbwModel, discretize_models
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
        return design_observers((model,), tuning, source)[0]


def design_observers(models: Sequence[SbwModel], tuning: ObserverCalibration,
                     source: str = "<calibration>") -> tuple[ObserverDesign, ...]:
    """:meth:`ObserverDesign.design` for every model (one per grid speed) in one batched pass.

    Parameters
    ----------
    models : sequence of SbwModel
        The continuous models, each with 4 states and 4 outputs.
    tuning : ObserverCalibration
        Period, poles, ``Q``, ``rho`` and ``kappa``, the same for every model.
    source : str
        Named in the errors (the calibration file).

    Returns
    -------
    tuple of ObserverDesign
        In the order of ``models``.

    Raises
    ------
    ConfigError
        Naming the bound that failed, by how much, and the speed (the first failing one).
    """
    period = tuning.period_s
    if not 0.5e-3 <= period <= 50e-3:
        raise ConfigError(f"observer.period_s = {period!r} s is outside [0.0005, 0.05] s", source)
    poles = np.asarray(tuning.poles_rad_per_s, dtype=float)
    if len(set(poles.tolist())) != poles.size:
        raise ConfigError(f"observer.poles_rad_per_s = {tuning.poles_rad_per_s!r} must be distinct", source)
    a_mat = np.stack([model.a_matrix for model in models])
    c_mat = np.stack([model.c_matrix for model in models])
    speeds = [model.speed_m_per_s for model in models]
    gain_l = _place_poles(a_mat, c_mat, poles)              # eig(A - L C) = poles
    n_matrix = a_mat - gain_l @ c_mat                       # N = A - L C
    q_matrix = np.diag(tuning.lyapunov_q)
    p_matrix = _lyapunov(n_matrix, q_matrix)                # N^T P + P N = -Q
    p_matrix = 0.5 * (p_matrix + p_matrix.transpose(0, 2, 1))
    p_min = np.linalg.eigvalsh(p_matrix).min(axis=1)
    if (p_min <= 0.0).any():
        i = int(np.argmax(p_min <= 0.0))
        raise ConfigError(f"Lyapunov solution P is not positive definite at V = {speeds[i]!r} m/s (smallest "
                          f"eigenvalue {p_min[i]:.3g}, limit > 0)", source)
    injection = np.linalg.solve(p_matrix, c_mat.transpose(0, 2, 1))   # lambda = P^{-1} C^T
    lambda_max = np.abs(np.linalg.eigvals(injection)).max(axis=1)
    rho = tuning.injection_gain
    kappa = tuning.boundary_layer_factor
    if kappa < MIN_BOUNDARY_LAYER_FACTOR:
        lam = float(lambda_max[0])
        raise ConfigError(
            f"observer.boundary_layer_factor = {kappa!r} is below the limit {MIN_BOUNDARY_LAYER_FACTOR} "
            f"(delta = {kappa * rho * lam * period:.4g} < rho lambda_max T_s = "
            f"{rho * lam * period:.4g} at V = {speeds[0]!r} m/s): the discrete observer would chatter", source)
    delta = kappa * rho * lambda_max * period              # delta = kappa rho lambda_max T_s
    discrete = discretize_models(models, period)
    t_psi = period * np.stack([d.psi for d in discrete])
    phi = np.stack([d.phi for d in discrete])
    linear_gain = gain_l + injection * (rho / delta)[:, None, None]   # inside the layer v = (rho/delta) e
    closed = phi - t_psi @ linear_gain @ c_mat
    radius = np.abs(np.linalg.eigvals(closed)).max(axis=1)
    if (radius >= 1.0).any():
        i = int(np.argmax(radius >= 1.0))
        raise ConfigError(
            f"discrete observer unstable at observer.period_s = {period!r} s: spectral radius "
            f"{radius[i]:.4f} exceeds the limit 1 by {radius[i] - 1.0:.4f} at V = {speeds[i]!r} m/s "
            f"(poles {tuning.poles_rad_per_s!r})", source)
    return tuple(ObserverDesign(discrete[i], gain_l[i], p_matrix[i], injection[i], rho, float(delta[i]),
                                float(radius[i]))
                 for i in range(len(models)))


def _place_poles(a_mat: np.ndarray, c_mat: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """``L`` with ``eig(A - L C) = poles`` for a stack of ``(A, C)``: the dual ``place_poles(A^T, C^T)``.

    ``C = I``: ``L = A - diag(sorted poles)`` (place_poles' own full-rank branch, see the module
    docstring); otherwise SciPy's YT algorithm per matrix.
    """
    eye = np.eye(a_mat.shape[-1])
    if c_mat.shape[-2:] == eye.shape and (c_mat == eye).all():
        return a_mat - np.diag(np.sort(poles))
    import scipy.signal

    return np.stack([scipy.signal.place_poles(a.T, c.T, poles).gain_matrix.T for a, c in zip(a_mat, c_mat)])


def _lyapunov(n_matrix: np.ndarray, q_matrix: np.ndarray) -> np.ndarray:
    """``P`` with ``N^T P + P N = -Q`` for a stack of ``N``.

    Diagonal ``N`` and ``Q``: ``P_ij = -Q_ij / (n_i + n_j)``; otherwise SciPy's Bartels-Stewart.
    """
    diagonal = np.einsum("sii->si", n_matrix)
    q_diagonal = not (q_matrix - np.diag(np.diag(q_matrix))).any()
    if q_diagonal and not (n_matrix - diagonal[:, :, None] * np.eye(n_matrix.shape[-1])).any():
        return -q_matrix / (diagonal[:, :, None] + diagonal[:, None, :])
    import scipy.linalg

    return np.stack([scipy.linalg.solve_continuous_lyapunov(n.T, -q_matrix) for n in n_matrix])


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

    def advance(self, z: np.ndarray, torque_n_m: float, friction_n_m: float, y: np.ndarray) -> tuple[np.ndarray, bool]:
        """:meth:`step` with ``u = [torque_n_m, friction_n_m]``, returning only ``(z_next, sliding)``
        (what the ECU's period needs)."""
        z_next, out = self.step(z, np.array([torque_n_m, friction_n_m]), y)
        return z_next, out.sliding
