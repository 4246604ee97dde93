"""A simulated world ready for a trial: a scene with the iiwa attached, its robot, camera and ground truth.

:class:`SimWorld` builds a :class:`~screwgraph.world.scene.SceneDescription` with the robot of
:mod:`screwgraph.robots.iiwa14` (names prefixed ``robot/``), puts the arm in its home posture with the gripper
open, and exposes

* ``robot``: a :class:`~screwgraph.world.sim_robot.SimRobot` (the ``RobotInterface`` a controller drives);
* ``camera``: a :class:`~screwgraph.world.camera.SimCamera` of the scene camera, created on first use;
* ``handle_pose_world(front)``: the handle site's pose, for the approach only (a real system gets the grasp
  point from the user's click on the camera image);
* ``front_truth(front)``, ``front_opening(front)``: ground truth, for priors and scoring only;
* ``grasp_check(front)``: the TCP-to-handle distance and whether both finger pads touch the handle, for
  detecting a slipping or lost grasp.

Fronts are named as the scene names them: cabinet fronts by their own names, the parts of bring-your-own
objects (:class:`~screwgraph.world.front_lookup.ObjectFront`) after their objects. Where each front lives
in the model is :mod:`screwgraph.world.front_lookup`; its truth is read by :mod:`screwgraph.world.front_truth`
and its grasp checked by :mod:`screwgraph.world.grasp_check`. An unknown front name raises InputError listing
the scene's fronts.
"""

from __future__ import annotations

import mujoco
import numpy as np

from screwgraph.errors import InputError
from screwgraph.robots.iiwa14 import (
    ARM_JOINT_NAMES,
    FINGER_JOINT_NAMES,
    GRIPPER_STROKE_M,
    HOME_Q_RAD,
    iiwa_spec,
)
from screwgraph.screw import JointType
from screwgraph.synthetic import JointTruth
from screwgraph.world import front_truth
from screwgraph.world.cabinet import FrontSpec
from screwgraph.world.camera import SimCamera
from screwgraph.world.front_lookup import ModelFront, ObjectFront, cabinet_front, object_front
from screwgraph.world.grasp_check import GraspCheck, check_grasp, pad_geom_ids
from screwgraph.world.part_geometry import site_pose
from screwgraph.world.scene import (
    DEFAULT_SCENE,
    ROBOT_PREFIX,
    SceneDescription,
    T_world_base_of,
    build_scene,
)
from screwgraph.world.sim_robot import SimRobot

#: qpos and qvel sizes of MuJoCo's joint types (free, ball, slide, hinge).
_QPOS_SIZE = {int(mujoco.mjtJoint.mjJNT_FREE): 7, int(mujoco.mjtJoint.mjJNT_BALL): 4,
              int(mujoco.mjtJoint.mjJNT_SLIDE): 1, int(mujoco.mjtJoint.mjJNT_HINGE): 1}
_DOF_SIZE = {int(mujoco.mjtJoint.mjJNT_FREE): 6, int(mujoco.mjtJoint.mjJNT_BALL): 3,
             int(mujoco.mjtJoint.mjJNT_SLIDE): 1, int(mujoco.mjtJoint.mjJNT_HINGE): 1}


class SimWorld:
    """A scene with the iiwa, ready to run: the arm at ``q0_rad`` holding still, the gripper open.

    Args:
        desc: the scene (default :data:`~screwgraph.world.scene.DEFAULT_SCENE`).
        q0_rad: the arm's initial joint angles (default the home posture).
        stiffness_nm_rad: initial joint impedance (default the robot's).
        encoder_noise_rad: Gaussian noise on the measured joint angles.
        rng: generator for the encoder noise (and nothing else).
        object_fronts: parts of the scene's objects to open, each a front named after its object.
    """

    def __init__(self, desc: SceneDescription = DEFAULT_SCENE, q0_rad: np.ndarray | None = None, *,
                 stiffness_nm_rad: np.ndarray | None = None, encoder_noise_rad: float = 0.0,
                 rng: np.random.Generator | None = None, object_fronts: tuple[ObjectFront, ...] = ()):
        if not isinstance(desc, SceneDescription):
            raise InputError(f"desc must be a SceneDescription, got {type(desc).__name__}")
        self.desc = desc
        self._settings = dict(stiffness_nm_rad=stiffness_nm_rad, encoder_noise_rad=encoder_noise_rad, rng=rng,
                              object_fronts=object_fronts)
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
        self._pad_geoms = pad_geom_ids(self.model)
        self._fronts = {f.name: cabinet_front(self.model, f) for c in desc.cabinets for f in c.fronts}
        for obj in object_fronts:
            self._fronts[obj.object_name] = object_front(self.model, self.data, desc, obj)

    def moved_to(self, desc: SceneDescription, keep_parts: bool = False) -> "SimWorld":
        """A new world of ``desc`` (the same scene with the robot's base elsewhere), its clock carried on.

        The arm starts at home with the gripper open; the parts closed or, with ``keep_parts``, where and
        as they move now (every joint that is not the robot's); this world is closed. It is how a
        mobile base's move is simulated: the drive itself is not.
        """
        moved = SimWorld(desc, **self._settings)
        moved.data.time = self.data.time
        if keep_parts:
            # The same scene but for the platform's pose: its joints come in the same order (an object's joints
            # may be unnamed, so they are matched by index, their names and types checked).
            if moved.model.njnt != self.model.njnt:
                raise InputError(f"the moved scene has {moved.model.njnt} joints, this one {self.model.njnt}: "
                                 "only the robot's base may differ when the parts' state is carried over")
            for j in range(self.model.njnt):
                name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_JOINT, j) or ""
                if name != (mujoco.mj_id2name(moved.model, mujoco.mjtObj.mjOBJ_JOINT, j) or "") \
                        or self.model.jnt_type[j] != moved.model.jnt_type[j]:
                    raise InputError(f"joint #{j} ({name or 'unnamed'}) differs in the moved scene: only the robot's "
                                     "base may differ when the parts' state is carried over")
                if name.startswith(ROBOT_PREFIX):
                    continue
                n_q, n_v = _QPOS_SIZE[int(self.model.jnt_type[j])], _DOF_SIZE[int(self.model.jnt_type[j])]
                a, b = self.model.jnt_qposadr[j], moved.model.jnt_qposadr[j]
                moved.data.qpos[b:b + n_q] = self.data.qpos[a:a + n_q]
                a, b = self.model.jnt_dofadr[j], moved.model.jnt_dofadr[j]
                moved.data.qvel[b:b + n_v] = self.data.qvel[a:a + n_v]
            mujoco.mj_forward(moved.model, moved.data)
        self.close()
        return moved

    def _qpos_addresses(self, robot_joint_names) -> np.ndarray:
        return np.array([self.model.jnt_qposadr[self.model.joint(ROBOT_PREFIX + n).id] for n in robot_joint_names])

    # --- names ------------------------------------------------------------------------------------

    @property
    def front_names(self) -> list[str]:
        return list(self._fronts)

    def _front(self, front: str) -> ModelFront:
        if front not in self._fronts:
            raise InputError(f"unknown front {front!r}; fronts in the scene: {', '.join(self._fronts) or '(none)'}")
        return self._fronts[front]

    def front_spec(self, front: str) -> FrontSpec:
        """The description of cabinet front ``front``; InputError listing the scene's fronts if there is none."""
        cabinet = self.desc.cabinet_of(front)
        return next(f for f in cabinet.fronts if f.name == front)

    def front_kind(self, front: str) -> str:
        """A cabinet front's kind (``left``, ``drawer``, ...); an object's ``hinge``, ``slide`` or ``unknown``."""
        return self._front(front).kind

    def front_joint_type(self, front: str) -> JointType | None:
        """The true joint type, None when the front's joint is unknown."""
        return front_truth.joint_type_of(self.model, self._front(front))

    def handle_flipped(self, front: str) -> bool:
        """Whether the handle site's z pointed into the part, so its frame is used turned about x."""
        return self._front(front).flip_handle

    @property
    def T_world_base(self) -> np.ndarray:
        """Pose of the robot base in the world (from the scene description)."""
        return T_world_base_of(self.desc)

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

    def handle_pose_world(self, front: str) -> np.ndarray:
        """4x4 pose of the front's handle site now: z out of the part (towards the robot), x along the bar."""
        return front_truth.handle_pose_world(self.data, self._front(front))

    def _known_joint(self, front: str) -> ModelFront:
        f = self._front(front)
        if f.joint_id is None:
            raise InputError(f"the joint of {front!r} is unknown (give the object's joint to score it)")
        return f

    def front_opening(self, front: str) -> float:
        """The front's opening now (rad or m; 0 closed, positive open), from the simulator's joint."""
        return front_truth.opening(self.model, self.data, self._known_joint(front))

    def front_range(self, front: str) -> tuple[float, float]:
        """(closed, open limit) of the front's opening: rad or m; the limit is inf for an unlimited joint."""
        return front_truth.opening_range(self.model, self._known_joint(front))

    def front_truth(self, front: str) -> JointTruth:
        """The front's joint as a :class:`~screwgraph.synthetic.JointTruth` of its handle (see
        :func:`~screwgraph.world.front_truth.joint_truth`: signed so that ``+theta`` opens, posed at theta = 0)."""
        return front_truth.joint_truth(self.model, self.data, self._known_joint(front))

    def front_edge_offsets_m(self, front: str) -> tuple[float, float]:
        """Distances from the handle centre to the panel's (left, right) edges, seen from the front.

        Cabinet fronts: from the front's layout. Objects: from the bounding boxes of the part's geoms,
        measured across the handle's z in the horizontal (at least 2 cm each).
        """
        f = self._front(front)
        spec = self.front_spec(front) if f.source is None else None
        return front_truth.edge_offsets_m(self.model, self.data, f, spec)

    def tcp_pose_world(self) -> np.ndarray:
        """The simulator's TCP site pose (ground truth, for checks)."""
        return site_pose(self.data, self._tcp_site)

    def grasp_check(self, front: str) -> GraspCheck:
        """TCP-to-handle distance and which finger pads touch the handle, from the simulator's contacts.

        The handle is the cabinet front's bar or, for an object, the part's geoms whose bounding box holds
        the handle site (all of the part's geoms if none does).
        """
        return check_grasp(self.data, self._pad_geoms, self._front(front).grasp_geoms, self.tcp_pose_world()[:3, 3],
                           self.handle_pose_world(front)[:3, 3])
