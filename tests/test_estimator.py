"""End-to-end tests of the batch estimator (``screwgraph.estimation.batch_estimator.estimate_articulation``).

Every test draws its object and noise from its own seeded ``numpy.random.Generator``; nothing uses
a global seed. Accuracy is scored with the paper's tangent similarity over a 90-degree door swing
or a 0.40 m drawer stroke.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from screwgraph.errors import InputError
from screwgraph.estimation.batch_estimator import estimate_articulation
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.estimation.factors.affordance_factor import TwistPrior
from screwgraph.estimation.model_fit import fit_joint_model, fit_rigid
from screwgraph.metrics import tangent_similarity
from screwgraph.noise_profile import MeasurementNoise, noise_profile
from screwgraph.screw import (
    JointType,
    closest_point_on_axis,
    screw_parameters_from_twist,
)
from screwgraph.synthetic import measure, noisy_pose, sample_door, sample_drawer
from screwgraph.trajectory import Trajectory

DOOR_RANGE_RAD = np.deg2rad(90.0)
DRAWER_RANGE_M = 0.40
NOISY = noise_profile("noisy")
ENCODER = noise_profile("encoder")


def _truth(kind: str, rng: np.random.Generator):
    return sample_door(rng) if kind == "door" else sample_drawer(rng)


def _similarity(twist_world, truth) -> float:
    theta_max = DOOR_RANGE_RAD if truth.joint_type is JointType.REVOLUTE else DRAWER_RANGE_M
    return tangent_similarity(twist_world, truth.grasp_position, truth.grasp_velocity, theta_max)


def _true_axis_point(truth, p):
    return closest_point_on_axis(screw_parameters_from_twist(truth.twist_world), p)


def _assert_normalised(est):
    xi = est.twist_world
    assert xi.shape == (6,) and np.all(np.isfinite(xi))
    if est.joint_type is JointType.REVOLUTE:
        assert np.linalg.norm(xi[:3]) == pytest.approx(1.0, abs=1e-9)
    elif est.joint_type is JointType.PRISMATIC:
        assert np.all(xi[:3] == 0.0)
        assert np.linalg.norm(xi[3:]) == pytest.approx(1.0, abs=1e-9)
    else:
        assert np.all(xi == 0.0)


# --------------------------------------------------------------------------------------------
# Noise-free data: the estimate is the truth
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noise_free_door_recovers_truth(seed):
    rng = np.random.default_rng(seed)
    truth = sample_door(rng)
    thetas = np.linspace(0.0, np.deg2rad(30.0), 10)
    traj = measure(truth, thetas, None, rng)

    est = estimate_articulation(traj)

    assert est.joint_type is JointType.REVOLUTE
    _assert_normalised(est)
    # Both twists are normalised (|omega| = 1) and oriented so that theta grows with the motion.
    np.testing.assert_allclose(est.twist_world, truth.twist_world, atol=1e-6)
    np.testing.assert_allclose(est.axis_direction, truth.twist_world[:3], atol=1e-6)
    np.testing.assert_allclose(est.axis_point, _true_axis_point(truth, traj.positions_world[0]), atol=1e-6)
    assert est.pitch == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(est.thetas, thetas, atol=1e-6)
    assert est.n_measurements == len(thetas)


@pytest.mark.parametrize("seed", [0, 1])
def test_noise_free_drawer_recovers_truth(seed):
    rng = np.random.default_rng(seed)
    truth = sample_drawer(rng)
    travel = np.linspace(0.0, 0.10, 10)
    traj = measure(truth, travel, None, rng)

    est = estimate_articulation(traj)

    assert est.joint_type is JointType.PRISMATIC
    _assert_normalised(est)
    np.testing.assert_allclose(est.twist_world, truth.twist_world, atol=1e-6)
    assert est.axis_point is None
    np.testing.assert_allclose(est.thetas, travel, atol=1e-6)


# --------------------------------------------------------------------------------------------
# Noisy data
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("kind", ["door", "drawer"])
def test_encoder_profile_accuracy(kind, seed):
    """Joint-encoder noise (0.1 mm, 0.05 deg), estimator told the profile's sigmas."""
    rng = np.random.default_rng(seed)
    truth = _truth(kind, rng)
    thetas = np.linspace(0.0, np.deg2rad(20.0), 15) if kind == "door" else np.linspace(0.0, 0.10, 10)
    traj = measure(truth, thetas, ENCODER, rng)

    est = estimate_articulation(traj, EstimatorConfig(noise=ENCODER))

    assert _similarity(est.twist_world, truth) > 0.99
    _assert_normalised(est)
    probs = est.type_probabilities
    if est.joint_type is not truth.joint_type:
        # A straight 10 cm stroke is fitted almost as well by a hinge tens of metres away; BIC may
        # then pick the hinge (drawer seed 3: 0.54 vs 0.46). Only such a near-tie is acceptable --
        # never a confident wrong type, and never for the door.
        assert kind == "drawer", f"door seed {seed} classified {est.joint_type.value}: {probs}"
        assert probs[truth.joint_type.value] > 0.3, probs


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("kind", ["door", "drawer"])
def test_position_only_data(kind, seed):
    rng = np.random.default_rng(seed)
    truth = _truth(kind, rng)
    thetas = np.linspace(0.0, np.deg2rad(60.0), 20) if kind == "door" else np.linspace(0.0, 0.20, 20)
    noise = MeasurementNoise(1e-3, float(np.deg2rad(0.5)))
    traj = measure(truth, thetas, noise, rng, position_only=True)
    assert not traj.has_orientation

    est = estimate_articulation(traj, EstimatorConfig(noise=noise))

    assert est.joint_type is truth.joint_type
    _assert_normalised(est)
    assert _similarity(est.twist_world, truth) > 0.98
    assert est.thetas.shape == (len(thetas),) and est.thetas[0] == 0.0
    if kind == "door":
        assert est.axis_point is not None and np.all(np.isfinite(est.axis_point))


@pytest.mark.parametrize("seed", range(4))
def test_no_motion_with_its_noise_given_is_rigid_and_reports_no_motion(seed):
    # With the noise read from 10 poses, a part at rest is rigid less often (2 in 3, against 5 in 6 given):
    # test_noise_scale measures that rate; this test checks what a rigid estimate holds.
    rng = np.random.default_rng(seed)
    T = sample_door(rng).grasp_pose(0.0)
    traj = Trajectory.from_poses([noisy_pose(T, NOISY, rng) for _ in range(10)])

    est = estimate_articulation(traj, EstimatorConfig(noise=NOISY, noise_scale="given"))

    assert est.joint_type is JointType.RIGID
    assert est.type_probabilities[JointType.RIGID] == max(est.type_probabilities.values())
    np.testing.assert_array_equal(est.twist_world, np.zeros(6))
    np.testing.assert_array_equal(est.axis_direction, np.zeros(3))
    assert est.axis_point is None and est.covariance_world is None
    np.testing.assert_array_equal(est.thetas, np.zeros(10))
    # The rigid fit's pose is the mean of the measurements, far closer to T than any one of them.
    assert np.linalg.norm(np.asarray(est.T_world_ref.translation()) - np.asarray(T.translation())) < 2e-3


def test_rigid_fit_of_exact_copies_has_zero_error():
    rng = np.random.default_rng(7)
    T = sample_drawer(rng).grasp_pose(0.0)
    fit = fit_rigid(Trajectory.from_poses([T] * 5))
    assert fit.model == JointType.RIGID
    assert fit.data_error == pytest.approx(0.0, abs=1e-12)
    assert fit.T_world_ref.equals(T, 1e-9)


# --------------------------------------------------------------------------------------------
# Type probabilities and covariance
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("kind", ["door", "drawer"])
def test_type_probabilities_and_covariance_are_well_formed(kind, seed):
    rng = np.random.default_rng(seed)
    truth = _truth(kind, rng)
    thetas = np.linspace(0.0, np.deg2rad(40.0), 20) if kind == "door" else np.linspace(0.0, 0.15, 20)
    est = estimate_articulation(measure(truth, thetas, NOISY, rng), EstimatorConfig(noise=NOISY))

    probs = est.type_probabilities
    assert set(probs) == {JointType.RIGID, JointType.REVOLUTE, JointType.PRISMATIC}
    assert all(0.0 <= p <= 1.0 for p in probs.values())
    assert sum(probs.values()) == pytest.approx(1.0, abs=1e-12)
    assert max(probs, key=probs.get) == est.joint_type.value
    assert est.joint_type is truth.joint_type

    C = est.covariance_world
    assert C is not None and C.shape == (6, 6)
    assert np.all(np.isfinite(C))
    np.testing.assert_allclose(C, C.T, atol=1e-15)
    eig = np.linalg.eigvalsh(C)
    assert eig.min() >= -1e-10 * eig.max()
    assert eig.max() > 0.0
    if kind == "drawer":
        # omega == 0 by construction: its block carries no uncertainty.
        np.testing.assert_allclose(C[:3, :], 0.0, atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_revolute_covariance_shrinks_with_more_data(seed):
    rng = np.random.default_rng(seed)
    truth = sample_door(rng)
    short = estimate_articulation(measure(truth, np.linspace(0.0, np.deg2rad(20.0), 10), NOISY, rng))
    long = estimate_articulation(measure(truth, np.linspace(0.0, np.deg2rad(60.0), 40), NOISY, rng))
    assert short.joint_type is long.joint_type is JointType.REVOLUTE

    def omega_std(est):
        return float(np.sqrt(np.trace(est.covariance_world[:3, :3])))

    # Observed: ~0.025 -> ~0.004 (a factor of 6); demand a factor of 2.
    assert omega_std(long) < 0.5 * omega_std(short)


def test_covariance_is_calibrated():
    """Normalised estimation error squared of the twist, averaged over seeds, is about 1 per dof."""
    nees = []
    for seed in range(12):
        rng = np.random.default_rng(100 + seed)
        truth = sample_door(rng)
        traj = measure(truth, np.linspace(0.0, np.deg2rad(40.0), 20), NOISY, rng)
        est = estimate_articulation(traj, EstimatorConfig(noise=NOISY, robust=False))
        assert est.joint_type is JointType.REVOLUTE
        w, V = np.linalg.eigh(est.covariance_world)
        keep = w > 1e-10 * w.max()  # |omega| = 1 and the axis-point gauge leave 4 dof
        assert keep.sum() == 4
        z = V[:, keep].T @ (est.twist_world - truth.twist_world)
        nees.append(float(np.sum(z**2 / w[keep])) / keep.sum())
    # 48 chi-square dof in all: the mean is 1 +- 0.2 (1 sigma). Observed ~1.0.
    assert 0.5 < np.mean(nees) < 1.8, nees


# --------------------------------------------------------------------------------------------
# Twist prior (affordance factor) and the paper's type rule
# --------------------------------------------------------------------------------------------


def _one_degree_window(seed):
    rng = np.random.default_rng(seed)
    truth = sample_door(rng)
    traj = measure(truth, np.linspace(0.0, np.deg2rad(1.0), 8), NOISY, rng)
    return truth, traj, TwistPrior.isotropic(truth.twist_world, 1e-3, source="truth")


@pytest.mark.parametrize("seed", range(4))
def test_correct_prior_improves_revolute_fit_on_short_window(seed):
    truth, traj, prior = _one_degree_window(seed)
    without = fit_joint_model(JointType.REVOLUTE, traj)
    with_prior = fit_joint_model(JointType.REVOLUTE, traj, prior=prior)
    s_prior = _similarity(with_prior.twist_world, truth)
    assert s_prior > 0.999
    assert s_prior > _similarity(without.twist_world, truth)


def test_correct_prior_does_not_lower_accuracy_on_short_window():
    """The type is chosen on prior-free fits plus the curvature the prior predicts: a correct prior helps."""
    plain, helped = [], []
    for seed in range(6):
        truth, traj, prior = _one_degree_window(seed)
        plain.append(_similarity(estimate_articulation(traj).twist_world, truth))
        helped.append(_similarity(estimate_articulation(traj, prior=prior).twist_world, truth))
    assert np.mean(helped) > np.mean(plain)
    assert sum(h > 0.99 for h in helped) >= 4, helped


@pytest.mark.parametrize("seed", [0, 1])
def test_paper_type_rule_returns_valid_estimate(seed):
    truth, traj, _ = _one_degree_window(seed)
    est = estimate_articulation(traj, EstimatorConfig(type_rule="paper"))
    assert isinstance(est.joint_type, JointType)
    assert est.type_probabilities is None
    _assert_normalised(est)
    assert est.thetas.shape == (len(traj),) and est.thetas[0] == 0.0
    assert np.all(np.isfinite(est.thetas))
    assert "bic" in est.diagnostics and JointType.SCREW in est.diagnostics["bic"]


@pytest.mark.parametrize("seed", [0, 1])
def test_paper_type_rule_on_clear_door(seed):
    rng = np.random.default_rng(seed)
    truth = sample_door(rng)
    traj = measure(truth, np.linspace(0.0, np.deg2rad(30.0), 15), NOISY, rng)
    est = estimate_articulation(traj, EstimatorConfig(type_rule="paper"))
    assert est.joint_type is JointType.REVOLUTE
    assert _similarity(est.twist_world, truth) > 0.99
    assert est.covariance_world is not None and np.all(np.isfinite(est.covariance_world))


# --------------------------------------------------------------------------------------------
# Robustness and bad input
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gross_outliers_do_not_spoil_converged_door(seed):
    rng = np.random.default_rng(seed)
    truth = sample_door(rng)
    traj = measure(truth, np.linspace(0.0, np.deg2rad(60.0), 40), NOISY, rng)
    positions = traj.positions_world.copy()
    for k in (10, 20, 30):
        jump = rng.normal(size=3)
        positions[k] += 0.05 * jump / np.linalg.norm(jump)  # 5 cm = 50 sigma
    corrupted = Trajectory(positions, traj.quaternions_xyzw, None, "outliers")

    est = estimate_articulation(corrupted, EstimatorConfig(noise=NOISY, robust=True))

    assert est.joint_type is JointType.REVOLUTE
    assert _similarity(est.twist_world, truth) > 0.98


# Minimum sizes (src as of this writing): 2 full poses -- one relative motion fixes a screw -- but
# 3 positions (two points fit any axis through their bisector plane).
@pytest.mark.parametrize("n", [0, 1])
def test_too_few_poses_raise_input_error(n):
    rng = np.random.default_rng(0)
    traj = measure(sample_door(rng), np.linspace(0.0, 0.3, n), NOISY, rng)
    with pytest.raises(InputError, match=rf"at least 2 poses.*got {n}"):
        estimate_articulation(traj)


@pytest.mark.parametrize("n", [0, 1, 2])
def test_too_few_positions_raise_input_error(n):
    rng = np.random.default_rng(0)
    traj = measure(sample_door(rng), np.linspace(0.0, 0.3, n), NOISY, rng, position_only=True)
    with pytest.raises(InputError, match=rf"at least 3 positions.*got {n}"):
        estimate_articulation(traj)


@pytest.mark.parametrize("kind", ["door", "drawer"])
def test_two_poses_give_an_estimate(kind):
    rng = np.random.default_rng(0)
    truth = _truth(kind, rng)
    thetas = [0.0, np.deg2rad(30.0)] if kind == "door" else [0.0, 0.10]
    est = estimate_articulation(measure(truth, thetas, NOISY, rng))
    assert est.joint_type is truth.joint_type
    _assert_normalised(est)
    assert _similarity(est.twist_world, truth) > 0.99
    np.testing.assert_allclose(est.thetas, thetas, atol=0.02)


@pytest.mark.parametrize("position_only", [False, True])
def test_nan_positions_raise_input_error(position_only):
    rng = np.random.default_rng(0)
    traj = measure(sample_door(rng), np.linspace(0.0, 0.3, 6), NOISY, rng, position_only=position_only)
    positions = traj.positions_world.copy()
    positions[3, 1] = np.nan
    with pytest.raises(InputError, match="NaN"):
        estimate_articulation(Trajectory(positions, traj.quaternions_xyzw, None, "bad.csv"))


def test_nan_quaternions_raise_input_error():
    rng = np.random.default_rng(0)
    traj = measure(sample_door(rng), np.linspace(0.0, 0.3, 6), NOISY, rng)
    quats = traj.quaternions_xyzw.copy()
    quats[2, 0] = np.nan
    with pytest.raises(InputError, match="quaternions"):
        estimate_articulation(Trajectory(traj.positions_world, quats, None, "bad.csv"))


def test_unknown_type_rule_raises_input_error():
    with pytest.raises(InputError, match="type_rule"):
        EstimatorConfig(type_rule="nope")


def test_theta_is_positive_at_the_pose_farthest_from_the_first_even_where_another_is_larger():
    """The JSON contract: theta grows from the first pose towards the farthest one. A fit whose angles are not
    monotonic (4 of 1282 real and synthetic windows before this) has its largest |theta| elsewhere."""
    from screwgraph.estimation.articulation_estimate import estimate_from_twist

    xi = np.r_[0.0, 0.0, 2.0, 0.0, -1.0, 0.0]
    thetas = np.array([0.0, -0.2, 0.15, 0.1])  # the largest |theta| is at 1; the farthest pose is 2
    est = estimate_from_twist(JointType.REVOLUTE, xi, thetas, gtsam.Pose3(), np.zeros(3), far_index=2)
    assert est.thetas[2] > 0.0
    np.testing.assert_allclose(est.twist_world, xi / 2.0)
    by_size = estimate_from_twist(JointType.REVOLUTE, xi, thetas, gtsam.Pose3(), np.zeros(3))
    assert by_size.thetas[1] > 0.0 > by_size.thetas[2]  # without far_index: the largest angle, flipped
    np.testing.assert_allclose(by_size.twist_world, -xi / 2.0)
