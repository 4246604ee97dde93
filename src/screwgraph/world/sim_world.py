"""A simulated world ready for a trial: a scene with the iiwa attached, its robot, camera and ground truth.

:class:`SimWorld` builds a :class:`~screwgraph.world.scene.SceneDescription` with the robot of
:mod:`screwgraph.iiwa_model` (names prefixed ``robot/``), puts the arm in its home posture with the gripper
open, and exposes

* ``robot``: a :class:`~screwgraph.world.sim_robot.SimRobot` (the ``RobotInterface`` a controller drives);
* ``camera``: a :class:`~screwgraph.world.camera.SimCamera` of the scene camera, created on first use;
* ``handle_pose_world(front)``: the handle site's pose, for the approach only (a real system gets the grasp
  point from the user's click on the camera image);
* ``front_truth(front)``, ``front_opening(front)``: ground truth, for priors and scoring only;
* ``grasp_check(front)``: the TCP-to-handle distance and whether both finger pads touch the bar, for
  detecting a slipping or lost grasp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import mujoco
import numpy as np

from screwgraph.errors import InputError
from screwgraph.iiwa_model import ARM_JOINT_NAMES, FINGER_JOINT_NAMES, GRIPPER_STROKE_M, HOME_Q_RAD, iiwa_spec
from screwgraph.screw import JointType, exp_twist, twist_from_joint
from screwgraph.synthetic import JointTruth
from screwgraph.world.cabinet import FrontSpec, front_joint_truth
from screwgraph.world.cabinet_mjcf import handle_layout
from screwgraph.world.camera import SimCamera
from screwgraph.world.scene import DEFAULT_SCENE, ROBOT_PREFIX, SceneDescription, build_scene
from screwgraph.world.sim_robot import SimRobot

PAD_GEOMS = ("pad_left", "pad_right")


@dataclass(frozen=True)
class GraspCheck:
    """What the simulator says about the grasp of one handle."""

    tcp_to_handle_m: float  # distance between the TCP site and the handle site
    pads_touching: tuple[bool, bool]  # (left, right) pad in contact with the handle bar

    @property
    def both_pads_touching(self) -> bool:
        return all(self.pads_touching)


class SimWorld:
    """A scene with the iiwa, ready to run: the arm at ``q0_rad`` holding still, the gripper open.

    Args:
        desc: the scene (default :data:`~screwgraph.world.scene.DEFAULT_SCENE`).
        q0_rad: the arm's initial joint angles (default the home posture).
        stiffness_nm_rad: initial joint impedance (default the robot's).
        encoder_noise_rad: Gaussian noise on the measured joint angles.
        rng: generator for the encoder noise (and nothing else).
    """

    def __init__(self, desc: SceneDescription = DEFAULT_SCENE, q0_rad: np.ndarray | None = None, *,
                 stiffness_nm_rad: np.ndarray | None = None, encoder_noise_rad: float = 0.0,
                 rng: np.random.Generator | None = None):
        if not isinstance(desc, SceneDescription):
            raise InputError(f"desc must be a SceneDescription, got {type(desc).__name__}")
        self.desc = desc
        self.model = build_scene(desc, iiwa_spec())
        self.data = mujoco.MjData(self.model)
        self.robot = SimRobot(self.model, self.data, ROBOT_PREFIX, stiffness_nm_rad=stiffness_nm_rad,
                              encoder_noise_rad=encoder_noise_rad, rng=rng)
        q0 = HOME_Q_RAD if q0_rad is None else np.asarray(q0_rad, dtype=float)
        self.data.qpos[self._qpos_addresses(ARM_JOINT_NAMES)] = q0
        self.data.qpos[self._qpos_addresses(FINGER_JOINT_NAMES)] = GRIPPER_STROKE_M / 2
        self.robot.command_joint_positions(q0)
        self.robot.set_gripper(False)
        mujoco.mj_forward(self.model, self.data)
        self._camera: SimCamera | None = None
        self._tcp_site = self.model.site(ROBOT_PREFIX + "grasp").id
        self._pad_geoms = tuple(self.model.geom(ROBOT_PREFIX + name).id for name in PAD_GEOMS)

    def _qpos_addresses(self, robot_joint_names) -> np.ndarray:
        return np.array([self.model.jnt_qposadr[self.model.joint(ROBOT_PREFIX + n).id] for n in robot_joint_names])

    # --- names ------------------------------------------------------------------------------------

    @property
    def front_names(self) -> list[str]:
        return self.desc.front_names()

    def front_spec(self, front: str) -> FrontSpec:
        """The description of ``front``; InputError listing the scene's fronts if there is none."""
        cabinet = self.desc.cabinet_of(front)
        return next(f for f in cabinet.fronts if f.name == front)

    @property
    def T_world_base(self) -> np.ndarray:
        """Pose of the robot base in the world (from the scene description)."""
        yaw = math.radians(self.desc.robot_base_yaw_deg)
        T = np.eye(4)
        T[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
        T[:3, 3] = self.desc.robot_base_position_world_m
        return T

    # --- sensors ----------------------------------------------------------------------------------

    @property
    def camera(self) -> SimCamera:
        """The scene camera, created (with its GL context) on first use."""
        if self._camera is None:
            self._camera = SimCamera.for_scene(self.model, self.data, self.desc.camera)
        return self._camera

    def close(self) -> None:
        """Free the camera's GL context, if one was created."""
        if self._camera is not None:
            self._camera.close()
            self._camera = None

    def __enter__(self) -> "SimWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- ground truth (for the approach, priors and scoring; never for the controller's feedback) ---

    def _site_pose(self, site_id: int) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[site_id].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[site_id]
        return T

    def handle_pose_world(self, front: str) -> np.ndarray:
        """4x4 pose of ``<front>_handle`` now: z out of the panel (towards the robot), x along the bar."""
        self.front_spec(front)
        return self._site_pose(self.model.site(f"{front}_handle").id)

    def front_opening(self, front: str) -> float:
        """The front's joint value now (rad or m; 0 closed), from the simulator."""
        self.front_spec(front)
        joint = self.model.joint(f"{front}_joint")
        return float(self.data.qpos[self.model.jnt_qposadr[joint.id]])

    def front_range(self, front: str) -> tuple[float, float]:
        """(closed, open limit) of the front's joint: rad or m."""
        self.front_spec(front)
        lo, hi = self.model.jnt_range[self.model.joint(f"{front}_joint").id]
        return float(lo), float(hi)

    def front_truth(self, front: str) -> JointTruth:
        """The front's joint as a :class:`~screwgraph.synthetic.JointTruth` of its handle.

        The twist is normalised and signed so that ``+theta`` opens; ``T_world_grasp0`` is the handle
        site's pose with the front closed (theta = 0), wherever the front is now; ``radius_m`` is the
        handle's distance from a hinge axis (None for sliding fronts).
        """
        self.front_spec(front)
        truth = front_joint_truth(self.model, self.data, front)
        xi = twist_from_joint(truth.joint_type, truth.axis_direction_world, truth.axis_point_world)
        T_now = gtsam.Pose3(self.handle_pose_world(front))
        T0 = exp_twist(xi, -self.front_opening(front)).compose(T_now)
        radius = None
        if truth.joint_type is JointType.REVOLUTE:
            r = np.asarray(T0.translation()) - truth.axis_point_world
            radius = float(np.linalg.norm(r - (r @ truth.axis_direction_world) * truth.axis_direction_world))
        return JointTruth(truth.joint_type, xi, T0, radius)

    def front_edge_offsets_m(self, front: str) -> tuple[float, float]:
        """Distances from the handle centre to the panel's (left, right) edges, seen from the front."""
        spec = self.front_spec(front)
        (right, _), _ = handle_layout(spec)
        return spec.width_m / 2 + float(right), spec.width_m / 2 - float(right)

    def tcp_pose_world(self) -> np.ndarray:
        """The simulator's TCP site pose (ground truth, for checks)."""
        return self._site_pose(self._tcp_site)

    def grasp_check(self, front: str) -> GraspCheck:
        """TCP-to-handle distance and which finger pads touch the handle bar, from the simulator's contacts."""
        self.front_spec(front)
        bar = self.model.geom(f"{front}_handle_bar").id
        touching = [False, False]
        for geom1, geom2 in self.data.contact.geom[:self.data.ncon]:
            if bar in (geom1, geom2):
                other = geom2 if geom1 == bar else geom1
                for k, pad in enumerate(self._pad_geoms):
                    touching[k] |= bool(other == pad)
        distance = float(np.linalg.norm(self.tcp_pose_world()[:3, 3] - self.handle_pose_world(front)[:3, 3]))
        return GraspCheck(distance, (touching[0], touching[1]))
