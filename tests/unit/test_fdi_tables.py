"""ecu.fdi.tables: the batched build against the per-speed SciPy path it replaced, arrays round trip.

The reference functions below are the per-speed computations as they were before the batched
build (issue 9): ``scipy.signal.place_poles``, ``scipy.linalg.solve_continuous_lyapunov``,
``scipy.linalg.expm_frechet``, ``scipy.linalg.eigvals`` on every sub-pencil, one matrix
exponential per speed and parameter step.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from ecu.calibration import load_calibration
from ecu.fdi.bank import hypotheses
from ecu.fdi.core import EcuCore, EcuInputs
from ecu.fdi.isolability import fault_set_posedness_many
from ecu.fdi.model import FAULT_NAMES, SbwModel, system_matrices
from ecu.fdi.observer import design_observers
from ecu.fdi.sensitivity import PARAMETER_FIELDS, PARAMETER_NAMES
from ecu.fdi.tables import (ARRAY_NAMES, build_speed_tables, check_tables, from_arrays, speed_grid,
                            speed_tables, to_arrays)

CAL = load_calibration()


def _variants():
    """The shipped calibration and ones that move every input of the tables."""
    car = dataclasses.replace(CAL.vehicle, mass_kg=1500.0, yaw_inertia_kg_m2=2500.0,
                              front_cornering_stiffness_n_per_rad=60000.0, rear_cornering_stiffness_n_per_rad=70000.0,
                              cg_to_front_axle_m=1.2, cg_to_rear_axle_m=1.5)
    observer = dataclasses.replace(CAL.observer, poles_rad_per_s=(-12.0, -30.0, -8.0, -20.0),
                                   lyapunov_q=(1.0, 2.0, 0.5, 3.0), injection_gain=2.0)
    steering = dataclasses.replace(CAL.steering, damping_n_m_s_per_rad=50.0, total_trail_m=0.03, inertia_kg_m2=3.0)
    grid = dataclasses.replace(CAL.speed_grid, min_m_per_s=1.0, max_m_per_s=60.0, step_m_per_s=2.37)
    return {
        "shipped": CAL,
        "car-5ms": dataclasses.replace(CAL, vehicle=car).with_period(0.005),
        "unsorted-poles": dataclasses.replace(CAL, observer=observer, speed_grid=grid),
        "steering-1ms": dataclasses.replace(CAL, steering=steering, speed_grid=grid).with_period(0.001),
    }


VARIANTS = _variants()


# ---------------------------------------------------------------------------- the reference path

def _reference_zoh(model: SbwModel, period: float) -> tuple[np.ndarray, np.ndarray]:
    aug = np.zeros((6, 6))
    aug[:4, :4] = model.a_matrix * period
    aug[:4, 4:] = model.b_matrix * period
    e = scipy.linalg.expm(aug)
    return e[:4, :4], e[:4, 4:]


def _scaled(calibration, name: str, factor: float):
    section, field = PARAMETER_FIELDS[name]
    part = getattr(calibration, section)
    return dataclasses.replace(calibration, **{section: dataclasses.replace(part, **{field: getattr(part, field) * factor})})


def _reference_family(calibration, speed: float, period: float):
    phi, gamma = _reference_zoh(SbwModel.from_calibration(calibration, speed), period)
    d_phi, d_gamma = np.empty((5, 4, 4)), np.empty((5, 4, 2))
    for i, name in enumerate(PARAMETER_NAMES):
        plus = _reference_zoh(SbwModel.from_calibration(_scaled(calibration, name, 1 + 1e-5), speed), period)
        minus = _reference_zoh(SbwModel.from_calibration(_scaled(calibration, name, 1 - 1e-5), speed), period)
        d_phi[i] = (plus[0] - minus[0]) / 2e-5
        d_gamma[i] = (plus[1] - minus[1]) / 2e-5
    return phi, gamma, d_phi, d_gamma


def _reference_design(model: SbwModel, tuning):
    """(L, P, lambda, delta, radius, Phi, Psi, dPhi, dGamma) as designed one speed at a time."""
    period = tuning.period_s
    gain_l = scipy.signal.place_poles(model.a_matrix.T, model.c_matrix.T,
                                      np.asarray(tuning.poles_rad_per_s, float)).gain_matrix.T
    n_matrix = model.a_matrix - gain_l @ model.c_matrix
    p_matrix = scipy.linalg.solve_continuous_lyapunov(n_matrix.T, -np.diag(tuning.lyapunov_q))
    p_matrix = 0.5 * (p_matrix + p_matrix.T)
    injection = np.linalg.solve(p_matrix, model.c_matrix.T)
    rho, kappa = tuning.injection_gain, tuning.boundary_layer_factor
    delta = kappa * rho * float(np.abs(np.linalg.eigvals(injection)).max()) * period
    aug = np.zeros((8, 8))
    aug[:4, :4] = model.a_matrix * period
    aug[:4, 4:] = np.eye(4) * period
    expm = scipy.linalg.expm(aug)
    phi, psi = expm[:4, :4], expm[:4, 4:] / period
    closed = phi - period * psi @ (gain_l + injection * (rho / delta)) @ model.c_matrix
    radius = float(np.abs(np.linalg.eigvals(closed)).max())
    x_aug = np.zeros((6, 6))
    x_aug[:4, :4] = model.a_matrix * period
    x_aug[:4, 4:] = model.b_matrix * period
    d_phi, d_gamma = np.empty((2, 4, 4)), np.empty((2, 4, 2))
    g = model.regressor_map()
    for j in range(2):
        direction = np.zeros((6, 6))
        direction[:4, :4] = np.outer(model.fault_map_multiplicative[:, j], g[j]) * period
        _, frechet = scipy.linalg.expm_frechet(x_aug, direction)
        d_phi[j], d_gamma[j] = frechet[:4, :4], frechet[:4, 4:]
    return gain_l, p_matrix, injection, delta, radius, phi, psi, d_phi, d_gamma


def _reference_posedness(model: SbwModel, faults: tuple[str, ...], tolerance: float = 1e-6):
    """(zeros, normal_rank_deficient, well_posed), one scipy.linalg.eigvals per sub-pencil."""
    cols0, cols1 = [], []
    for name in faults:
        index = FAULT_NAMES.index(name)
        if index < 2:
            column = model.fault_map_sensor[:, index]
            cols0.append(-model.a_matrix @ column)
            cols1.append(column)
        else:
            cols0.append(model.fault_map_multiplicative[:, index - 2])
            cols1.append(np.zeros(4))
    t0, t1 = np.array(cols0).T, np.array(cols1).T
    k = t0.shape[1]
    scale = max(np.linalg.norm(t0), np.linalg.norm(t1), 1e-300)
    if np.linalg.matrix_rank(t0 + (0.37 + 0.51j) * t1, tol=1e-9 * scale) < k:
        return (), True, False
    candidates = []
    for rows in itertools.combinations(range(4), k):
        sub0, sub1 = t0[list(rows)], t1[list(rows)]
        candidates += [complex(v) for v in scipy.linalg.eigvals(sub0, -sub1) if np.isfinite(v)]
        if not sub1.any() and np.linalg.matrix_rank(sub0, tol=1e-9 * scale) < k:
            candidates.append(0j)
    zeros = []
    for s in candidates:
        sigma = np.linalg.svd(t0 + s * t1, compute_uv=False)
        if sigma[-1] <= 1e-8 * max(sigma[0], 1e-300) and not any(abs(s - z) < 1e-6 for z in zeros):
            zeros.append(s)
    return tuple(zeros), False, all(z.real < -tolerance for z in zeros)


def _close(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    """Equal to 1e-12 of the largest entry (the bound of the batched rewrite)."""
    scale = float(np.max(np.abs(expected)))
    error = float(np.max(np.abs(np.asarray(actual) - expected)))
    assert error <= 1e-12 * scale, f"{what}: max error {error:.3g} > 1e-12 x {scale:.3g}"


# ----------------------------------------------------------------------- batched == reference

@pytest.fixture(scope="module", params=sorted(VARIANTS))
def built(request):
    calibration = VARIANTS[request.param]
    return calibration, build_speed_tables(calibration)


def test_grid_is_bit_identical_to_the_per_speed_exponentials(built):
    calibration, tables = built
    period = calibration.observer.period_s
    for i, speed in enumerate(speed_grid(calibration)):
        expected = _reference_family(calibration, float(speed), period)
        for name, got, want in zip(("phi", "gamma", "d_phi", "d_gamma"),
                                   (tables.grid.phi, tables.grid.gamma, tables.grid.d_phi, tables.grid.d_gamma),
                                   expected):
            np.testing.assert_array_equal(got[i], want, err_msg=f"{name} at {speed} m/s")


def test_designs_match_place_poles_lyapunov_and_expm_frechet(built):
    calibration, tables = built
    for design, speed in zip(tables.designs, speed_grid(calibration)):
        model = design.model.continuous
        assert model.speed_m_per_s == speed
        gain_l, p_matrix, injection, delta, radius, phi, psi, d_phi, d_gamma = _reference_design(
            model, calibration.observer)
        at = f" at {speed} m/s"
        _close(design.gain_l, gain_l, "L" + at)
        _close(design.lyapunov_p, p_matrix, "P" + at)
        _close(design.injection_map, injection, "lambda" + at)
        assert design.boundary_layer == pytest.approx(delta, rel=1e-12, abs=0)
        assert design.spectral_radius == pytest.approx(radius, rel=1e-12, abs=0)
        _close(design.model.phi, phi, "Phi" + at)
        _close(design.model.psi, psi, "Psi" + at)
        _close(design.model.phi_sensitivity, d_phi, "dPhi" + at)
        _close(design.model.gamma_sensitivity, d_gamma, "dGamma" + at)
        # the closed form is exact: N = A - L C is diagonal with the (sorted) poles on it
        n_matrix = model.a_matrix - design.gain_l @ model.c_matrix
        np.testing.assert_allclose(n_matrix, np.diag(np.sort(calibration.observer.poles_rad_per_s)),
                                   rtol=0, atol=1e-12 * np.abs(model.a_matrix).max())
        lyapunov = n_matrix.T @ design.lyapunov_p + design.lyapunov_p @ n_matrix
        np.testing.assert_allclose(lyapunov, -np.diag(calibration.observer.lyapunov_q), rtol=0, atol=1e-12)


def test_posedness_table_matches_one_eigvals_per_sub_pencil(built):
    calibration, tables = built
    expected = np.array([[len(h) > 1 and not _reference_posedness(SbwModel.from_calibration(calibration, v), h)[2]
                          for h in hypotheses()] for v in speed_grid(calibration)])
    np.testing.assert_array_equal(tables.ill_posed, expected)
    assert tables.ill_posed.any() and not tables.ill_posed.all()       # the table is not trivial


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_batched_posedness_gives_the_same_zeros_for_every_fault_set(name):
    calibration = VARIANTS[name]
    speeds = np.linspace(1.0, 60.0, 13)
    models = [SbwModel.from_calibration(calibration, v) for v in speeds]
    sets = [s for k in range(1, 5) for s in itertools.combinations(FAULT_NAMES, k)]
    sets += [tuple(reversed(s)) for s in sets if len(s) > 2]
    zeros_seen = 0
    for faults in sets:
        for model, result in zip(models, fault_set_posedness_many(models, faults)):
            expected = _reference_posedness(model, faults)
            assert (result.zeros, result.normal_rank_deficient, result.well_posed) == expected, (
                faults, model.speed_m_per_s)
            zeros_seen += len(result.zeros)
    assert zeros_seen > 0


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_system_matrices_are_those_of_one_speed_at_a_time(name):
    calibration = VARIANTS[name]
    speeds = np.array([1.0, 3.3, 7.0, 29.9, 61.7])
    a_mat, b_mat, m_m, m_s = system_matrices(calibration, speeds)
    for i, speed in enumerate(speeds):
        model = SbwModel.from_calibration(calibration, float(speed))
        for got, want in zip((a_mat[i], b_mat[i], m_m[i], m_s[i]),
                             (model.a_matrix, model.b_matrix, model.fault_map_multiplicative, model.fault_map_sensor)):
            np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("speed", [0.0, -1.0, math.nan, math.inf])
def test_system_matrices_name_a_bad_speed(speed):
    with pytest.raises(ValueError, match=rf"speed_m_per_s = {speed!r} must be a finite speed > 0"):
        system_matrices(CAL, np.array([7.0, speed, 9.0]))


def test_speed_tables_are_memoised_per_calibration():
    assert speed_tables(CAL) is speed_tables(load_calibration())
    assert speed_tables(CAL.with_period(0.005)) is not speed_tables(CAL)


def test_every_array_is_c_contiguous():
    """Built and loaded tables have the same memory layout (compiled kernels see one type)."""
    tables = speed_tables(CAL)
    arrays = [tables.grid.phi, tables.grid.gamma, tables.grid.d_phi, tables.grid.d_gamma, tables.ill_posed]
    for design in tables.designs:
        arrays += [design.gain_l, design.lyapunov_p, design.injection_map, design.model.phi, design.model.psi,
                   design.model.gamma, design.model.gamma_m, design.model.phi_sensitivity,
                   design.model.gamma_sensitivity, design.model.continuous.a_matrix]
    assert all(a.flags.c_contiguous for a in arrays)


# --------------------------------------------------------------------------------- arrays

def _fields(tables) -> dict[str, object]:
    """Every value of the tables, by a path name."""
    out = {"grid.speeds": tables.grid.speeds_m_per_s, "grid.period": tables.grid.period_s,
           "grid.phi": tables.grid.phi, "grid.gamma": tables.grid.gamma, "grid.d_phi": tables.grid.d_phi,
           "grid.d_gamma": tables.grid.d_gamma, "ill_posed": tables.ill_posed}
    for i, design in enumerate(tables.designs):
        for owner, prefix in ((design, "design"), (design.model, "discrete"), (design.model.continuous, "model")):
            for field in dataclasses.fields(owner):
                value = getattr(owner, field.name)
                if not dataclasses.is_dataclass(value):
                    out[f"{i}.{prefix}.{field.name}"] = value
    return out


def _bits(value: object) -> tuple:
    array = np.asarray(value)
    return array.dtype.str, array.shape, array.tobytes()


def test_round_trip_is_equal_to_the_bit():
    tables = speed_tables(CAL)
    arrays = to_arrays(tables)
    assert sorted(arrays) == sorted(ARRAY_NAMES)
    assert {a.dtype.kind for a in arrays.values()} <= {"f", "b", "U"}      # no objects: no pickle needed
    again = from_arrays(CAL, arrays)
    before, after = _fields(tables), _fields(again)
    assert sorted(before) == sorted(after)
    for name in before:
        assert type(before[name]) is type(after[name]), name
        assert _bits(before[name]) == _bits(after[name]), name
    assert not again.ill_posed.flags.writeable
    assert again.calibration is CAL


def test_round_trip_of_another_grid_and_period():
    calibration = VARIANTS["steering-1ms"]
    tables = build_speed_tables(calibration)
    again = from_arrays(calibration, to_arrays(tables))
    assert len(again.designs) == speed_grid(calibration).size == 26
    assert all(_bits(a) == _bits(b) for a, b in zip(_fields(tables).values(), _fields(again).values()))


@pytest.mark.parametrize("change, message", [
    (lambda a: a.pop("design_gain_l"), "array 'design_gain_l' is missing"),
    (lambda a: a.update(grid_phi=a["grid_phi"].astype(np.float32)), "array 'grid_phi' is float32"),
    (lambda a: a.update(ill_posed=a["ill_posed"].astype(float)), "array 'ill_posed' is float64"),
    (lambda a: a.update(discrete_psi=a["discrete_psi"][:, :3]), r"array 'discrete_psi' is float64 \(55, 3, 4\), "
                                                                 r"expected float64 \(55, 4, 4\)"),
    (lambda a: a.update(hypotheses=a["hypotheses"][::-1]), "hypotheses"),
    (lambda a: a.update(speeds=a["speeds"] + 0.5), "expected the calibration's 55 speeds"),
    (lambda a: a.update(period=np.array(0.005)), r"at period\(s\) \[0.005, 0.01\] s, expected the calibration's 0.01 s"),
    (lambda a: a.update(discrete_period=np.full(55, 0.02)), r"at period\(s\) \[0.01, 0.02\] s, expected"),
])
def test_arrays_that_do_not_fit_are_refused_naming_what(change, message):
    arrays = to_arrays(speed_tables(CAL))
    change(arrays)
    with pytest.raises(ValueError, match=message):
        from_arrays(CAL, arrays)


def test_arrays_of_another_grid_are_refused():
    arrays = to_arrays(speed_tables(CAL))
    other = dataclasses.replace(CAL, speed_grid=dataclasses.replace(CAL.speed_grid, step_m_per_s=1.0))
    with pytest.raises(ValueError, match="28 speeds"):
        from_arrays(other, arrays)


# ---------------------------------------------------------------------------- the core

def _inputs(k: int) -> EcuInputs:
    t = 0.01 * k
    return EcuInputs(0.01 * math.sin(t), 0.1 * math.sin(1.3 * t), 0.05 * math.sin(0.7 * t),
                     0.035 * math.cos(0.7 * t), 1.5 * math.sin(0.5 * t), 7.0 + 3.0 * math.sin(0.2 * t))


def test_core_on_loaded_tables_steps_exactly_as_on_built_ones():
    tables = from_arrays(CAL, to_arrays(speed_tables(CAL)))
    loaded = EcuCore(CAL, tables=tables)
    assert loaded.grid is tables.grid and loaded.designs is tables.designs
    built = EcuCore(CAL)
    assert built.grid is speed_tables(CAL).grid
    for k in range(150):
        assert loaded.step(_inputs(k)) == built.step(_inputs(k)), k


def test_core_refuses_tables_of_another_calibration():
    other = dataclasses.replace(CAL, vehicle=dataclasses.replace(CAL.vehicle, mass_kg=291.0), source="other.toml")
    with pytest.raises(ValueError, match=r"built for .*calibration.toml with vehicle.mass_kg = 290.0, not 291.0 "
                                         r"as in other.toml"):
        EcuCore(other, tables=speed_tables(CAL))
    with pytest.raises(ValueError, match=r"with observer.period_s = 0.01, not 0.005 as in"):
        check_tables(speed_tables(CAL), CAL.with_period(0.005))


def test_same_values_from_another_file_are_accepted():
    EcuCore(dataclasses.replace(CAL, source="copy.toml"), tables=speed_tables(CAL))


def test_tables_from_arrays_never_import_scipy(tmp_path):
    """The warm start of the tables: numpy only (SciPy's import alone is about half a second).

    The Python core on them imports no SciPy either; the compiled kernels do (numba's ``@`` and
    ``np.linalg`` call BLAS/LAPACK through ``scipy.linalg.cython_blas``), which is why the core
    is run with ``compiled=False`` here and the last line checks only the table path."""
    np.savez(tmp_path / "tables.npz", **to_arrays(speed_tables(CAL)))
    script = f"""
import sys
import numpy as np
from ecu.calibration import load_calibration
from ecu.fdi.core import CoreTuning, EcuCore, EcuInputs
from ecu.fdi.tables import from_arrays
def scipy_modules():
    return sorted(m for m in sys.modules if m.split(".")[0] == "scipy" and m.split(".")[1:2] == ["linalg"])
with np.load({str(tmp_path / "tables.npz")!r}, allow_pickle=False) as data:
    tables = from_arrays(load_calibration(), dict(data))
print(scipy_modules())
core = EcuCore(load_calibration(), CoreTuning(compiled=False), tables=tables)
for k in range(3):
    core.step(EcuInputs(0.0, 0.01, 0.02, 0.0, 0.5, 7.0))
print(scipy_modules())
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=True)
    assert done.stdout.split("\n")[:2] == ["[]", "[]"], done.stdout + done.stderr


def test_an_output_matrix_other_than_identity_goes_through_scipy():
    """The closed forms hold for C = I only; any other C takes place_poles and Bartels-Stewart."""
    c_matrix = np.eye(4) + 0.3 * np.eye(4, k=1)
    model = dataclasses.replace(SbwModel.from_calibration(CAL, 7.0), c_matrix=c_matrix)
    design = design_observers([model], CAL.observer)[0]
    gain_l, p_matrix, injection, delta, radius, *_ = _reference_design(model, CAL.observer)
    _close(design.gain_l, gain_l, "L")
    _close(design.lyapunov_p, p_matrix, "P")
    _close(design.injection_map, injection, "lambda")
    assert design.boundary_layer == pytest.approx(delta, rel=1e-12, abs=0)
    assert design.spectral_radius == pytest.approx(radius, rel=1e-12, abs=0)
    n_matrix = model.a_matrix - design.gain_l @ c_matrix
    assert np.count_nonzero(n_matrix - np.diag(np.diag(n_matrix))) > 0      # not the diagonal closed form
