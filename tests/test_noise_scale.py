"""The noise read from the data (issue 12): leverages, the scale estimators, and the estimator at 0.1 mm and 1 mm."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from screwgraph import metrics
from screwgraph.errors import InputError
from screwgraph.estimation import articulation_graph as ag
from screwgraph.estimation import noise_scale as ns
from screwgraph.estimation.batch_estimator import estimate_articulation
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.estimation.factors.projected_articulation_factor import ProjectedArticulation
from screwgraph.estimation.joint_parameters import twist_and_jacobian
from screwgraph.estimation.model_fit import fit_joint_model
from screwgraph.noise_profile import NOISE_PROFILES, MeasurementNoise
from screwgraph.screw import JointType
from screwgraph.synthetic import measure, noisy_pose, sample_door, sample_drawer
from screwgraph.trajectory import Trajectory

ENCODER, NOISY = NOISE_PROFILES["encoder"], NOISE_PROFILES["noisy"]
#: What the CLI assumes when it is told nothing: ten times the encoder profile.
CLI_DEFAULT = MeasurementNoise()


def _fitted(model, trajectory, noise):
    config = EstimatorConfig(noise=noise, noise_scale="given")
    fit = fit_joint_model(model, trajectory, config)
    data = ProjectedArticulation(model, trajectory, noise, False, config.model_sigma_ratio, fit.thetas)
    xi, dxi_dparams = twist_and_jacobian(model, fit.values, ag.KEY_XI)
    T = fit.T_world_ref
    return fit, data, xi, dxi_dparams, T.rotation().matrix(), np.asarray(T.translation())


def _numerical_hat_diagonal(data, xi, dxi_dparams, R_B, t_B, thetas, eps=1e-6):
    """Central differences of the whitened residuals in the joint parameters (through dxi_dparams), a right
    perturbation of T_world_B and every free angle; the diagonal of J (J^T J)^+ J^T."""
    def residual(dp, dB, dtheta):
        R, t = R_B, t_B
        if np.any(dB):
            T = gtsam.Pose3(gtsam.Rot3(R_B), t_B).retract(dB)
            R, t = T.rotation().matrix(), np.asarray(T.translation())
        th = thetas.copy()
        th[1:] += dtheta
        return data._whitened(xi + dxi_dparams @ dp, R, t, th)[0].ravel()

    k, n = dxi_dparams.shape[1], len(thetas)
    sizes = [k, 6, n - 1]
    columns = []
    for block, size in enumerate(sizes):
        for i in range(size):
            args = [np.zeros(s) for s in sizes]
            args[block][i] = eps
            plus = residual(*args)
            args[block][i] = -eps
            columns.append((plus - residual(*args)) / (2 * eps))
    J = np.column_stack(columns)
    U, s, _ = np.linalg.svd(J, full_matrices=False)
    U = U[:, s > 1e-7 * s[0]]
    return np.sum(U**2, axis=1).reshape(n, -1)


@pytest.mark.parametrize("model, kind, has_orientation", [
    (JointType.REVOLUTE, "door", True), (JointType.PRISMATIC, "drawer", True), (JointType.REVOLUTE, "door", False)])
def test_leverages_match_the_hat_matrix_of_central_differences(model, kind, has_orientation):
    rng = np.random.default_rng(5)
    truth = sample_door(rng) if kind == "door" else sample_drawer(rng)
    span = 0.6 if kind == "door" else 0.25
    trajectory = measure(truth, np.linspace(0.0, span, 8), NOISY, rng)
    if not has_orientation:
        trajectory = Trajectory(positions_world=trajectory.positions_world)
    fit, data, xi, dxi_dparams, R_B, t_B = _fitted(model, trajectory, NOISY)

    h = data.leverages(xi, R_B, t_B, dxi_dparams)
    numerical = _numerical_hat_diagonal(data, xi, dxi_dparams, R_B, t_B, data.solve_angles(xi, R_B, t_B))

    # At the optimum Kaufman's projection is exact to first order; 1e-5 is the central differences' error.
    np.testing.assert_allclose(h, numerical, atol=1e-5)
    # The hat matrix's trace is the number of parameters the fit has: the joint's, T_world_B's, the angles.
    assert h.sum() == pytest.approx(fit.n_params + fit.n_local, abs=1e-6)


def test_winsorised_scale_is_consistent_on_clean_data_and_bounded_by_an_outlier():
    rng = np.random.default_rng(0)
    q = 4.0 * rng.chisquare(3, size=(400, 30))
    estimates = np.array([ns.winsorised_scale2(row) for row in q])
    assert estimates.mean() == pytest.approx(4.0, rel=0.03)  # unbiased to 3 % over 400 draws
    spoiled = q[0].copy()
    spoiled[0] = 1e9
    assert ns.winsorised_scale2(spoiled) < 1.5 * ns.winsorised_scale2(q[0])


def test_residual_scales_undo_the_leverage_and_keep_one_without_degrees_of_freedom():
    rng = np.random.default_rng(1)
    h = rng.uniform(0.0, 0.8, size=(2000, 6))
    w = 0.1 * rng.standard_normal((2000, 6)) * np.sqrt(1.0 - h)  # residuals of noise 0.1 after the fit took h
    (rotation, dof_r), (position, dof_p) = ns.residual_scales(w, h, position_only=False)
    assert rotation == pytest.approx(0.1, rel=0.05) and position == pytest.approx(0.1, rel=0.05)
    assert dof_r == pytest.approx(np.sum(1 - h[:, :3])) and dof_p == pytest.approx(np.sum(1 - h[:, 3:]))
    assert ns.residual_scales(w[:, :3], np.ones((2000, 3)), position_only=True) == [(1.0, 0.0)]


def test_shrinkage_keeps_the_assumption_without_data_follows_much_data_and_floors_noise_free_data():
    assumed = MeasurementNoise(1e-3, 0.01)
    kept = ns.shrunk_noise(assumed, assumed, [(0.1, 0.0), (0.1, 0.0)], False)
    assert kept.sigma_position_m == pytest.approx(1e-3) and kept.rotation_sigmas_rad == pytest.approx(np.full(3, 0.01))
    many = ns.shrunk_noise(assumed, assumed, [(0.1, 1e6), (0.1, 1e6)], False)
    assert many.sigma_position_m == pytest.approx(1e-4, rel=1e-4)
    assert many.rotation_sigmas_rad == pytest.approx(np.full(3, 1e-3), rel=1e-4)
    exact = ns.shrunk_noise(assumed, assumed, [(1e-12, 1e6), (1e-12, 1e6)], False)
    assert exact.sigma_position_m == ns.FLOOR_POSITION_M
    assert exact.rotation_sigmas_rad == pytest.approx(np.full(3, ns.FLOOR_ROTATION_RAD))


def test_drifting_residuals_count_as_fewer_measurements_and_white_ones_as_all():
    rng = np.random.default_rng(3)
    white = rng.standard_normal((5000, 6))
    assert ns.correlation_inflation(white, position_only=False) == pytest.approx([1.0, 1.0], abs=0.03)
    rho, drift = 0.6, np.zeros((5000, 3))
    for k in range(1, 5000):  # an AR(1) process: n of them tell as much as n (1 - rho) / (1 + rho) white ones
        drift[k] = rho * drift[k - 1] + rng.standard_normal(3)
    assert ns.correlation_inflation(drift, position_only=True) == pytest.approx([2.0], rel=0.05)
    shuffled = drift[rng.permutation(5000)]  # rows in no time order: no correlation to count
    assert ns.correlation_inflation(shuffled, position_only=True) == pytest.approx([1.0], abs=0.03)


@pytest.mark.parametrize("kind", ["door", "drawer"])
def test_second_differences_read_the_noise_of_a_moving_part(kind):
    rng = np.random.default_rng(2)
    truth = sample_door(rng) if kind == "door" else sample_drawer(rng)
    trajectory = measure(truth, np.linspace(0.0, 0.3, 400), NOISY, rng)
    noise = ns.second_difference_noise(trajectory, CLI_DEFAULT)
    # 400 poses: the estimate's own spread is about 5 %; a motion sampled this densely adds almost nothing.
    assert noise.sigma_position_m == pytest.approx(NOISY.sigma_position_m, rel=0.15)
    assert noise.rotation_sigmas_rad == pytest.approx(NOISY.rotation_sigmas_rad, rel=0.15)
    assert ns.second_difference_noise(trajectory.subset(np.arange(2)), CLI_DEFAULT) == CLI_DEFAULT


@pytest.mark.parametrize("seed", range(5))
def test_a_clean_half_degree_turn_under_the_cli_noise_is_a_door_not_rigid(seed):
    """The issue's case: 0.1 mm / 0.05 deg data, 1 mm / 0.5 deg assumed; the old estimator called 6 in 10 rigid."""
    rng = np.random.default_rng([seed, 12])
    truth = sample_door(rng)
    trajectory = measure(truth, np.linspace(0.0, np.deg2rad(0.5), 10), ENCODER, rng)

    est = estimate_articulation(trajectory, EstimatorConfig(noise=CLI_DEFAULT))

    assert est.joint_type is JointType.REVOLUTE
    assert metrics.tangent_similarity(est.twist_world, truth.grasp_position, truth.grasp_velocity, np.pi / 2) > 0.95
    read = est.diagnostics["noise"]
    assert read["estimated"] and read["sigma_position_m"] < 3 * ENCODER.sigma_position_m


@pytest.mark.parametrize("seed", range(5))
def test_a_clean_two_millimetre_slide_under_the_cli_noise_is_a_drawer(seed):
    rng = np.random.default_rng([seed, 13])
    truth = sample_drawer(rng)
    trajectory = measure(truth, np.linspace(0.0, 0.004, 10), ENCODER, rng)

    est = estimate_articulation(trajectory, EstimatorConfig(noise=CLI_DEFAULT))

    assert est.joint_type is JointType.PRISMATIC
    assert metrics.tangent_similarity(est.twist_world, truth.grasp_position, truth.grasp_velocity, 0.4) > 0.99


def test_a_part_at_rest_is_rigid_whatever_noise_is_assumed():
    """Rigid only when nothing moved beyond the noise. 20 poses at rest: clean ones with the CLI's assumption
    (ten times their noise), noisy ones assumed clean (a tenth of theirs), against noisy ones with the true
    noise given. With the noise as given (the old default), the noisy poses assumed clean were never rigid."""
    counts = {"clean, CLI assumed": 0, "noisy, clean assumed": 0, "noisy, true noise given": 0}
    for seed in range(30):
        rng = np.random.default_rng([seed, 14])
        T = sample_door(rng).grasp_pose(0.0)
        clean = Trajectory.from_poses([noisy_pose(T, ENCODER, rng) for _ in range(20)])
        noisy = Trajectory.from_poses([noisy_pose(T, NOISY, rng) for _ in range(20)])
        cases = {"clean, CLI assumed": (clean, EstimatorConfig(noise=CLI_DEFAULT)),
                 "noisy, clean assumed": (noisy, EstimatorConfig(noise=ENCODER)),
                 "noisy, true noise given": (noisy, EstimatorConfig(noise=NOISY, noise_scale="given"))}
        for name, (trajectory, config) in cases.items():
            counts[name] += estimate_articulation(trajectory, config).joint_type is JointType.RIGID
    # Measured on these seeds: 29, 22 and 28 of 30. Reading the noise from 20 poses costs rigid calls when the
    # assumption is ten times too small (the estimate is pulled towards it a little, and varies); the test
    # holds the cost to a quarter. (With the shrinkage at 2 pseudo degrees of freedom, it was 1 in 30 at 10 poses.)
    assert counts["clean, CLI assumed"] >= counts["noisy, true noise given"] - 3, counts
    assert counts["noisy, clean assumed"] >= counts["noisy, true noise given"] - 7, counts
    assert counts["noisy, true noise given"] >= 24, counts


def test_noise_ten_times_smaller_than_assumed_is_read_from_the_residuals():
    rng = np.random.default_rng(15)
    truth = sample_door(rng)
    trajectory = measure(truth, np.linspace(0.0, 1.0, 40), ENCODER, rng)

    est = estimate_articulation(trajectory, EstimatorConfig(noise=CLI_DEFAULT))

    read = est.diagnostics["noise"]
    assert read["sigma_position_m"] == pytest.approx(ENCODER.sigma_position_m, rel=0.3)
    assert read["sigma_rotation_rad"] == pytest.approx(ENCODER.rotation_sigmas_rad, rel=0.3)
    given = estimate_articulation(trajectory, EstimatorConfig(noise=CLI_DEFAULT, noise_scale="given"))
    assert not given.diagnostics["noise"]["estimated"]
    assert given.diagnostics["noise"]["sigma_position_m"] == CLI_DEFAULT.sigma_position_m


def test_an_unknown_noise_scale_is_rejected_by_name():
    with pytest.raises(InputError, match="noise_scale must be one of estimated, given; got 'guess'"):
        EstimatorConfig(noise_scale="guess")
