"""A prior the motion contradicts is dropped; anisotropic rotation noise; the online estimator's repairs.

Seeded synthetic doors and drawers (``screwgraph.synthetic``): a confidently wrong affordance prior must
not hold the estimate away from a clear motion (batch and online), a right prior must stay, and a model
whose iSAM2 state explains the data worse than no motion is refitted.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from screwgraph.errors import InputError
from screwgraph.estimation.batch_estimator import estimate_articulation
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.estimation.factors.affordance_factor import TwistPrior
from screwgraph.estimation.factors.kinematic_factor import kinematic_noise
from screwgraph.estimation.model_fit import fit_joint_model
from screwgraph.estimation.online_estimator import OnlineArticulationEstimator, OnlineConfig
from screwgraph.noise_profile import MeasurementNoise
from screwgraph.screw import JointType, twist_from_joint
from screwgraph.synthetic import measure, sample_door, sample_drawer

NOISE = MeasurementNoise(1e-3, float(np.deg2rad(0.5)))
CONFIDENT = np.diag(np.full(6, 0.02**2))  # 1 deg on the axis: as sure as a wrong network prior can be


def _door(seed: int, degrees: float = 40.0, n: int = 40):
    rng = np.random.default_rng(seed)
    truth = sample_door(rng)
    return truth, measure(truth, np.linspace(0.0, np.deg2rad(degrees), n), NOISE, rng)


def _wrong_hinge_prior(truth) -> TwistPrior:
    """A hinge at right angles to the true one, through the true hinge's point, stated with confidence."""
    axis = truth.twist_world[:3] / np.linalg.norm(truth.twist_world[:3])
    point = np.cross(axis, truth.twist_world[3:])  # a point on the true axis (unit omega)
    other = np.cross(axis, [0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.cross(axis, [1.0, 0.0, 0.0])
    return TwistPrior(twist_from_joint(JointType.REVOLUTE, other / np.linalg.norm(other), point), CONFIDENT, "test")


def _axis_error_deg(twist_world, truth) -> float:
    a, b = np.asarray(twist_world[:3]), np.asarray(truth.twist_world[:3])
    return float(np.degrees(np.arccos(min(1.0, abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b)))))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batch_drops_a_confident_prior_that_the_motion_contradicts(seed):
    truth, trajectory = _door(seed)
    prior = _wrong_hinge_prior(truth)
    estimate = estimate_articulation(trajectory, EstimatorConfig(noise=NOISE), prior=prior)
    assert estimate.joint_type is JointType.REVOLUTE
    assert "revolute" in estimate.diagnostics["prior_rejected"]
    assert _axis_error_deg(estimate.twist_world, truth) < 2.0
    # Without the rule the prior pulls the hinge off the motion (measured: 1.5, 76 and 0.5 deg on these seeds,
    # against 0.3, 0.03 and 0.2 with it): the rule is what makes the difference.
    held = estimate_articulation(trajectory, EstimatorConfig(noise=NOISE, prior_conflict_probability=None), prior=prior)
    assert "prior_rejected" not in held.diagnostics
    assert held.joint_type is not JointType.REVOLUTE \
        or _axis_error_deg(held.twist_world, truth) > 3.0 * _axis_error_deg(estimate.twist_world, truth)


@pytest.mark.parametrize("seed", [3, 4])
def test_a_right_prior_is_kept(seed):
    truth, trajectory = _door(seed, degrees=10.0, n=15)
    prior = TwistPrior(truth.twist_world, np.diag(np.full(6, 0.05**2)), "test")
    estimate = estimate_articulation(trajectory, EstimatorConfig(noise=NOISE), prior=prior)
    assert estimate.joint_type is JointType.REVOLUTE
    assert "prior_rejected" not in estimate.diagnostics
    rng = np.random.default_rng(seed)
    drawer = sample_drawer(rng)
    pulled = measure(drawer, np.linspace(0.0, 0.1, 15), NOISE, rng)
    kept = estimate_articulation(pulled, EstimatorConfig(noise=NOISE),
                                 prior=TwistPrior(drawer.twist_world, np.diag(np.full(6, 0.05**2)), "test"))
    assert kept.joint_type is JointType.PRISMATIC and "prior_rejected" not in kept.diagnostics


@pytest.mark.parametrize("seed", [5, 6])
def test_online_estimate_follows_the_motion_not_a_contradicted_prior(seed):
    truth, trajectory = _door(seed, degrees=45.0, n=60)
    estimator = OnlineArticulationEstimator(OnlineConfig(EstimatorConfig(noise=NOISE), max_resolve_measurements=20),
                                            prior=_wrong_hinge_prior(truth))
    for k in range(len(trajectory)):
        estimator.add_pose(trajectory.pose(k))
    estimate = estimator.estimate()
    assert estimate.joint_type is JointType.REVOLUTE
    assert "revolute" in estimate.diagnostics["prior_rejected"]
    assert _axis_error_deg(estimator.twist_world(), truth) < 3.0
    assert _axis_error_deg(estimate.twist_world, truth) < 3.0


def test_a_state_worse_than_no_motion_is_refitted():
    truth, trajectory = _door(7, degrees=40.0, n=40)
    estimator = OnlineArticulationEstimator(OnlineConfig(EstimatorConfig(noise=NOISE), max_resolve_measurements=10))
    for k in range(len(trajectory)):
        estimator.add_pose(trajectory.pose(k))
    assert estimator.estimate().joint_type is JointType.REVOLUTE
    # Put the revolute state far off, as on a wrong branch of the angles: a hinge at right angles.
    wrong = _wrong_hinge_prior(truth).twist_world
    broken = fit_joint_model(JointType.REVOLUTE, trajectory, EstimatorConfig(noise=NOISE, max_iterations=0), None, [wrong])
    estimator._states[JointType.REVOLUTE].reset(broken)
    estimator._select()
    assert estimator.repairs >= 1
    assert estimator.estimate().joint_type is JointType.REVOLUTE
    assert _axis_error_deg(estimator.twist_world(), truth) < 2.0


def test_three_rotation_sigmas_are_about_the_measured_frame():
    noise = MeasurementNoise(1e-3, (0.5, 0.4, 0.1))
    assert noise.sigma_rotation_rad == (0.5, 0.4, 0.1)
    np.testing.assert_allclose(noise.rotation_sigmas_rad, [0.5, 0.4, 0.1])
    hash(noise)  # graph settings are cached on it
    np.testing.assert_allclose(MeasurementNoise(1e-3, 0.2).rotation_sigmas_rad, [0.2, 0.2, 0.2])
    model = kinematic_noise(1e-3, noise.sigma_rotation_rad, robust=False)
    np.testing.assert_allclose(model.sigmas(), [0.5, 0.4, 0.1, 1e-3, 1e-3, 1e-3])
    # The error of a measured pose is in the measured frame: a turn about its own x costs by x's sigma.
    measured = gtsam.Pose3(gtsam.Rot3.Rz(0.7), np.zeros(3))
    turned = measured.compose(gtsam.Pose3(gtsam.Rot3.Rx(0.1), np.zeros(3)))
    factor = gtsam.PriorFactorPose3(0, measured, model)
    values = gtsam.Values()
    values.insert(0, turned)
    assert factor.error(values) == pytest.approx(0.5 * (0.1 / 0.5) ** 2, rel=1e-6)


@pytest.mark.parametrize("bad, what", [((0.1, 0.2), "three"), (-0.1, "positive"), ((0.1, 0.0, 0.1), "positive"),
                                       ("5 deg", "positive"), ((0.1, np.nan, 0.1), "finite")])
def test_bad_rotation_sigmas_are_refused(bad, what):
    with pytest.raises(InputError, match="sigma_rotation_rad") as error:
        MeasurementNoise(1e-3, bad)
    assert what in str(error.value)


@pytest.mark.parametrize("bad", [0.0, 1.0, 1.5, -0.2, "0.99"])
def test_bad_prior_conflict_probability_is_refused(bad):
    with pytest.raises(InputError, match="prior_conflict_probability must lie strictly between 0 and 1"):
        EstimatorConfig(prior_conflict_probability=bad)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_kept_guess_with_the_hinge_on_the_other_edge_does_not_make_a_door_a_drawer(seed):
    """A revolute guess whose hinge is the true one mirrored through the handle predicts the opposite
    curvature. Kept whatever the data say (no conflict check), it must not outweigh a door's clear curvature:
    the evidence allows the guess to be of another hinge (``guess_wrong_probability``; campaign seed 18, #68)."""
    truth, trajectory = _door(seed, degrees=30.0, n=30)
    axis = truth.twist_world[:3] / np.linalg.norm(truth.twist_world[:3])
    point = np.cross(axis, truth.twist_world[3:])
    mirrored = 2.0 * trajectory.positions_world[0] - point
    guess = TwistPrior(twist_from_joint(JointType.REVOLUTE, axis, mirrored), CONFIDENT, "test")
    config = EstimatorConfig(noise=NOISE, prior_conflict_probability=None)
    estimate = estimate_articulation(trajectory, config, prior=guess)
    assert estimate.joint_type is JointType.REVOLUTE, estimate.type_probabilities
