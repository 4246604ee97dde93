"""The two-pose shortcut: the screw of the relative motion between the first and the last grasp pose.

``xi_body = Log(T_0^-1 T_last)``, moved to the world frame with the adjoint of ``T_0``. The estimator's
initial guess starts from it, and the hand-guiding experiment compares against it as a baseline.

Conventions. Twists are 6-vectors ``[omega, v]`` (GTSAM's Pose3 tangent order), spatial twists in the
trajectory's world frame. Estimates are normalised: revolute ``|omega| = 1`` and ``v = -omega x p`` for any
point ``p`` on the axis (zero pitch); prismatic ``omega = 0`` and ``|v| = 1``. The sign is chosen so that the
motion from the first to the last measurement is ``Exp(theta * xi) T_0`` with ``theta > 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from screwgraph.errors import InputError
from screwgraph.screw import JointType
from screwgraph.trajectory import Trajectory

#: Two-pose rule: prismatic when the rotation angle (rad) is below this times the translation (m).
TWO_POSE_PRISMATIC_RATIO_PER_M = 0.01


@dataclass(frozen=True, eq=False)
class ClosedFormEstimate:
    """A joint estimate in closed form (the two-pose shortcut, or a baseline such as the Sturm-style fit).

    Attributes:
        joint_type: revolute or prismatic.
        twist_world: (6,) normalised spatial twist ``[omega, v]`` in the world frame.
        axis_direction: (3,) unit direction (``omega`` for revolute, ``v`` for prismatic).
        axis_point: (3,) the point on the axis closest to the first position; None if prismatic.
        type_probabilities: ``{REVOLUTE: p, PRISMATIC: 1 - p}`` where the method gives them
            (Sturm: BIC weights), else None.
        bic: ``{REVOLUTE: BIC, PRISMATIC: BIC}`` for the Sturm baseline, else None.
    """

    joint_type: JointType
    twist_world: np.ndarray
    axis_direction: np.ndarray
    axis_point: np.ndarray | None
    type_probabilities: dict[JointType, float] | None = None
    bic: dict[JointType, float] | None = None


def revolute_estimate_about_line(direction, point, first_position, **extra) -> ClosedFormEstimate:
    """Zero-pitch revolute estimate about the line ``point + s * direction`` (direction unit)."""
    a = direction / np.linalg.norm(direction)
    closest = point + a * (a @ (first_position - point))
    twist = np.concatenate([a, -np.cross(a, closest)])
    return ClosedFormEstimate(JointType.REVOLUTE, twist, a, closest, **extra)


def prismatic_estimate_along(direction, **extra) -> ClosedFormEstimate:
    d = direction / np.linalg.norm(direction)
    return ClosedFormEstimate(JointType.PRISMATIC, np.concatenate([np.zeros(3), d]), d, None, **extra)


def two_pose_estimate(trajectory: Trajectory) -> ClosedFormEstimate:
    """The two-pose shortcut: the screw of ``T_0^-1 T_last``, in the world frame.

    ``xi_body = Log(T_0^-1 T_last) = [w, v]`` and ``xi_world = Ad_{T_0} xi_body`` (so that
    ``T_last = Exp(xi_world) T_0``). Rule: **prismatic** if the rotation angle
    ``|w| < 0.01 * |v| / (1 m)``, else **revolute**.

    * Revolute: ``a = w_world / |w|``, ``v' = v_world / |w| = -a x p + pitch a``; the point
      ``p = a x v'`` is on the screw axis (the pitch part drops out of the cross product), and the
      zero-pitch twist about that line is ``[a, -a x p]`` (``v'`` minus its part along ``a``).
    * Prismatic: the direction of ``x_last - x_0`` (``= R_0 * translation(T_0^-1 T_last)``).

    ``theta = |w|`` (or the translation length) is positive by construction. Requires orientations.
    """
    if not trajectory.has_orientation:
        raise InputError("two_pose_estimate needs orientations; this trajectory has positions only",
                         source=trajectory.source)
    if len(trajectory) < 2:
        raise InputError(f"need at least 2 poses, got {len(trajectory)}", source=trajectory.source)
    t0, t_last = trajectory.pose(0), trajectory.pose(len(trajectory) - 1)
    xi_body = np.asarray(gtsam.Pose3.Logmap(t0.between(t_last)), dtype=float)
    angle, trans = np.linalg.norm(xi_body[:3]), np.linalg.norm(xi_body[3:])
    if angle <= 1e-12 and trans <= 1e-12:
        raise InputError("first and last poses are equal: there is no motion",
                         source=trajectory.source)
    p0 = np.asarray(trajectory.positions_world[0], dtype=float)
    if angle < TWO_POSE_PRISMATIC_RATIO_PER_M * trans:
        return prismatic_estimate_along(trajectory.positions_world[-1] - p0)
    xi_world = t0.AdjointMap() @ xi_body
    a, v = xi_world[:3] / angle, xi_world[3:] / angle
    return revolute_estimate_about_line(a, np.cross(a, v), p0)
