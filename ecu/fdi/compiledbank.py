"""The product's filter bank: :class:`~ecu.fdi.bank.FilterBank` with its period in compiled kernels.

Same state, roles, seeding and results as the numpy bank (its test oracle, equal to 1e-9); the
time and measurement updates of all filters and the fresh-filter seeding each run in one
:mod:`ecu.fdi.kernel` call, the model interpolated inside the call.

The per-filter arrays are stored in the kernels' structure-of-arrays layout (filter index last:
``mean_t (13, F)``, ``cov_t (13, 13, F)``, ...) and shown with the numpy bank's shapes
(``mean (F, 13)``, ``cov (F, 13, 13)``, ...) as transposed *views*: reading, indexing and
assigning through ``bank.cov[...]`` works as on the numpy bank and writes the kernels' arrays.
"""

from __future__ import annotations

import numpy as np

from ecu.fdi import kernel
from ecu.fdi.bank import FilterBank
from ecu.fdi.sensitivity import DiscreteFamily, SpeedGrid


def _soa_property(name: str, doc: str) -> property:
    """``bank.<name>``: the numpy bank's shape ``(F, ...)`` as a view of ``bank.<name>_t``
    (``(..., F)``, C-contiguous); assigning stores a contiguous transposed copy."""
    stored = f"{name}_t"

    def get(self) -> np.ndarray:
        return np.moveaxis(getattr(self, stored), -1, 0)

    def set(self, value: np.ndarray) -> None:
        setattr(self, stored, np.ascontiguousarray(np.moveaxis(np.asarray(value, dtype=float), 0, -1)))

    return property(get, set, doc=doc)


class CompiledFilterBank(FilterBank):
    """:class:`FilterBank` whose ``predict``/``update``/``seed_fresh`` run compiled."""

    mean = _soa_property("mean", "(F, 13) view of ``mean_t`` (13, F).")
    cov = _soa_property("cov", "(F, 13, 13) view of ``cov_t`` (13, 13, F).")
    gain_mask = _soa_property("gain_mask", "(F, 13) view of ``gain_mask_t`` (13, F).")
    innovation = _soa_property("innovation", "(F, 4) view of ``innovation_t`` (4, F).")
    info_gain = _soa_property("info_gain", "(F, 13) view of ``info_gain_t`` (13, F).")

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._r_diag = np.ascontiguousarray(np.diag(self._r))
        self._fresh = np.ascontiguousarray(self.fresh, dtype=np.int64)
        self.hypothesis_of = np.ascontiguousarray(self.hypothesis_of, dtype=np.int64)

    def _run(self, y: np.ndarray, torque_n_m: float, grid: tuple, i: int, w: float, update: bool) -> None:
        kernel.bank_step(self.mean_t, self.cov_t, self.gain_mask_t, self._q, self.hypothesis_of, self.in_use,
                         grid[0], grid[1], grid[2], grid[3], i, w, float(torque_n_m), float(self.friction_n_m),
                         float(self.friction_band_rad_per_s), float(self.period_s), y, self._r_diag,
                         self.loglik, self.innovation_t, self.info_gain_t, update)

    @staticmethod
    def _family_arrays(family: DiscreteFamily) -> tuple:
        return (family.phi[None], family.gamma[None], family.d_phi[None], family.d_gamma[None])

    def predict(self, torque_n_m: float, family: DiscreteFamily) -> None:
        self._run(self._r_diag, torque_n_m, self._family_arrays(family), 0, 0.0, False)

    def update(self, y: np.ndarray) -> None:
        raise NotImplementedError("the compiled bank updates inside step(): call step() or step_at()")

    def step(self, y_next: np.ndarray, torque_n_m: float, family: DiscreteFamily) -> None:
        self._run(np.ascontiguousarray(y_next, dtype=float), torque_n_m, self._family_arrays(family), 0, 0.0, True)

    def step_at(self, y_next: np.ndarray, torque_n_m: float, grid: SpeedGrid, speed_m_per_s: float) -> None:
        i, w = grid.index(speed_m_per_s)
        self._run(np.ascontiguousarray(y_next, dtype=float), torque_n_m, (grid.phi, grid.gamma, grid.d_phi, grid.d_gamma), i, w, True)

    def predict_at(self, torque_n_m: float, grid: SpeedGrid, speed_m_per_s: float) -> None:
        i, w = grid.index(speed_m_per_s)
        self._run(self._r_diag, torque_n_m, (grid.phi, grid.gamma, grid.d_phi, grid.d_gamma), i, w, False)

    def seed_fresh(self) -> None:
        kernel.seed_fresh(self.mean_t, self.cov_t, self._fresh, self._onset)
