"""The interfaces between the robot (simulated or real) and the estimator and controller.

The estimator and the controller talk to a robot and a camera only through these two protocols; the MuJoCo
world in :mod:`screwgraph.world` is one implementation of them, and a driver for a real arm (for example a
KUKA iiwa over FRI in joint impedance mode, with a RealSense camera) would be another.

Conventions: joint angles in radians, positions in metres, poses as 4x4 homogeneous matrices named
``T_<to>_<from>`` (``T_world_ee`` maps end-effector coordinates to world coordinates), time in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from screwgraph.errors import InputError


@dataclass(frozen=True)
class JointLimits:
    """Position, velocity and torque limits of the arm's joints, in joint order."""

    lower_rad: np.ndarray
    upper_rad: np.ndarray
    velocity_rad_s: np.ndarray
    torque_nm: np.ndarray


@runtime_checkable
class RobotInterface(Protocol):
    """A torque-controlled arm that runs a joint impedance controller with gravity compensation.

    ``command_joint_positions`` sets the impedance set point; the arm is pulled towards it by the springs
    ``stiffness_nm_rad`` and gives way when the environment pushes back, as the real iiwa does.
    """

    joint_names: tuple[str, ...]
    limits: JointLimits

    def joint_positions(self) -> np.ndarray:
        """Measured joint angles (encoders), shape (n,)."""

    def joint_velocities(self) -> np.ndarray:
        """Measured joint velocities, shape (n,)."""

    def command_joint_positions(self, q_desired_rad: np.ndarray) -> None:
        """Set the joint impedance set point."""

    def set_stiffness(self, stiffness_nm_rad: np.ndarray) -> None:
        """Set the per-joint impedance stiffness (damping follows from it)."""

    def set_gripper(self, closed: bool, open_width_m: float | None = None) -> None:
        """Close the parallel gripper, or open it: to its full stroke, or to ``open_width_m`` when given
        (a grasp turned against the part's face opens only so wide that the fingers clear the face)."""

    def gripper_width_m(self) -> float:
        """Measured opening of the gripper fingers."""

    def step(self, dt_s: float) -> None:
        """Let ``dt_s`` seconds pass with the current commands (advance the simulation, or wait a cycle)."""

    def time_s(self) -> float:
        """Robot clock."""


@dataclass(frozen=True)
class RGBDFrame:
    """One camera image: colour, metric depth, optional part segmentation, intrinsics and camera pose.

    ``depth_m`` is the distance along the optical axis (z of the OpenCV camera frame: x right, y down,
    z forward); 0 marks pixels without depth. ``segmentation`` holds an integer id per pixel (-1 for the
    background) when the source can provide one (the simulator can, a real camera cannot).
    """

    rgb: np.ndarray  # (h, w, 3) uint8
    depth_m: np.ndarray  # (h, w) float32
    K: np.ndarray  # (3, 3) intrinsics, pixels
    T_world_cam: np.ndarray  # (4, 4), OpenCV camera convention
    segmentation: np.ndarray | None = None  # (h, w) int32

    def __post_init__(self):
        """InputError unless the images and the intrinsics have consistent shapes."""
        depth = np.asarray(self.depth_m)
        if depth.ndim != 2:
            raise InputError(f"the frame's depth image must be 2-D (h, w), got shape {depth.shape}")
        h, w = depth.shape
        if np.asarray(self.rgb).shape != (h, w, 3):
            raise InputError(f"the frame's colour image must be ({h}, {w}, 3) like its depth, got "
                             f"{np.asarray(self.rgb).shape}")
        if np.asarray(self.K).shape != (3, 3):
            raise InputError(f"the frame's intrinsics K must be 3x3, got shape {np.asarray(self.K).shape}")
        if self.segmentation is not None and np.asarray(self.segmentation).shape != (h, w):
            raise InputError(f"the frame's segmentation must be ({h}, {w}) like its depth, got "
                             f"{np.asarray(self.segmentation).shape}")


@runtime_checkable
class CameraInterface(Protocol):
    """A fixed RGB-D camera."""

    def capture(self) -> RGBDFrame:
        """Take one frame."""
