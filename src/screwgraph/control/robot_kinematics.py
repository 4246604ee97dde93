"""Forward kinematics of the TCP from measured joint angles: ``T_world_grasp(q)``.

Every measurement the estimator receives comes from here, encoders through forward kinematics, never from
a simulator's object state (the paper's "kinematic sensing"). The kinematics model is compiled from the
robot's description (:func:`screwgraph.robots.iiwa14.iiwa_spec`) with the finger joints, the finger tendon,
their equality and all actuators removed: what is left is the 7-dof arm with the gripper welded to the
flange, and the TCP site ``grasp`` on the gripper body, which the fingers do not move. ``mj_kinematics``
on a private ``MjData`` evaluates it (a few microseconds).

Frames: the model's world is the robot base; ``T_world_base`` (given once, e.g. from the scene or a
calibration) places it in the world, so ``T_world_grasp = T_world_base @ T_base_grasp(q)``.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from screwgraph.errors import InputError
from screwgraph.robots.iiwa14 import (
    ARM_JOINT_NAMES,
    FINGER_JOINT_NAMES,
    GRASP_SITE,
    iiwa_spec,
)

#: The bodies of the gripper (its housing and the two fingers' pads), left out of
#: :meth:`RobotKinematics.points_clearance_m` with ``gripper=False``.
GRIPPER_BODIES = ("gripper", *FINGER_JOINT_NAMES)


def arm_kinematics_model() -> mujoco.MjModel:
    """The robot-only kinematics model: 7 arm joints (qpos = the arm's joint angles), fingers welded."""
    spec = iiwa_spec()
    for element in [*spec.equalities, *spec.actuators, *spec.tendons]:
        spec.delete(element)
    for name in FINGER_JOINT_NAMES:
        spec.delete(spec.joint(name))
    model = spec.compile()
    names = tuple(model.joint(i).name for i in range(model.njnt))
    if names != ARM_JOINT_NAMES or model.nq != len(ARM_JOINT_NAMES):
        raise InputError(f"the robot description's joints are {names}, expected exactly {ARM_JOINT_NAMES}")
    return model


def base_pose_world(position_world_m=(0.0, 0.0, 0.0), yaw_rad: float = 0.0) -> np.ndarray:
    """``T_world_base`` of a base standing upright at ``position_world_m`` turned by ``yaw_rad`` about z."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    T_world_base = np.eye(4)
    T_world_base[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T_world_base[:3, 3] = np.asarray(position_world_m, dtype=float)
    return T_world_base


def _check_pose(T: np.ndarray, what: str) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"{what} must be a finite 4x4 homogeneous matrix, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise InputError(f"{what} must be a rigid transform (orthonormal rotation, last row 0 0 0 1)")
    return T


def box_corners_against(model: mujoco.MjModel, data: mujoco.MjData, direction: np.ndarray,
                        geoms: np.ndarray) -> np.ndarray:
    """Each of ``geoms``' bounding-box corners (MuJoCo's ``geom_aabb``, turned with the geom) that lies
    farthest against the unit ``direction`` (n, 3), all in the model's frame, from ``data``'s kinematics:
    the lowest corners for the up direction."""
    R = data.geom_xmat[geoms].reshape(-1, 3, 3)
    centre = data.geom_xpos[geoms] + np.einsum("nij,nj->ni", R, model.geom_aabb[geoms, :3])
    against = -np.einsum("nji,j->ni", R, direction)  # the opposite direction in each geom's frame
    return centre + np.einsum("nij,nj->ni", R, np.sign(against) * model.geom_aabb[geoms, 3:])


def support_points_against(model: mujoco.MjModel, data: mujoco.MjData, direction: np.ndarray,
                           geoms: np.ndarray) -> np.ndarray:
    """Each of ``geoms``' surface points that lies farthest against the unit ``direction`` (n, 3), all in the
    model's frame, from ``data``'s kinematics: exact for capsules, spheres, cylinders and boxes (the iiwa's
    links are capsules, the gripper boxes), the turned bounding box's corner (:func:`box_corners_against`)
    for any other shape. The lowest points for the up direction.

    Why not the bounding box for all: a capsule's box sticks out past it by up to ``(sqrt(3) - 1) r``
    along a diagonal: for the forearm and wrist (r = 6 cm) the box's corner lay 2-4 cm below the capsule
    with the wrist near the floor, which is the reach a low bottom flap needs (docs/simulation.md).
    """
    geoms = np.asarray(geoms, dtype=int)
    points = np.empty((len(geoms), 3))
    R = data.geom_xmat[geoms].reshape(-1, 3, 3)
    d = np.einsum("nji,j->ni", R, np.asarray(direction, dtype=float))  # the direction in each geom's frame
    size, kind = model.geom_size[geoms], model.geom_type[geoms]
    local = np.full((len(geoms), 3), np.nan)
    capsule, sphere = kind == mujoco.mjtGeom.mjGEOM_CAPSULE, kind == mujoco.mjtGeom.mjGEOM_SPHERE
    cylinder, box = kind == mujoco.mjtGeom.mjGEOM_CYLINDER, kind == mujoco.mjtGeom.mjGEOM_BOX
    # A capsule: the end of its segment against the direction, then its radius; a sphere: its radius.
    local[capsule] = -size[capsule, :1] * d[capsule]
    local[capsule, 2] -= np.sign(d[capsule, 2]) * size[capsule, 1]
    local[sphere] = -size[sphere, :1] * d[sphere]
    # A cylinder: the rim of the end face against the direction.
    radial = d[cylinder, :2]
    norm = np.linalg.norm(radial, axis=1, keepdims=True)
    local[cylinder, :2] = -size[cylinder, :1] * np.divide(radial, norm, out=np.zeros_like(radial), where=norm > 1e-12)
    local[cylinder, 2] = -np.sign(d[cylinder, 2]) * size[cylinder, 1]
    local[box] = -np.sign(d[box]) * size[box]
    exact = capsule | sphere | cylinder | box
    points[exact] = data.geom_xpos[geoms[exact]] + np.einsum("nij,nj->ni", R[exact], local[exact])
    if not exact.all():
        points[~exact] = box_corners_against(model, data, direction, geoms[~exact])
    return points


def distances_to_geoms(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray,
                       points: np.ndarray) -> np.ndarray:
    """The signed distance of every point to every geom's surface (n_geoms, n_points), all in the model's
    frame, from ``data``'s kinematics; negative inside. Exact for capsules, spheres, cylinders and boxes;
    any other shape is bounded by its bounding sphere (``geom_rbound``: never farther than the truth)."""
    geoms = np.asarray(geoms, dtype=int)
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    out = np.empty((len(geoms), len(points)))
    for row, g in enumerate(geoms):
        local = (points - data.geom_xpos[g]) @ data.geom_xmat[g].reshape(3, 3)  # in the geom's frame
        size, kind = model.geom_size[g], model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axis = np.clip(local[:, 2], -size[1], size[1])
            out[row] = np.linalg.norm(local - np.c_[np.zeros((len(local), 2)), axis], axis=1) - size[0]
            continue
        if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            out[row] = np.linalg.norm(local, axis=1) - size[0]
            continue
        if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:  # how far past its radius and its half length
            excess = np.c_[np.linalg.norm(local[:, :2], axis=1) - size[0], np.abs(local[:, 2]) - size[1]]
        elif kind == mujoco.mjtGeom.mjGEOM_BOX:  # how far past each half size
            excess = np.abs(local) - size
        else:
            out[row] = np.linalg.norm(local, axis=1) - model.geom_rbound[g]
            continue
        outside = np.linalg.norm(np.maximum(excess, 0.0), axis=1)
        out[row] = np.where(np.all(excess <= 0.0, axis=1), np.max(excess, axis=1), outside)
    return out


class RobotKinematics:
    """Forward kinematics of the iiwa's TCP (site ``grasp``) in the world frame.

    Args:
        T_world_base: 4x4 pose of the robot base in the world (default: the base is the world origin).
    """

    def __init__(self, T_world_base: np.ndarray | None = None):
        self.model = arm_kinematics_model()
        self._data = mujoco.MjData(self.model)
        self._site = self.model.site(GRASP_SITE).id
        self.T_world_base = np.eye(4) if T_world_base is None else _check_pose(T_world_base, "T_world_base")
        self.T_base_world = np.linalg.inv(self.T_world_base)
        self._moving_geoms = np.arange(1, self.model.ngeom)  # all but the fixed base's
        gripper_bodies = {self.model.body(name).id for name in GRIPPER_BODIES}
        self._link_geoms = np.array([g for g in self._moving_geoms if self.model.geom_bodyid[g] not in gripper_bodies])

    @property
    def n_joints(self) -> int:
        return self.model.nq

    def T_base_grasp(self, q_rad: np.ndarray) -> np.ndarray:
        """TCP pose in the robot base frame for joint angles ``q_rad`` (7,), 4x4."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (self.model.nq,) or not np.all(np.isfinite(q)):
            raise InputError(f"q_rad must be {self.model.nq} finite joint angles, got {q_rad!r}")
        self._data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self._data)
        T_base_grasp = np.eye(4)
        T_base_grasp[:3, :3] = self._data.site_xmat[self._site].reshape(3, 3)
        T_base_grasp[:3, 3] = self._data.site_xpos[self._site]
        return T_base_grasp

    def lowest_point_world_m(self, q_rad: np.ndarray) -> float:
        """The height of the arm's lowest point above the world's z = 0 (its links, gripper and pads; the
        fixed base left out), from each geom's surface: what must stay clear of the floor."""
        return self.plane_clearance_m(q_rad, np.zeros(3), np.array([0.0, 0.0, 1.0]))

    def plane_clearance_m(self, q_rad: np.ndarray, point_world: np.ndarray, normal_world: np.ndarray) -> float:
        """The smallest signed distance of the arm's geoms (their surfaces: :func:`support_points_against`;
        the fixed base left out) from the plane through ``point_world`` with unit ``normal_world``, positive
        on the normal's side."""
        self.T_base_grasp(q_rad)
        normal = np.asarray(normal_world, dtype=float)
        n_base = self.T_world_base[:3, :3].T @ normal
        corners = support_points_against(self.model, self._data, n_base, self._moving_geoms)
        offset = float(normal @ (np.asarray(point_world, dtype=float) - self.T_world_base[:3, 3]))
        return float(np.min(corners @ n_base - offset))

    def points_clearance_m(self, q_rad: np.ndarray, points_world: np.ndarray, gripper: bool = True) -> float:
        """The smallest signed distance of ``points_world`` (n, 3) from the arm's geoms (their surfaces:
        :func:`distances_to_geoms`; the fixed base left out, and with ``gripper=False`` also the gripper's
        housing and pads); +inf without points."""
        points = np.asarray(points_world, dtype=float).reshape(-1, 3)
        if not len(points):
            return math.inf
        self.T_base_grasp(q_rad)
        local = (points - self.T_world_base[:3, 3]) @ self.T_world_base[:3, :3]
        geoms = self._moving_geoms if gripper else self._link_geoms
        return float(np.min(distances_to_geoms(self.model, self._data, geoms, local)))

    def T_world_grasp(self, q_rad: np.ndarray) -> np.ndarray:
        """TCP pose in the world frame for joint angles ``q_rad`` (7,), 4x4."""
        return self.T_world_base @ self.T_base_grasp(q_rad)

    def jacobian_world(self, q_rad: np.ndarray) -> np.ndarray:
        """(6, 7) TCP Jacobian in the world frame, rows ``[omega, v]`` (GTSAM's twist order), at the TCP.

        ``[omega; v] = J qdot``: the TCP's angular velocity and the linear velocity of the TCP point.
        """
        self.T_base_grasp(q_rad)
        mujoco.mj_comPos(self.model, self._data)
        jac_v, jac_w = np.zeros((3, self.model.nv)), np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, self._data, jac_v, jac_w, self._site)
        R = self.T_world_base[:3, :3]
        return np.vstack([R @ jac_w, R @ jac_v])
