"""The factor with part poses and angles eliminated (estimation/factors/projected_articulation_factor).

Jacobians are compared with central differences (step 1e-6) taken through GTSAM's own retractions:

* at fixed angles, ``dw/d xi`` and ``dw/d delta_B`` against differences of the whitened residual, at random
  points, near theta = 0, for a pure translation and near a half turn; tolerance 1e-5 absolute on entries
  of O(1) to O(1e3) (whitened by 1 mm and 0.5 deg), far above the differences' round-off (~1e-8 relative)
  and far below a wrong sign or a missing adjoint;
* the factor's own ``linearize`` (angles re-solved, Kaufman's projection, Huber) against differences of its
  error on data that lie on the motion up to 1e-6 of noise: Kaufman's form drops a term proportional to
  the residual, so it is exact only there (relative tolerance 1e-4);
* the robust transform against differences of ``e(w)`` alone.

The eliminated fit is then compared with the paper's full graph on the same data (the reference of
issue 12): same joint type, tangent similarities to the truth within 0.01.
"""

from __future__ import annotations

import zlib

import gtsam
import numpy as np
import pytest

from screwgraph.estimation.batch_estimator import estimate_articulation
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.estimation.factors.projected_articulation_factor import ProjectedArticulation
from screwgraph.estimation.joint_parameters import insert_joint_parameter, twist_and_jacobian
from screwgraph.metrics import tangent_similarity
from screwgraph.noise_profile import NOISE_PROFILES, MeasurementNoise
from screwgraph.screw import JointType
from screwgraph.synthetic import measure, sample_door, sample_drawer
from screwgraph.trajectory import Trajectory

STEP = 1e-6
JAC_ATOL = 1e-5
#: Central differences err in proportion to the entry (whitened entries reach about 40): 3000 draws of the
#: pure-translation screw failed 9 times on atol alone, by at most 4e-7 of the entry.
JAC_RTOL = 1e-6
NOISE = MeasurementNoise(1e-3, float(np.deg2rad(0.5)))
K_XI, K_B = 0, 1


def _unit(rng, n=3):
    x = rng.normal(size=n)
    return x / np.linalg.norm(x)


def _pose(rng, angle=None, max_t=1.0):
    angle = rng.uniform(0.0, 3.0) if angle is None else angle
    return gtsam.Pose3(gtsam.Rot3.Expmap(_unit(rng) * angle), rng.uniform(-max_t, max_t, 3))


def _trajectory(rng, n, position_only, regime):
    """Measured poses anywhere (the residuals are large): only the Jacobians' algebra is under test."""
    if regime == "near_pi":
        poses = [_pose(rng, np.pi - 1e-3) for _ in range(n)]
    else:
        poses = [_pose(rng) for _ in range(n)]
    traj = Trajectory.from_poses(poses)
    return Trajectory(traj.positions_world) if position_only else traj


def _values(model, rng, regime):
    values = gtsam.Values()
    if model is JointType.REVOLUTE:
        values.insert(K_XI, _pose(rng))
    elif model is JointType.PRISMATIC:
        values.insert(K_XI, gtsam.Unit3(_unit(rng)))
    else:
        omega = np.zeros(3) if regime == "pure_translation" else _unit(rng) * rng.uniform(0.3, 2.0)
        values.insert(K_XI, np.r_[omega, rng.uniform(-1.5, 1.5, 3)])
    values.insert(K_B, _pose(rng))
    return values


def _thetas(rng, n, regime):
    if regime == "near_zero":
        return np.r_[0.0, rng.uniform(-1e-7, 1e-7, n - 1)]
    if regime == "near_pi":
        return np.r_[0.0, np.full(n - 1, np.pi - 1e-3)]
    return np.r_[0.0, rng.uniform(-2.0, 2.0, n - 1)]


def _whitened_at(data, values, thetas):
    xi, _ = twist_and_jacobian(data.model, values, K_XI)
    T = values.atPose3(K_B)
    return data._whitened(xi, T.rotation().matrix(), np.asarray(T.translation()), thetas)


def _numerical(f, values, key, dim):
    cols = []
    for i in range(dim):
        d = np.zeros(dim)
        d[i] = STEP
        plus, minus = gtsam.VectorValues(), gtsam.VectorValues()
        plus.insert(key, d), minus.insert(key, -d)
        for k in values.keys():
            if k != key:
                z = np.zeros(values.zeroVectors().at(k).size)
                plus.insert(k, z), minus.insert(k, z)
        cols.append((f(values.retract(plus)) - f(values.retract(minus))).ravel() / (2 * STEP))
    return np.column_stack(cols)


@pytest.mark.parametrize("position_only", [False, True])
@pytest.mark.parametrize("model,regime", [
    (JointType.SCREW, "random"), (JointType.SCREW, "near_zero"), (JointType.SCREW, "pure_translation"),
    (JointType.SCREW, "near_pi"), (JointType.REVOLUTE, "random"), (JointType.REVOLUTE, "near_pi"),
    (JointType.PRISMATIC, "random"), (JointType.PRISMATIC, "near_zero"),
])
def test_fixed_angle_jacobians_match_central_differences(model, regime, position_only) -> None:
    # A seed of the case's name (crc32: Python's str hash changes with every process, and so did the draws).
    rng = np.random.default_rng(zlib.crc32(f"{model.value}-{regime}-{position_only}".encode()))
    n = 5
    data = ProjectedArticulation(model, _trajectory(rng, n, position_only, regime), NOISE, False, 0.1, np.zeros(n))
    values = _values(model, rng, regime)
    thetas = _thetas(rng, n, regime)
    _, j, cache = _whitened_at(data, values, thetas)
    d_xi, d_B = data._jacobians(thetas, cache)
    _, dxi_dparams = twist_and_jacobian(model, values, K_XI)
    w_of = lambda v: _whitened_at(data, v, thetas)[0]  # noqa: E731
    dim_xi = dxi_dparams.shape[1]
    np.testing.assert_allclose(d_xi.reshape(-1, 6) @ dxi_dparams, _numerical(w_of, values, K_XI, dim_xi),
                               rtol=JAC_RTOL, atol=JAC_ATOL)
    np.testing.assert_allclose(d_B.reshape(-1, 6), _numerical(w_of, values, K_B, 6), rtol=JAC_RTOL, atol=JAC_ATOL)
    # d w / d theta, one angle at a time.
    for k in range(1, n):
        step = np.zeros(n)
        step[k] = STEP
        numeric = (_whitened_at(data, values, thetas + step)[0] - _whitened_at(data, values, thetas - step)[0]) / (2 * STEP)
        np.testing.assert_allclose(j[k], numeric[k], rtol=JAC_RTOL, atol=JAC_ATOL)
        assert np.allclose(np.delete(numeric, k, axis=0), 0.0, atol=1e-9), "theta_k moves only measurement k"


def _on_motion(model, position_only, rng, noise_scale=1e-6):
    truth = sample_door(rng) if model is JointType.REVOLUTE else sample_drawer(rng)
    span = 0.6 if model is JointType.REVOLUTE else 0.2
    thetas = np.linspace(0.0, span, 8)
    tiny = MeasurementNoise(noise_scale, noise_scale)
    return measure(truth, thetas, tiny, rng, position_only=position_only), truth, thetas


@pytest.mark.parametrize("robust", [False, True])
@pytest.mark.parametrize("position_only", [False, True])
@pytest.mark.parametrize("model", [JointType.REVOLUTE, JointType.PRISMATIC, JointType.SCREW])
def test_eliminated_factor_linearises_to_the_derivative_of_its_error(model, position_only, robust) -> None:
    """Near the motion (residuals ~1e-3 sigma) Kaufman's projected Jacobian is the derivative of the error."""
    rng = np.random.default_rng(7)
    traj, truth, thetas = _on_motion(JointType.PRISMATIC if model is JointType.PRISMATIC else JointType.REVOLUTE,
                                     position_only, rng)
    T_world_B = traj.pose(0) if traj.has_orientation else gtsam.Pose3(truth.grasp_pose(0.0).rotation(), traj.positions_world[0])
    xi_ref = T_world_B.inverse().AdjointMap() @ np.asarray(truth.twist_world)
    # Off the optimum by a little, so that the derivative is not zero.
    values = gtsam.Values()
    insert_joint_parameter(values, K_XI, model, xi_ref)
    values.insert(K_B, T_world_B.retract(rng.normal(scale=1e-5, size=6)))
    data = ProjectedArticulation(model, traj, NOISE, robust, 0.1, thetas)
    factor = data.factor(K_XI, K_B)
    A, b = factor.linearize(values).jacobian()
    e_of = lambda v: np.asarray(factor.unwhitenedError(v))  # noqa: E731
    numeric = np.hstack([_numerical(e_of, values, K_XI, values.zeroVectors().at(K_XI).size),
                         _numerical(e_of, values, K_B, 6)])
    scale = np.abs(numeric).max()
    np.testing.assert_allclose(A, numeric, rtol=0.0, atol=1e-4 * scale)
    np.testing.assert_allclose(b, -e_of(values), atol=1e-8)  # the angles are re-solved to 1e-9 (whitened)
    assert factor.error(values) == pytest.approx(0.5 * float(e_of(values) @ e_of(values)), rel=1e-12)


def test_robust_transform_is_the_derivative_of_the_huber_residual() -> None:
    rng = np.random.default_rng(3)
    data = ProjectedArticulation(JointType.SCREW, _trajectory(rng, 4, False, "random"), NOISE, True, 0.1, np.zeros(4))
    k = data.huber
    w = rng.normal(size=(4, 6)) * np.array([[0.1], [1.0], [2.0 * k], [5.0 * k]])  # inliers and outliers
    J = np.tile(np.eye(6), (4, 1, 1))
    e, d_xi, _ = data._robust(w, J.copy(), J.copy(), True)
    for n in range(4):
        x = np.linalg.norm(w[n])
        rho = 0.5 * x * x if x <= k else k * x - 0.5 * k * k
        assert 0.5 * e[n] @ e[n] == pytest.approx(rho, rel=1e-12), "0.5 |e|^2 is GTSAM's Huber cost"
        numeric = np.column_stack([(data._robust(w + dw, J.copy(), J.copy(), False)[0][n]
                                    - data._robust(w - dw, J.copy(), J.copy(), False)[0][n]) / (2 * STEP)
                                   for dw in (np.eye(6)[i] * STEP * (np.arange(4) == n)[:, None] for i in range(6))])
        np.testing.assert_allclose(d_xi[n], numeric, atol=1e-6)


def test_angles_are_the_minimisers_of_each_measurement_cost() -> None:
    rng = np.random.default_rng(11)
    traj, truth, thetas = _on_motion(JointType.REVOLUTE, False, rng, noise_scale=1e-3)
    data = ProjectedArticulation(JointType.SCREW, traj, NOISE, True, 0.1, thetas + rng.normal(scale=0.05, size=thetas.size))
    T_B = traj.pose(0)
    xi_ref = T_B.inverse().AdjointMap() @ np.asarray(truth.twist_world)
    R_B, t_B = T_B.rotation().matrix(), np.asarray(T_B.translation())
    best = data.solve_angles(xi_ref, R_B, t_B)
    assert best[0] == 0.0
    for k in range(1, len(best)):
        costs = []
        for delta in (-1e-4, 0.0, 1e-4):
            trial = best.copy()
            trial[k] += delta
            w, _, _ = data._whitened(xi_ref, R_B, t_B, trial)
            costs.append(float(w[k] @ w[k]))
        assert costs[1] <= min(costs[0], costs[2]), f"theta_{k} is not at its minimum"


@pytest.mark.parametrize("seed", range(6))
def test_eliminated_fit_matches_the_full_graph(seed) -> None:
    """Issue 12's reference: the same type and twist as the paper's graph with part poses and angles as variables."""
    rng = np.random.default_rng(100 + seed)
    kind = ("door", "drawer")[seed % 2]
    truth = sample_door(rng) if kind == "door" else sample_drawer(rng)
    noise = NOISE_PROFILES["noisy"]
    span = np.deg2rad(10.0) if kind == "door" else 0.04
    traj = measure(truth, np.linspace(0.0, span, (5, 10, 20)[seed % 3]), noise, rng, position_only=seed >= 4)
    full = estimate_articulation(traj, EstimatorConfig(noise=noise, angles="variables"))
    eliminated = estimate_articulation(traj, EstimatorConfig(noise=noise, angles="eliminated"))
    assert eliminated.joint_type == full.joint_type
    similarity = [tangent_similarity(e.twist_world, truth.grasp_position, truth.grasp_velocity, span)
                  for e in (full, eliminated)]
    assert abs(similarity[0] - similarity[1]) < 0.01, similarity
