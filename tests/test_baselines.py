"""Tests of the closed-form fits (line, circle, two-pose shortcut) and the Sturm-style BIC baseline."""

from __future__ import annotations

import time

import gtsam
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from screwgraph.estimation.geometric_fits import fit_circle, fit_line
from screwgraph.estimation.two_pose_shortcut import (
    ClosedFormEstimate,
    two_pose_estimate,
)
from screwgraph.experiments.baselines import (
    CIRCLE_PARAMETERS,
    LINE_PARAMETERS,
    bic_probabilities,
    bic_scores,
    gaussian_log_likelihood,
    sturm_estimate,
)
from screwgraph.screw import JointType
from screwgraph.trajectory import Trajectory

SEEDS = range(8)


# --------------------------------------------------------------------------------------------
# Synthetic data
# --------------------------------------------------------------------------------------------


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _random_frame(rng):
    """A random unit axis ``a`` and two unit vectors ``u, w`` with ``(u, w, a)`` right-handed."""
    a = _unit(rng.normal(size=3))
    u = _unit(np.cross(a, rng.normal(size=3)))
    return a, u, np.cross(a, u)


def _circle_points(rng, n=100, arc_deg=None, noise=0.0):
    """Points on a random circle; returns (points, centre, axis, radius, angles)."""
    a, u, w = _random_frame(rng)
    centre = rng.uniform(-1.0, 1.0, 3)
    radius = rng.uniform(0.3, 0.6)
    arc = np.deg2rad(rng.uniform(20.0, 120.0) if arc_deg is None else arc_deg)
    theta = np.linspace(0.0, arc, n) + rng.uniform(-np.pi, np.pi)
    pts = centre + radius * (np.outer(np.cos(theta), u) + np.outer(np.sin(theta), w))
    return pts + rng.normal(scale=noise, size=pts.shape), centre, a, radius, theta - theta[0]


def _revolute_twist(axis, point) -> np.ndarray:
    """Zero-pitch unit twist about the line ``point + s * axis``: ``[a, -a x c]``."""
    a = _unit(axis)
    return np.concatenate([a, -np.cross(a, point)])


def _revolute_poses(rng, arc_deg=60.0, n=50, pitch=0.0):
    """Grasp poses ``T(theta) = Exp(xi_world theta) T0`` for a door; theta from 0 to arc."""
    a, u, _ = _random_frame(rng)
    axis_point = rng.uniform(-1.0, 1.0, 3)
    radius = rng.uniform(0.3, 0.6)
    height = rng.uniform(-0.3, 0.3)
    t0 = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), axis_point + radius * u + height * a)
    xi = _revolute_twist(a, axis_point) + np.concatenate([np.zeros(3), pitch * a])
    thetas = np.linspace(0.0, np.deg2rad(arc_deg), n)
    poses = [gtsam.Pose3.Expmap(xi * t).compose(t0) for t in thetas]
    closest = axis_point + a * (a @ (t0.translation() - axis_point))
    return poses, _revolute_twist(a, axis_point), closest


def _prismatic_poses(rng, length=0.2, n=50):
    """Drawer poses ``T(d) = Exp([0, v] d) T0`` with unit ``v`` and a fixed orientation."""
    v = _unit(rng.normal(size=3))
    t0 = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), rng.uniform(-1.0, 1.0, 3))
    xi = np.concatenate([np.zeros(3), v])
    return [gtsam.Pose3.Expmap(xi * d).compose(t0) for d in np.linspace(0.0, length, n)], v


def _line_points(rng, length=0.2, n=100, noise=0.0):
    d = _unit(rng.normal(size=3))
    start = rng.uniform(-1.0, 1.0, 3)
    pts = start + np.outer(np.linspace(0.0, length, n), d)
    return pts + rng.normal(scale=noise, size=pts.shape), d


def _angle_deg(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(_unit(a) @ _unit(b), -1.0, 1.0))))


def _assert_normalised(est: ClosedFormEstimate):
    omega, v = est.twist_world[:3], est.twist_world[3:]
    assert est.twist_world.shape == (6,) and np.all(np.isfinite(est.twist_world))
    assert np.linalg.norm(est.axis_direction) == pytest.approx(1.0, abs=1e-12)
    if est.joint_type == "revolute":
        assert np.linalg.norm(omega) == pytest.approx(1.0, abs=1e-12)
        assert omega @ v == pytest.approx(0.0, abs=1e-9)
        np.testing.assert_allclose(omega, est.axis_direction, atol=1e-12)
        np.testing.assert_allclose(v, -np.cross(omega, est.axis_point), atol=1e-9)
    else:
        assert est.joint_type == "prismatic" and est.axis_point is None
        np.testing.assert_allclose(omega, 0.0, atol=0.0)
        assert np.linalg.norm(v) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(v, est.axis_direction, atol=1e-12)


# --------------------------------------------------------------------------------------------
# fit_circle / fit_line
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_fit_circle_exact_recovers_circle(seed):
    rng = np.random.default_rng(seed)
    pts, centre, axis, radius, angles = _circle_points(rng, n=int(rng.integers(10, 300)))
    fit = fit_circle(pts)
    np.testing.assert_allclose(fit.centre, centre, atol=1e-6)
    assert fit.radius == pytest.approx(radius, abs=1e-6)
    assert _angle_deg(fit.normal, axis) < 1e-6  # the generating arc runs positively about axis
    assert np.abs(fit.residuals).max() < 1e-8
    np.testing.assert_allclose(fit.angles, angles, atol=1e-6)


@pytest.mark.parametrize("seed", SEEDS)
def test_fit_circle_noisy_recovers_circle(seed):
    rng = np.random.default_rng(100 + seed)
    arc_deg = rng.uniform(60.0, 120.0)
    pts, centre, axis, radius, _ = _circle_points(rng, n=200, arc_deg=arc_deg, noise=1e-3)
    fit = fit_circle(pts)
    assert np.linalg.norm(fit.centre - centre) < 0.01
    assert abs(fit.radius - radius) < 0.005
    assert _angle_deg(fit.normal, axis) < 2.0
    rms = np.sqrt(np.mean(np.sum(fit.residuals**2, axis=1)))
    assert rms < 1e-3 * np.sqrt(3.0)  # the fit never does worse than the generating circle


@pytest.mark.parametrize("seed", SEEDS)
def test_fit_circle_noisy_short_arc(seed):
    """A 20 degree arc at 1 mm noise: the curvature is less well determined, but still found."""
    rng = np.random.default_rng(200 + seed)
    pts, centre, axis, radius, _ = _circle_points(rng, n=300, arc_deg=20.0, noise=1e-3)
    fit = fit_circle(pts)
    assert np.linalg.norm(fit.centre - centre) < 0.08
    assert abs(fit.radius - radius) < 0.08
    assert _angle_deg(fit.normal, axis) < 10.0


def test_fit_circle_full_turn_and_more():
    rng = np.random.default_rng(7)
    pts, centre, axis, radius, angles = _circle_points(rng, n=400, arc_deg=400.0)
    fit = fit_circle(pts)
    np.testing.assert_allclose(fit.centre, centre, atol=1e-6)
    assert fit.angles[-1] == pytest.approx(np.deg2rad(400.0), abs=1e-6)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    arc_deg=st.floats(20.0, 120.0),
    n=st.integers(5, 200),
)
def test_fit_circle_exact_property(seed, arc_deg, n):
    pts, centre, axis, radius, _ = _circle_points(np.random.default_rng(seed), n=n, arc_deg=arc_deg)
    fit = fit_circle(pts)
    np.testing.assert_allclose(fit.centre, centre, atol=1e-6)
    assert fit.radius == pytest.approx(radius, abs=1e-6)
    assert fit.normal @ axis == pytest.approx(1.0, abs=1e-9)
    assert fit.angles[-1] > 0.0


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("noise", [0.0, 1e-3])
def test_fit_line_recovers_direction(seed, noise):
    rng = np.random.default_rng(300 + seed)
    pts, d = _line_points(rng, length=0.2, n=150, noise=noise)
    fit = fit_line(pts)
    assert np.linalg.norm(fit.direction) == pytest.approx(1.0, abs=1e-12)
    assert fit.direction @ d > 0.0  # last point ahead of the first
    assert _angle_deg(fit.direction, d) < (1e-6 if noise == 0.0 else 1.0)
    assert np.abs(fit.residuals @ fit.direction).max() < 1e-12  # perpendicular residuals
    if noise == 0.0:
        assert np.abs(fit.residuals).max() < 1e-12
        # the point lies on the true line
        off = (fit.point - pts[0]) - ((fit.point - pts[0]) @ d) * d
        assert np.linalg.norm(off) < 1e-12


def test_fit_line_direction_follows_motion():
    rng = np.random.default_rng(3)
    pts, d = _line_points(rng)
    assert fit_line(pts).direction @ d > 0.99
    assert fit_line(pts[::-1]).direction @ d < -0.99


# --------------------------------------------------------------------------------------------
# BIC model selection
# --------------------------------------------------------------------------------------------


def test_log_likelihood_and_bic_formulas():
    r = np.array([[1e-3, 0.0, -2e-3], [0.0, 1e-3, 0.0]])
    sigma = 1e-3
    expected = -0.5 * 6.0 - 3.0 * np.log(2.0 * np.pi * sigma**2)
    assert gaussian_log_likelihood(r, sigma) == pytest.approx(expected)
    pts, _ = _line_points(np.random.default_rng(0), n=30, noise=1e-3)
    line, circle = fit_line(pts), fit_circle(pts)
    bic = bic_scores(line, circle, sigma)
    n = 3 * 30
    assert bic[JointType.PRISMATIC] == pytest.approx(
        -2 * gaussian_log_likelihood(line.residuals, sigma) + LINE_PARAMETERS * np.log(n))
    assert bic[JointType.REVOLUTE] == pytest.approx(
        -2 * gaussian_log_likelihood(circle.residuals, sigma) + CIRCLE_PARAMETERS * np.log(n))
    probs = bic_probabilities({JointType.REVOLUTE: 10.0, JointType.PRISMATIC: 12.0})
    assert probs[JointType.REVOLUTE] == pytest.approx(1.0 / (1.0 + np.exp(-1.0)))
    assert sum(probs.values()) == pytest.approx(1.0)
    assert bic_probabilities({JointType.REVOLUTE: 0.0, JointType.PRISMATIC: 1e6})[JointType.REVOLUTE] == 1.0


@pytest.mark.parametrize("seed", SEEDS)
def test_bic_picks_revolute_for_door_arc(seed):
    rng = np.random.default_rng(400 + seed)
    pts, centre, axis, _, _ = _circle_points(rng, n=100, arc_deg=60.0, noise=1e-3)
    est = sturm_estimate(Trajectory(pts), sigma_position_m=1e-3)
    assert est.joint_type == "revolute"
    assert est.type_probabilities[JointType.REVOLUTE] > 0.99
    assert sum(est.type_probabilities.values()) == pytest.approx(1.0)
    assert est.bic[JointType.REVOLUTE] < est.bic[JointType.PRISMATIC]
    assert _angle_deg(est.axis_direction, axis) < 3.0
    assert np.linalg.norm(est.axis_point - centre) < 0.02
    _assert_normalised(est)


@pytest.mark.parametrize("seed", SEEDS)
def test_bic_picks_prismatic_for_drawer_line(seed):
    rng = np.random.default_rng(500 + seed)
    pts, d = _line_points(rng, length=0.2, n=100, noise=1e-3)
    est = sturm_estimate(Trajectory(pts), sigma_position_m=1e-3)
    assert est.joint_type == "prismatic"
    assert est.type_probabilities[JointType.PRISMATIC] > 0.9
    assert est.bic[JointType.PRISMATIC] < est.bic[JointType.REVOLUTE]
    assert _angle_deg(est.axis_direction, d) < 1.0
    _assert_normalised(est)


def test_circle_never_fits_worse_than_line():
    """The circle model contains the line as a limit, so its squared error is not larger."""
    for seed in range(5):
        pts, _ = _line_points(np.random.default_rng(600 + seed), n=200, noise=1e-3)
        line, circle = fit_line(pts), fit_circle(pts)
        assert np.sum(circle.residuals**2) <= np.sum(line.residuals**2) * (1.0 + 1e-9)


# --------------------------------------------------------------------------------------------
# Orientation conventions
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("side", [1.0, -1.0])
@pytest.mark.parametrize("seed", range(4))
def test_sturm_revolute_orientation_both_hinge_sides(side, seed):
    rng = np.random.default_rng(700 + seed)
    poses, xi_true, closest = _revolute_poses(rng, arc_deg=side * 70.0)
    traj = Trajectory.from_poses(poses)
    est = sturm_estimate(traj, sigma_position_m=1e-3)
    assert est.joint_type == "revolute"
    _assert_normalised(est)
    # opening the other way flips the axis so that theta stays positive
    np.testing.assert_allclose(est.twist_world, side * xi_true, atol=1e-8)
    np.testing.assert_allclose(est.axis_point, closest, atol=1e-8)
    theta = np.deg2rad(70.0)
    p_last = gtsam.Pose3.Expmap(est.twist_world * theta).transformFrom(traj.positions_world[0])
    np.testing.assert_allclose(p_last, traj.positions_world[-1], atol=1e-8)


@pytest.mark.parametrize("side", [1.0, -1.0])
@pytest.mark.parametrize("seed", range(4))
def test_two_pose_revolute_orientation_both_hinge_sides(side, seed):
    rng = np.random.default_rng(800 + seed)
    poses, xi_true, closest = _revolute_poses(rng, arc_deg=side * 70.0)
    est = two_pose_estimate(Trajectory.from_poses(poses))
    assert est.joint_type == "revolute"
    _assert_normalised(est)
    np.testing.assert_allclose(est.twist_world, side * xi_true, atol=1e-9)
    np.testing.assert_allclose(est.axis_point, closest, atol=1e-9)
    t_last = gtsam.Pose3.Expmap(est.twist_world * np.deg2rad(70.0)).compose(poses[0])
    assert t_last.equals(poses[-1], 1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_prismatic_orientation_last_point_ahead(seed):
    poses, v = _prismatic_poses(np.random.default_rng(900 + seed))
    forward, backward = Trajectory.from_poses(poses), Trajectory.from_poses(poses[::-1])
    for traj, sign in ((forward, 1.0), (backward, -1.0)):
        for est in (two_pose_estimate(traj), sturm_estimate(traj, 1e-3)):
            assert est.joint_type == "prismatic"
            _assert_normalised(est)
            np.testing.assert_allclose(est.twist_world[3:], sign * v, atol=1e-9)


# --------------------------------------------------------------------------------------------
# Two-pose shortcut
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_two_pose_exact_on_revolute(seed):
    rng = np.random.default_rng(1000 + seed)
    poses, xi_true, closest = _revolute_poses(rng, arc_deg=rng.uniform(10.0, 170.0))
    est = two_pose_estimate(Trajectory.from_poses(poses))
    assert est.joint_type == "revolute"
    assert est.type_probabilities is None and est.bic is None
    np.testing.assert_allclose(est.twist_world, xi_true, atol=1e-9)
    np.testing.assert_allclose(est.axis_point, closest, atol=1e-9)


def test_two_pose_drops_pitch():
    """A screw motion (non-zero pitch) gives the zero-pitch revolute twist about the same axis."""
    poses, xi_true, closest = _revolute_poses(np.random.default_rng(11), arc_deg=50.0, pitch=0.05)
    est = two_pose_estimate(Trajectory.from_poses(poses))
    assert est.joint_type == "revolute"
    np.testing.assert_allclose(est.twist_world, xi_true, atol=1e-9)
    np.testing.assert_allclose(est.axis_point, closest, atol=1e-9)


@pytest.mark.parametrize("seed", SEEDS)
def test_two_pose_exact_on_prismatic(seed):
    poses, v = _prismatic_poses(np.random.default_rng(1100 + seed), length=0.3)
    est = two_pose_estimate(Trajectory.from_poses(poses))
    assert est.joint_type == "prismatic"
    assert est.axis_point is None
    np.testing.assert_allclose(est.twist_world, np.concatenate([np.zeros(3), v]), atol=1e-12)


def test_two_pose_classification_rule():
    """Prismatic iff the rotation angle < 0.01 rad per metre of translation."""
    t0 = gtsam.Pose3()
    for angle, expected in ((0.001, "prismatic"), (0.003, "revolute")):
        t1 = gtsam.Pose3(gtsam.Rot3.Rz(angle), np.array([0.2, 0.0, 0.0]))
        est = two_pose_estimate(Trajectory.from_poses([t0, t1]))
        assert est.joint_type == expected


def test_two_pose_position_only_raises():
    traj = Trajectory(positions_world=np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]]))
    with pytest.raises(ValueError, match="orientation"):
        two_pose_estimate(traj)


def test_two_pose_no_motion_raises():
    pose = gtsam.Pose3(gtsam.Rot3.Rx(0.3), np.array([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match="no motion"):
        two_pose_estimate(Trajectory.from_poses([pose, pose, pose]))
    with pytest.raises(ValueError):
        two_pose_estimate(Trajectory.from_poses([pose]))


# --------------------------------------------------------------------------------------------
# Degenerate input
# --------------------------------------------------------------------------------------------


def _all_finite(fit) -> bool:
    return all(np.all(np.isfinite(np.asarray(getattr(fit, k), dtype=float)))
               for k in fit.__dataclass_fields__)


@pytest.mark.parametrize("n", [3, 4, 50])
def test_collinear_points_give_finite_circle_and_prismatic(n):
    pts, d = _line_points(np.random.default_rng(n), n=n)
    circle = fit_circle(pts)
    assert _all_finite(circle)
    assert circle.radius > 1e3
    # the clamped radius (1e6 x spread) leaves a sagitta of (0.2 m)^2 / (8 R), below 1e-7 m
    assert np.abs(circle.residuals).max() < 1e-6
    line = fit_line(pts)
    assert _all_finite(line)
    est = sturm_estimate(Trajectory(pts), sigma_position_m=1e-3)
    assert est.joint_type == "prismatic"
    assert np.all(np.isfinite(est.twist_world))
    assert all(np.isfinite(p) for p in est.type_probabilities.values())
    np.testing.assert_allclose(est.axis_direction, d, atol=1e-9)


def test_axis_aligned_and_repeated_points_are_finite():
    pts = np.array([[0.0, 0, 0], [0.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    assert _all_finite(fit_circle(pts))
    assert sturm_estimate(Trajectory(pts), 1e-3).joint_type == "prismatic"
    # three points in general position define a circle exactly
    tri = np.array([[1.0, 0, 0], [0.0, 1, 0], [-1.0, 0, 0]])
    fit = fit_circle(tri)
    np.testing.assert_allclose(fit.centre, 0.0, atol=1e-9)
    assert fit.radius == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(fit.normal, [0.0, 0.0, 1.0], atol=1e-9)


def test_tiny_noise_on_a_line_is_finite():
    pts, _ = _line_points(np.random.default_rng(5), n=200, noise=1e-12)
    for fit in (fit_circle(pts), fit_line(pts)):
        assert _all_finite(fit)
    est = sturm_estimate(Trajectory(pts), 1e-3)
    assert est.joint_type == "prismatic" and np.all(np.isfinite(est.twist_world))


@pytest.mark.parametrize(
    "pts",
    [
        np.zeros((2, 3)),
        np.ones((5, 3)),
        np.array([[0.0, 0, 0], [1, 0, 0], [np.nan, 0, 0]]),
        np.zeros((4, 2)),
    ],
    ids=["two-points", "coincident", "nan", "bad-shape"],
)
def test_bad_points_raise_value_error(pts):
    with pytest.raises(ValueError):
        fit_circle(pts)
    with pytest.raises(ValueError):
        fit_line(pts)


def test_bad_sigma_raises():
    pts, _ = _line_points(np.random.default_rng(0))
    for sigma in (0.0, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="sigma_position_m"):
            sturm_estimate(Trajectory(pts), sigma)
    with pytest.raises(ValueError, match="sigma_rotation_rad"):
        sturm_estimate(Trajectory(pts), 1e-3, sigma_rotation_rad=-0.1)


# --------------------------------------------------------------------------------------------
# Speed
# --------------------------------------------------------------------------------------------


def test_sturm_estimate_is_fast_for_thousands_of_points():
    """Target < 20 ms on a quiet core; asserted loosely because CI machines are shared."""
    rng = np.random.default_rng(0)
    arc, *_ = _circle_points(rng, n=3000, arc_deg=60.0, noise=1e-3)
    line, _ = _line_points(rng, n=3000, noise=1e-3)
    for pts in (arc, line):
        traj = Trajectory(pts)
        best = np.inf
        for _ in range(3):
            start = time.perf_counter()
            sturm_estimate(traj, 1e-3)
            best = min(best, time.perf_counter() - start)
        assert best < 0.1
