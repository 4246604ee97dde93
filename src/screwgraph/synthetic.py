"""Synthetic articulated objects and hand-guided trajectories of their grasp point, with ground truth.

A door is a vertical hinge with the grasp ``radius_m`` away from it, hinged left or right; a drawer
translates along its front's normal. Placement (position and yaw of the object in the world) and the
gripper's orientation are random. ``T_world_grasp(theta) = Exp(xi_world * theta) * T_world_grasp(0)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from screwgraph.noise_profile import MeasurementNoise
from screwgraph.screw import JointType, exp_twist, point_velocity, twist_from_joint
from screwgraph.trajectory import Trajectory


@dataclass(frozen=True)
class JointTruth:
    """Ground truth of a synthetic joint: type, normalised spatial twist and the grasp pose at theta = 0."""

    joint_type: JointType
    twist_world: np.ndarray
    T_world_grasp0: gtsam.Pose3
    radius_m: float | None = None

    def grasp_pose(self, theta: float) -> gtsam.Pose3:
        return exp_twist(self.twist_world, theta).compose(self.T_world_grasp0)

    def grasp_position(self, theta: float) -> np.ndarray:
        return np.asarray(self.grasp_pose(theta).translation())

    def grasp_velocity(self, theta: float) -> np.ndarray:
        return point_velocity(self.twist_world, self.grasp_position(theta))

    def theta_for_arc_length(self, arc_m: float) -> float:
        """The joint value that moves the grasp point by ``arc_m`` along its path."""
        return arc_m / self.radius_m if self.joint_type is JointType.REVOLUTE else arc_m


def _placement(rng: np.random.Generator) -> tuple[gtsam.Rot3, np.ndarray]:
    yaw = rng.uniform(-np.pi, np.pi)
    origin = np.array([rng.uniform(0.4, 1.0), rng.uniform(-0.5, 0.5), rng.uniform(0.3, 1.2)])
    return gtsam.Rot3.Yaw(yaw), origin


def _gripper_rotation(R_world_obj: gtsam.Rot3, rng: np.random.Generator) -> gtsam.Rot3:
    # The gripper approaches the front (object -x) with a random roll about its approach axis and a
    # few degrees of tilt, as a human guiding the arm would hold it.
    approach = gtsam.Rot3.Ypr(0.0, np.pi / 2, 0.0)
    roll = gtsam.Rot3.Rz(rng.uniform(-np.pi, np.pi))
    tilt = gtsam.Rot3.Expmap(rng.normal(scale=np.deg2rad(5.0), size=3))
    return R_world_obj.compose(approach).compose(roll).compose(tilt)


def sample_door(rng: np.random.Generator, radius_range_m=(0.3, 0.6), hinge: str | None = None) -> JointTruth:
    """A vertical-hinge door; ``hinge`` is ``"left"``, ``"right"`` or None (random)."""
    R_world_obj, origin = _placement(rng)
    radius = float(rng.uniform(*radius_range_m))
    hinge = hinge or ("left" if rng.random() < 0.5 else "right")
    side = 1.0 if hinge == "left" else -1.0
    # The door front faces object -x; the hinge sits at +-radius along object y from the grasp, and
    # the door swings out towards -x.
    hinge_obj = np.array([0.0, side * radius, 0.0])
    axis_obj = np.array([0.0, 0.0, -side])
    hinge_world = R_world_obj.rotate(hinge_obj) + origin
    axis_world = R_world_obj.rotate(axis_obj)
    twist = twist_from_joint(JointType.REVOLUTE, axis_world, hinge_world)
    T0 = gtsam.Pose3(_gripper_rotation(R_world_obj, rng), origin)
    truth = JointTruth(JointType.REVOLUTE, twist, T0, radius)
    return truth


def sample_drawer(rng: np.random.Generator) -> JointTruth:
    """A drawer pulled out along its front's normal."""
    R_world_obj, origin = _placement(rng)
    direction = R_world_obj.rotate(np.array([-1.0, 0.0, 0.0]))
    twist = twist_from_joint(JointType.PRISMATIC, direction)
    return JointTruth(JointType.PRISMATIC, twist, gtsam.Pose3(_gripper_rotation(R_world_obj, rng), origin))


def noisy_pose(T: gtsam.Pose3, noise: MeasurementNoise, rng: np.random.Generator) -> gtsam.Pose3:
    """``T`` perturbed by independent Gaussian noise: rotation (body frame) and position (world frame)."""
    R = T.rotation().compose(gtsam.Rot3.Expmap(rng.normal(scale=noise.rotation_sigmas_rad, size=3)))
    p = np.asarray(T.translation()) + rng.normal(scale=noise.sigma_position_m, size=3)
    return gtsam.Pose3(R, p)


def measure(truth: JointTruth, thetas, noise: MeasurementNoise | None, rng: np.random.Generator,
            position_only: bool = False) -> Trajectory:
    """Noisy measurements of the grasp pose at each of ``thetas``."""
    poses = [truth.grasp_pose(float(t)) for t in thetas]
    if noise is not None:
        poses = [noisy_pose(T, noise, rng) for T in poses]
    traj = Trajectory.from_poses(poses, source=f"synthetic {truth.joint_type.value}")
    if position_only:
        return Trajectory(traj.positions_world, None, None, traj.source)
    return traj
