"""Everything speed-dependent of the FDI core, for every speed of the calibrated grid.

For each grid speed ``V``: the discrete model family and its parameter sensitivities
(:class:`~ecu.fdi.sensitivity.SpeedGrid`), the observer design
(:class:`~ecu.fdi.observer.ObserverDesign`) and the posedness of every fault hypothesis
(:func:`~ecu.fdi.isolability.fault_set_posedness_many`).  A pure function of the calibration.

Start-up (issue 9): the whole grid is built in batched passes (one matrix exponential call for
all speeds and parameter steps, the observer gains in closed form, one SVD per sub-pencil
shape), and the tables convert to and from a flat mapping of numpy arrays
(:func:`to_arrays`, :func:`from_arrays`) that a cache outside this package stores
(:mod:`ecu.tablecache`).  :data:`FORMAT_VERSION` numbers the layout of that mapping.  No I/O here.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping

import numpy as np

from ecu.fdi.bank import hypotheses
from ecu.fdi.isolability import fault_set_posedness_many
from ecu.fdi.model import DiscreteSbwModel, SbwModel
from ecu.fdi.observer import ObserverDesign, design_observers
from ecu.fdi.parameters import EcuCalibration
from ecu.fdi.sensitivity import SpeedGrid

#: Version of the layout of :func:`to_arrays` (and of how the tables are computed): a cache of
#: another version is foreign.
FORMAT_VERSION = 1


def speed_grid(calibration: EcuCalibration) -> np.ndarray:
    """The calibrated speed grid ``min, min + step, ..., max`` [m/s]."""
    grid = calibration.speed_grid
    count = int(round((grid.max_m_per_s - grid.min_m_per_s) / grid.step_m_per_s)) + 1
    return np.linspace(grid.min_m_per_s, grid.min_m_per_s + (count - 1) * grid.step_m_per_s, count)


@dataclasses.dataclass(frozen=True)
class SpeedTables:
    """Everything speed-dependent, for every grid speed: model family, observer gains, posedness."""

    grid: SpeedGrid
    designs: tuple[ObserverDesign, ...]
    ill_posed: np.ndarray          # (speeds, hypotheses) bool, read-only
    calibration: EcuCalibration    # the one they were built for


def build_speed_tables(calibration: EcuCalibration) -> SpeedTables:
    """Build the :class:`SpeedTables` of a calibration (not memoised: see :func:`speed_tables`).

    Raises
    ------
    ConfigError
        From the observer design, naming the bound that failed.
    """
    speeds = speed_grid(calibration)
    period = calibration.observer.period_s
    grid = SpeedGrid(calibration, speeds, period)
    models = [SbwModel.from_calibration(calibration, v) for v in speeds]
    designs = design_observers(models, calibration.observer, calibration.source)
    ill = np.zeros((speeds.size, len(hypotheses())), dtype=bool)
    for j, hypothesis in enumerate(hypotheses()):
        if len(hypothesis) > 1:
            ill[:, j] = [not result.well_posed for result in fault_set_posedness_many(models, hypothesis)]
    ill.setflags(write=False)
    return SpeedTables(grid, designs, ill, calibration)


@functools.lru_cache(maxsize=4)
def speed_tables(calibration: EcuCalibration) -> SpeedTables:
    """The :class:`SpeedTables` of a calibration (a pure function of it, memoised per process:
    cores built from the same calibration share the read-only tables)."""
    return build_speed_tables(calibration)


def calibration_difference(first: EcuCalibration, second: EcuCalibration) -> str | None:
    """The first value in which two calibrations differ, as ``"section.field = a, not b"``;
    None when they hold the same values (wherever they were loaded from)."""
    for section in dataclasses.fields(first):
        if section.name == "source":
            continue
        part, other = getattr(first, section.name), getattr(second, section.name)
        for field in dataclasses.fields(part):
            mine, theirs = getattr(part, field.name), getattr(other, field.name)
            if mine != theirs:
                return f"{section.name}.{field.name} = {mine!r}, not {theirs!r}"
    return None


def check_tables(tables: SpeedTables, calibration: EcuCalibration) -> None:
    """Check that ``tables`` were built for ``calibration``'s values, grid and period.

    Raises
    ------
    ValueError
        Naming what does not match: the calibration, the grid or the period found and expected.
    """
    difference = calibration_difference(tables.calibration, calibration)
    if difference is not None:
        raise ValueError(f"speed tables built for {tables.calibration.source} with {difference} as in "
                         f"{calibration.source}")
    expected = speed_grid(calibration)
    speeds = tables.grid.speeds_m_per_s
    if speeds.shape != expected.shape or not np.array_equal(speeds, expected):
        raise ValueError(f"speed tables on {speeds.size} speeds {speeds[:1]}..{speeds[-1:]} m/s, expected the "
                         f"calibration's {expected.size} speeds {expected[:1]}..{expected[-1:]} m/s")
    period = calibration.observer.period_s
    periods = sorted({tables.grid.period_s, *(d.period_s for d in tables.designs)})
    if periods != [period]:
        raise ValueError(f"speed tables at period(s) {periods} s, expected the calibration's {period!r} s")
    if len(tables.designs) != speeds.size or tables.ill_posed.shape != (speeds.size, len(hypotheses())):
        raise ValueError(f"speed tables with {len(tables.designs)} designs and a posedness table of shape "
                         f"{tables.ill_posed.shape}, expected {speeds.size} and {(speeds.size, len(hypotheses()))}")


# name -> how to read it off a design (the continuous model, the discrete model, the design itself)
_MODEL_FIELDS = {"model_a": "a_matrix", "model_b": "b_matrix", "model_c": "c_matrix",
                 "model_m_m": "fault_map_multiplicative", "model_m_s": "fault_map_sensor",
                 "model_speed": "speed_m_per_s", "model_cg_to_front_axle": "cg_to_front_axle_m",
                 "model_coulomb_friction": "coulomb_friction_n_m", "model_friction_band": "friction_band_rad_per_s"}
_DISCRETE_FIELDS = {"discrete_period": "period_s", "discrete_phi": "phi", "discrete_psi": "psi",
                    "discrete_gamma": "gamma", "discrete_gamma_m": "gamma_m",
                    "discrete_phi_sensitivity": "phi_sensitivity", "discrete_gamma_sensitivity": "gamma_sensitivity"}
_DESIGN_FIELDS = {"design_gain_l": "gain_l", "design_lyapunov_p": "lyapunov_p",
                  "design_injection_map": "injection_map", "design_injection_gain": "injection_gain",
                  "design_boundary_layer": "boundary_layer", "design_spectral_radius": "spectral_radius"}
_GRID_FIELDS = {"grid_phi": "phi", "grid_gamma": "gamma", "grid_d_phi": "d_phi", "grid_d_gamma": "d_gamma"}
# per-speed shape of every float array (S leading); () is a scalar per speed
_SHAPES = {"model_a": (4, 4), "model_b": (4, 2), "model_c": (4, 4), "model_m_m": (4, 2), "model_m_s": (4, 2),
           "discrete_phi": (4, 4), "discrete_psi": (4, 4), "discrete_gamma": (4, 2), "discrete_gamma_m": (4, 2),
           "discrete_phi_sensitivity": (2, 4, 4), "discrete_gamma_sensitivity": (2, 4, 2),
           "design_gain_l": (4, 4), "design_lyapunov_p": (4, 4), "design_injection_map": (4, 4),
           "grid_phi": (4, 4), "grid_gamma": (4, 2), "grid_d_phi": (5, 4, 4), "grid_d_gamma": (5, 4, 2)}
#: Every array of :func:`to_arrays`.
ARRAY_NAMES = ("speeds", "period", "hypotheses", "ill_posed", *_GRID_FIELDS, *_MODEL_FIELDS, *_DISCRETE_FIELDS,
               *_DESIGN_FIELDS)


def _hypothesis_labels() -> np.ndarray:
    return np.array(["+".join(h) for h in hypotheses()])


def to_arrays(tables: SpeedTables) -> dict[str, np.ndarray]:
    """The tables as a flat mapping of numpy arrays (float64, bool and str only: no objects).

    Every per-speed field is stacked along a leading speed axis; :func:`from_arrays` rebuilds
    equal tables, to the bit.
    """
    designs = tables.designs
    arrays: dict[str, np.ndarray] = {
        "speeds": np.asarray(tables.grid.speeds_m_per_s, dtype=float),
        "period": np.array(tables.grid.period_s, dtype=float),
        "hypotheses": _hypothesis_labels(),
        "ill_posed": np.array(tables.ill_posed, dtype=bool),
    }
    for name, field in _GRID_FIELDS.items():
        arrays[name] = np.array(getattr(tables.grid, field), dtype=float)
    for fields, owner in ((_MODEL_FIELDS, lambda d: d.model.continuous), (_DISCRETE_FIELDS, lambda d: d.model),
                          (_DESIGN_FIELDS, lambda d: d)):
        for name, field in fields.items():
            arrays[name] = np.array([getattr(owner(d), field) for d in designs], dtype=float)
    return arrays


def from_arrays(calibration: EcuCalibration, arrays: Mapping[str, np.ndarray]) -> SpeedTables:
    """Rebuild the :class:`SpeedTables` of ``calibration`` from :func:`to_arrays`' mapping.

    The arrays are checked, not trusted: every name present with its dtype and shape, the grid
    and period those of ``calibration``, the hypotheses those of this version.  That the arrays
    were built from *this* calibration's values is the caller's business (the cache's key).

    Raises
    ------
    ValueError
        Naming the first array that is missing or does not fit, and what was expected.
    """
    missing = [name for name in ARRAY_NAMES if name not in arrays]
    if missing:
        raise ValueError(f"speed tables: array '{missing[0]}' is missing ({len(missing)} of {len(ARRAY_NAMES)})")
    labels = _hypothesis_labels()
    found = arrays["hypotheses"]
    if found.dtype.kind != "U" or found.shape != labels.shape or not np.array_equal(found, labels):
        raise ValueError(f"speed tables: hypotheses {found.tolist()!r}, expected {labels.tolist()!r}")
    speeds = arrays["speeds"]
    count = speeds.shape[0] if speeds.ndim == 1 else -1
    shapes = {"speeds": (count,), "period": (), "ill_posed": (count, labels.size)}
    for name in ARRAY_NAMES:
        if name == "hypotheses":
            continue
        array = arrays[name]
        shape = shapes.get(name, (count,) + _SHAPES.get(name, ()))
        dtype = np.dtype(bool) if name == "ill_posed" else np.dtype(np.float64)
        if array.dtype != dtype or array.shape != shape:
            raise ValueError(f"speed tables: array '{name}' is {array.dtype} {array.shape}, expected {dtype} {shape}")
    period = float(arrays["period"])
    grid = SpeedGrid.from_arrays(speeds, period, *(arrays[name] for name in _GRID_FIELDS))
    designs = []
    for i in range(count):
        def row(name: str, i: int = i) -> np.ndarray:
            return np.array(arrays[name][i])

        model = SbwModel(*(row(name) for name in ("model_a", "model_b", "model_c", "model_m_m", "model_m_s")),
                         *(float(arrays[name][i]) for name in ("model_speed", "model_cg_to_front_axle",
                                                                "model_coulomb_friction", "model_friction_band")))
        discrete = DiscreteSbwModel(model, float(arrays["discrete_period"][i]),
                                    *(row(name) for name in list(_DISCRETE_FIELDS)[1:]))
        designs.append(ObserverDesign(discrete, row("design_gain_l"), row("design_lyapunov_p"),
                                      row("design_injection_map"),
                                      *(float(arrays[name][i]) for name in ("design_injection_gain",
                                                                             "design_boundary_layer",
                                                                             "design_spectral_radius"))))
    ill = np.array(arrays["ill_posed"], dtype=bool)
    ill.setflags(write=False)
    tables = SpeedTables(grid, tuple(designs), ill, calibration)
    check_tables(tables, calibration)
    return tables
