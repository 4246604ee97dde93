"""Initial values for the nonlinear solve: candidate twists, the reference pose and the angles.

The articulation cost is not convex (a short arc fits a large door or a drawer almost equally well),
so the batch solver starts from several closed-form candidates and keeps the best local minimum:
the two-pose shortcut ``Log(Z_0^-1 Z_last)`` (poses only), a circle or a line through the
positions, the previous estimate (warm start) and the prior, each cast into the joint model's form.
"""

from __future__ import annotations

import gtsam
import numpy as np

from screwgraph.estimation.geometric_fits import fit_circle, fit_line
from screwgraph.estimation.two_pose_shortcut import two_pose_estimate
from screwgraph.screw import JointType, normalize_twist, transform_twist
from screwgraph.trajectory import Trajectory

#: Below this distance from the axis (m) the angle of a point around a hinge is ill-defined, and the
#: orientation (if measured) gives the angle instead.
MIN_LEVER_M = 0.02


def reference_pose_guess(trajectory: Trajectory) -> gtsam.Pose3:
    """The first measured pose; for position-only data the identity rotation at the first position."""
    if trajectory.has_orientation:
        return trajectory.pose(0)
    return gtsam.Pose3(gtsam.Rot3(), trajectory.positions_world[0])


def cast_to_model(xi_world: np.ndarray, model: JointType, T_world_ref: gtsam.Pose3) -> np.ndarray | None:
    """The world twist as a reference-frame twist in ``model``'s gauge, or None if it cannot be cast."""
    xi_world = np.asarray(xi_world, dtype=float)
    if not np.all(np.isfinite(xi_world)) or not np.any(xi_world):
        return None
    xi_ref = transform_twist(T_world_ref.inverse(), xi_world)
    omega, v = xi_ref[:3], xi_ref[3:]
    if model == JointType.REVOLUTE:
        n = np.linalg.norm(omega)
        if n < 1e-9:
            return None
        s = omega / n
        v_perp = (v - s * (s @ v)) / n  # drop the pitch: the hinge about the same axis line
        return np.r_[s, v_perp]
    if model == JointType.PRISMATIC:
        if np.linalg.norm(v) < 1e-12:
            return None
        return normalize_twist(np.r_[np.zeros(3), v], JointType.PRISMATIC)[0]
    return xi_ref / np.linalg.norm(xi_ref)


def project_thetas(trajectory: Trajectory, indices, T_world_ref: gtsam.Pose3, xi_ref: np.ndarray) -> np.ndarray:
    """Angles that put each measurement closest to the screw motion (unwrapped along the sequence)."""
    xi_world = transform_twist(T_world_ref, xi_ref)
    omega, v = xi_world[:3], xi_world[3:]
    n_omega = np.linalg.norm(omega)
    p_ref = T_world_ref.translation()
    points = trajectory.positions_world[np.asarray(indices, dtype=int)]
    if n_omega < 1e-3 * max(np.linalg.norm(v), 1e-12):
        return (points - p_ref) @ v / (v @ v)
    s = omega / n_omega
    q = np.cross(omega, v) / n_omega**2
    r0 = _perp(p_ref - q, s)
    rk = _perp(points - q, s)
    lever_ok = np.linalg.norm(r0) > MIN_LEVER_M and np.all(np.linalg.norm(rk, axis=1) > MIN_LEVER_M)
    if lever_ok or not trajectory.has_orientation:
        angles = np.arctan2(np.cross(r0, rk) @ s, rk @ r0)
    else:
        R_ref_inv = T_world_ref.rotation().inverse()
        angles = np.array([s @ gtsam.Rot3.Logmap(trajectory.pose(k).rotation().compose(R_ref_inv)) for k in indices])
    return np.unwrap(angles) / n_omega


def _perp(x: np.ndarray, s: np.ndarray) -> np.ndarray:
    return x - np.multiply.outer(x @ s, s)


def orient_thetas(xi_ref: np.ndarray, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flip the twist's sign, if needed, so that theta grows from the first measurement to the last."""
    if thetas.size and thetas[-1] < thetas[0]:
        return -xi_ref, -thetas
    return xi_ref, thetas


def candidate_twists_world(trajectory: Trajectory) -> list[np.ndarray]:
    """Closed-form guesses of the spatial twist from the data alone (any joint type, any scale)."""
    candidates = []
    if trajectory.has_orientation:
        candidates.append(np.asarray(two_pose_estimate(trajectory).twist_world))
        middle = trajectory.subset(np.arange(0, len(trajectory) // 2 + 1))
        if len(middle) >= 2:
            candidates.append(np.asarray(two_pose_estimate(middle).twist_world))
    points = trajectory.positions_world
    if len(points) >= 3:
        circle = fit_circle(points)
        if np.isfinite(circle.radius) and circle.radius < 1e3:
            n = np.asarray(circle.normal)
            candidates.append(np.r_[n, -np.cross(n, circle.centre)])
        line = fit_line(points)
        candidates.append(np.r_[np.zeros(3), line.direction])
        candidates += _large_hinges(points[0], np.asarray(line.direction))
    elif len(points) == 2:
        candidates.append(np.r_[np.zeros(3), points[1] - points[0]])
    return [c for c in candidates if np.all(np.isfinite(c)) and np.any(c)]


#: Radius of the hinge starts offered for (nearly) straight motion.
LARGE_HINGE_RADIUS_M = 5.0


def _large_hinges(p0: np.ndarray, direction: np.ndarray) -> list[np.ndarray]:
    """Two hinges whose grasp point at ``p0`` moves along ``direction``, far away (radius 5 m).

    A straight motion gives the revolute model no start of its own (every closed-form guess has
    ``omega = 0``); these let it converge to the large-radius hinge that best mimics a slide.
    """
    d = direction / np.linalg.norm(direction)
    helper = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    s1 = np.cross(d, helper)
    s1 /= np.linalg.norm(s1)
    starts = []
    for s in (s1, np.cross(d, s1)):
        q = p0 - LARGE_HINGE_RADIUS_M * np.cross(d, s)
        starts.append(np.r_[s, -np.cross(s, q)])
    return starts
