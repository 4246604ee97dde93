"""Ground truth of a front, read from the simulator: the handle's pose, the opening, its range, the joint.

For the approach, the priors and scoring only, never for a controller's feedback (a real system gets the
grasp point from the user's click and learns the joint). Each function takes a
:class:`~screwgraph.world.front_lookup.ModelFront` and the model's current ``data``; those that need the
joint take a front whose ``joint_id`` is known. The joint's truth comes from MuJoCo's axis and anchor in
the world, signed with the front's ``open_sign`` so that ``+theta`` opens.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import gtsam
import mujoco
import numpy as np

from screwgraph.errors import InputError
from screwgraph.screw import JointType, exp_twist, twist_from_joint
from screwgraph.synthetic import JointTruth
from screwgraph.world.cabinet import FrontSpec
from screwgraph.world.cabinet_mjcf import handle_layout
from screwgraph.world.front_lookup import ModelFront
from screwgraph.world.part_geometry import FLIP_ABOUT_X, geom_corners_world, part_geoms, site_pose


def handle_pose_world(data: mujoco.MjData, front: ModelFront) -> np.ndarray:
    """4x4 pose of the front's handle site now: z out of the part (towards the robot), x along the bar."""
    T = site_pose(data, front.site_id)
    if front.flip_handle:
        T[:3, :3] = T[:3, :3] @ FLIP_ABOUT_X
    return T


def joint_type_of(model: mujoco.MjModel, front: ModelFront) -> JointType | None:
    """The true joint type, None when the front's joint is unknown."""
    if front.joint_id is None:
        return None
    hinge = model.jnt_type[front.joint_id] == mujoco.mjtJoint.mjJNT_HINGE
    return JointType.REVOLUTE if hinge else JointType.PRISMATIC


def opening(model: mujoco.MjModel, data: mujoco.MjData, front: ModelFront) -> float:
    """The front's opening now (rad or m; 0 closed, positive open), from the simulator's joint."""
    return front.open_sign * (float(data.qpos[model.jnt_qposadr[front.joint_id]]) - front.qpos_closed)


def opening_range(model: mujoco.MjModel, front: ModelFront) -> tuple[float, float]:
    """(closed, open limit) of the front's opening: rad or m; the limit is inf for an unlimited joint."""
    if not model.jnt_limited[front.joint_id]:
        return 0.0, math.inf
    lo, hi = (float(v) for v in model.jnt_range[front.joint_id])
    return 0.0, (hi - front.qpos_closed) if front.open_sign > 0 else (front.qpos_closed - lo)


def joint_truth(model: mujoco.MjModel, data: mujoco.MjData, front: ModelFront) -> JointTruth:
    """The front's joint as a :class:`~screwgraph.synthetic.JointTruth` of its handle.

    From MuJoCo's joint axis and anchor in the world (``data.xaxis``, ``data.xanchor``, which stay put
    as the joint itself moves). The twist is normalised and signed so that ``+theta`` opens;
    ``T_world_grasp0`` is the handle site's pose with the front closed (theta = 0), wherever the front
    is now; ``radius_m`` is the handle's distance from a hinge axis (None for sliding fronts).
    """
    joint_type = joint_type_of(model, front)
    axis = front.open_sign * np.asarray(data.xaxis[front.joint_id], dtype=float)
    axis /= np.linalg.norm(axis)
    point = np.array(data.xanchor[front.joint_id], dtype=float)
    xi = twist_from_joint(joint_type, axis, point if joint_type is JointType.REVOLUTE else None)
    T0 = exp_twist(xi, -opening(model, data, front)).compose(gtsam.Pose3(handle_pose_world(data, front)))
    radius = None
    if joint_type is JointType.REVOLUTE:
        r = np.asarray(T0.translation()) - point
        radius = float(np.linalg.norm(r - (r @ axis) * axis))
    return JointTruth(joint_type, xi, T0, radius)


def edge_offsets_m(model: mujoco.MjModel, data: mujoco.MjData, front: ModelFront,
                   spec: FrontSpec | None) -> tuple[float, float]:
    """Distances from the handle centre to the panel's (left, right) edges, seen from the front.

    Cabinet fronts (``spec`` given): from the front's layout. Objects (``spec`` None): from the bounding
    boxes of the part's geoms, measured across the handle's z in the horizontal (at least 2 cm each).
    """
    if spec is None:
        T = handle_pose_world(data, front)
        n, up = T[:3, 2], np.array([0.0, 0.0, 1.0]) - T[2, 2] * T[:3, 2]
        up = up if np.linalg.norm(up) > 1e-6 else T[:3, 0] - (T[:3, 0] @ n) * n
        right = np.cross(up, n) / np.linalg.norm(np.cross(up, n))
        across = (geom_corners_world(model, data, part_geoms(model, front.site_id)) - T[:3, 3]) @ right
        return max(0.02, -float(across.min(initial=0.0))), max(0.02, float(across.max(initial=0.0)))
    (right, _), _ = handle_layout(spec)
    return spec.width_m / 2 + float(right), spec.width_m / 2 - float(right)


class FrontJointTruth(NamedTuple):
    """Ground truth of one front's joint in the world frame; positive motion about/along the axis opens it."""

    joint_type: JointType
    axis_direction_world: np.ndarray  # unit vector
    axis_point_world: np.ndarray | None  # a point on a revolute axis; None for prismatic joints
    range: tuple[float, float]  # (closed, open limit): rad or m


def front_joint_truth(model: mujoco.MjModel, data: mujoco.MjData, front_name: str) -> FrontJointTruth:
    """The joint of front ``front_name`` (joint ``<front_name>_joint``) in the world frame.

    Reads ``data.xaxis``/``data.xanchor``, which are valid after ``mj_forward`` or ``mj_step`` and do not
    change as the front itself moves; if ``data`` was never forwarded they are computed on a scratch copy.
    """
    joint_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{front_name}_joint")
    if joint_id < 0:
        raise InputError(f"unknown front {front_name!r}: the model has no joint {front_name}_joint")
    if np.linalg.norm(data.xaxis[joint_id]) < 0.5:
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
    axis = np.array(data.xaxis[joint_id], dtype=float)
    axis /= np.linalg.norm(axis)
    lo, hi = (float(v) for v in model.jnt_range[joint_id])
    if model.jnt_type[joint_id] == mujoco.mjtJoint.mjJNT_SLIDE:
        return FrontJointTruth(JointType.PRISMATIC, axis, None, (lo, hi))
    return FrontJointTruth(JointType.REVOLUTE, axis, np.array(data.xanchor[joint_id], dtype=float), (lo, hi))
