"""The product's observer step agrees with the numpy reference to 1e-12."""

from __future__ import annotations

import sys
from pathlib import Path

# benchmarks/ is not an installed package (pyproject lists ecu, plant, sbwbus, sbwsim): make the
# repository root importable also under a bare ``pytest`` or from another directory
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np
import pytest

from benchmarks.reference_observer import ReferenceObserver
from ecu.calibration import load_calibration
from ecu.fdi.model import SbwModel
from ecu.fdi.observer import ObserverDesign, SlidingModeObserver

TOLERANCE = 1e-12


@pytest.fixture(scope="module", params=[0.01, 0.001])
def design(request):
    calibration = load_calibration().with_period(request.param)
    model = SbwModel.from_calibration(calibration)
    return ObserverDesign.design(model, calibration.observer, calibration.source)


def _close(actual, expected):
    np.testing.assert_allclose(actual, expected, rtol=TOLERANCE, atol=TOLERANCE)


def test_1000_random_steps_agree(design):
    rng = np.random.default_rng(20240501)
    product, reference = SlidingModeObserver(design), ReferenceObserver(design)
    scale = np.array([0.05, 0.2, 0.05, 0.5])
    for k in range(1000):
        z = rng.normal(0.0, 1.0, 4) * scale
        # output errors from deep inside the boundary layer to far outside it
        y = z + rng.normal(0.0, 1.0, 4) * design.boundary_layer * 10.0 ** rng.uniform(-3, 3)
        u = np.array([rng.normal(0.0, 2.0), rng.uniform(-2.0, 2.0)])
        z_next, out = product.step(z, u, y)
        ref = reference.step(z, u, y)
        _close(z_next, ref.z_next)
        _close(out.injection, ref.injection)
        _close(out.output_error, ref.output_error)
        assert out.sliding == ref.sliding, k


def test_closed_loop_trajectories_agree(design):
    """1000 periods in closed loop, each observer carrying its own state."""
    rng = np.random.default_rng(7)
    product, reference = SlidingModeObserver(design), ReferenceObserver(design)
    x = np.zeros(4)
    z_product = z_reference = np.array([0.01, 0.0, 0.0, 0.0])
    for k in range(1000):
        t = k * design.period_s
        u = np.array([1.6 * np.sin(np.pi * t) + 0.8 * np.sin(2 * np.pi * 0.17 * t + 1.0), 0.0])
        y = x + rng.normal(0.0, 1e-3, 4)
        z_product, _ = product.step(z_product, u, y)
        z_reference = reference.step(z_reference, u, y).z_next
        _close(z_product, z_reference)
        x = reference.phi @ x + reference.gamma @ u
