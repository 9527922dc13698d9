"""The vectorised bank computes exactly what the per-hypothesis reference estimators compute."""

import numpy as np
import pytest

from ecu.calibration import load_calibration
from ecu.fdi.diagnosis import hypothesis_bank
from ecu.fdi.model import SbwModel
from ecu.fdi.observer import ObserverDesign, ObserverOutput, SlidingModeObserver
from ecu.fdi.reconstruct import HypothesisEstimator, ReconstructionTuning
from ecu.fdi.vectorbank import VectorisedReconstruction
from plant.scenario import load_scenario
from plant.simulator import PlantSimulator


@pytest.mark.parametrize("scenario", ["paper-fig9-11", "ill-posed-caf-delta-bias", "paper-fig8"])
def test_vectorised_bank_matches_reference_estimators(scenario):
    calibration = load_calibration().with_period(0.01)
    model = SbwModel.from_calibration(calibration)
    design = ObserverDesign.design(model, calibration.observer)
    hypotheses = hypothesis_bank(model)
    tuning = ReconstructionTuning()
    reference = [HypothesisEstimator(h, design.model, tuning) for h in hypotheses]
    engine = VectorisedReconstruction(hypotheses, design.model, tuning)
    observer = SlidingModeObserver(design)
    plant = PlantSimulator(load_scenario(scenario))
    weights = np.array([5e8, 2.5e8, 5e10, 1e6])
    z = None
    previous = None
    for k in range(700):                      # 7 s: through the fault onset at 4 s
        sample = plant.step_to(k * 0.01)
        y = np.array([sample.measured_sideslip_rad, sample.measured_yaw_rate_rad_per_s,
                      sample.measured_steering_angle_rad, sample.measured_steering_rate_rad_per_s])
        u = np.array([sample.torque_command_n_m, model.friction_torque(y[3])])
        if z is None:
            z = observer.initial_state(y)
            previous = (ObserverOutput(np.zeros(4), np.zeros(4), True), y, u)
        z_next, out = observer.step(z, u, y)
        r = observer.equivalent_injection(previous[0], out.output_error)
        for estimator in reference:
            estimator.step(r, previous[1], weights, previous[2])
        engine.step(r, previous[1], weights, previous[2])
        previous = (out, y, u)
        z = z_next
    for index, estimator in enumerate(reference):
        scale = np.abs(estimator.residual).max() + 1e-300
        assert np.allclose(engine.residual[index], estimator.residual, rtol=1e-9, atol=1e-12 * scale)
        assert np.allclose(engine.theta[index] * engine.mask[index], estimator.theta, rtol=1e-9, atol=1e-9)
        assert engine.magnitudes(index) == pytest.approx(estimator.magnitudes(), rel=1e-9, abs=1e-12)
        assert np.allclose(engine.parameter_variance_floor()[index], estimator.parameter_variance_floor(),
                           rtol=1e-9, atol=1e-30)
    assert any(abs(v) > 1e-3 for e in reference for v in e.magnitudes().values())   # not a trivial run
