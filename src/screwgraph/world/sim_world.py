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

A *front* is any (handle site, joint) pair of the model: a cabinet front ``f`` is (``f_handle``,
``f_joint``); a bring-your-own object's part is an :class:`ObjectFront`, named after the object, whose
joint may be unknown (None). The truth of any hinge or slide joint comes from MuJoCo (its axis and anchor
in the world), signed so that ``+theta`` opens: see :func:`~screwgraph.world.part_geometry.opening_sign`. The handle site's z axis is
taken to point out of the part towards whoever opens it; :func:`~screwgraph.world.part_geometry.handle_z_points_into_part` catches a
site written the other way round, and the world then uses the site's frame turned by 180 deg about its x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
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
from screwgraph.screw import JointType, exp_twist, twist_from_joint
from screwgraph.synthetic import JointTruth
from screwgraph.world.cabinet import FrontSpec
from screwgraph.world.cabinet_mjcf import handle_layout
from screwgraph.world.camera import SimCamera
from screwgraph.world.part_geometry import (
    FLIP_ABOUT_X,
    geom_corners_world,
    handle_z_points_into_part,
    lookup_id,
    opening_sign,
    part_geoms,
    site_pose,
)
from screwgraph.world.scene import (
    DEFAULT_SCENE,
    ROBOT_PREFIX,
    SceneDescription,
    build_scene,
)
from screwgraph.world.sim_robot import SimRobot

PAD_GEOMS = ("pad_left", "pad_right")


@dataclass(frozen=True)
class GraspCheck:
    """What the simulator says about the grasp of one handle."""

    tcp_to_handle_m: float  # distance between the TCP site and the handle site
    pads_touching: tuple[bool, bool]  # (left, right) pad in contact with the handle

    @property
    def both_pads_touching(self) -> bool:
        return all(self.pads_touching)


@dataclass(frozen=True)
class ObjectFront:
    """The part of a bring-your-own object (``SceneDescription.objects``) to open, named after the object.

    ``handle_site`` and ``joint`` are named as in the object's file (without the ``<object>/`` prefix);
    ``joint`` None means the truth is unknown: :meth:`SimWorld.front_truth` and ``front_opening`` raise.
    """

    object_name: str
    handle_site: str
    joint: str | None = None


@dataclass(frozen=True)
class _Front:
    """Where a front lives in the compiled model."""

    kind: str  # a cabinet front's kind; for an object's part the joint's 'hinge' or 'slide', or 'unknown'
    site_id: int
    joint_id: int | None
    grasp_geoms: tuple[int, ...]  # what the finger pads must touch to hold the handle
    flip_handle: bool  # the site's z points into the part: use its frame turned about x
    open_sign: float = 1.0  # the sign of qpos that opens
    qpos_closed: float = 0.0
    source: str | None = None  # an object's file; None for a cabinet front


def T_world_base_of(desc: SceneDescription) -> np.ndarray:
    """Pose of the robot base in the world (from the scene description)."""
    yaw = math.radians(desc.robot_base_yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = desc.robot_base_position_world_m
    return T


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
        self._fronts = {f.name: self._cabinet_front(f) for c in desc.cabinets for f in c.fronts}
        for obj in object_fronts:
            self._fronts[obj.object_name] = self._object_front(obj)

    def _qpos_addresses(self, robot_joint_names) -> np.ndarray:
        return np.array([self.model.jnt_qposadr[self.model.joint(ROBOT_PREFIX + n).id] for n in robot_joint_names])

    def _cabinet_front(self, spec: FrontSpec) -> _Front:
        joint_id = self.model.joint(f"{spec.name}_joint").id
        return _Front(spec.kind, self.model.site(f"{spec.name}_handle").id, joint_id,
                      (self.model.geom(f"{spec.name}_handle_bar").id,), flip_handle=False)

    def _object_front(self, obj: ObjectFront) -> _Front:
        placement = next((o for o in self.desc.objects if o.name == obj.object_name), None)
        if placement is None:
            names = ", ".join(o.name for o in self.desc.objects) or "(none)"
            raise InputError(f"unknown object {obj.object_name!r}; objects in the scene: {names}")
        model, prefix, source = self.model, placement.name + "/", placement.path
        site_id = lookup_id(model, mujoco.mjtObj.mjOBJ_SITE, "site", obj.handle_site, prefix, model.nsite, source)
        if model.body_weldid[model.site_bodyid[site_id]] == 0:
            raise InputError(f"site {obj.handle_site!r} is on a part that cannot move (no joint between it and "
                             "the world); give the site of a handle on a door, drawer or lid", source=source)
        flip = handle_z_points_into_part(model, self.data, site_id)
        geoms = self._geoms_holding(site_id)
        if obj.joint is None:
            return _Front("unknown", site_id, None, geoms, flip, source=source)
        joint_id = lookup_id(model, mujoco.mjtObj.mjOBJ_JOINT, "joint", obj.joint, prefix, model.njnt, source)
        kind = {mujoco.mjtJoint.mjJNT_HINGE: "hinge", mujoco.mjtJoint.mjJNT_SLIDE: "slide"}.get(
            mujoco.mjtJoint(model.jnt_type[joint_id]))
        if kind is None:
            raise InputError(f"joint {obj.joint!r} is a {mujoco.mjtJoint(model.jnt_type[joint_id]).name[6:].lower()} "
                             "joint; only hinge and slide joints can be scored", source=source)
        if not self._moves(joint_id, site_id):
            raise InputError(f"joint {obj.joint!r} does not move site {obj.handle_site!r} (the site's body is not "
                             "below the joint's body)", source=source)
        closed = float(model.qpos0[model.jnt_qposadr[joint_id]])
        T_handle = site_pose(self.data, site_id)
        if flip:
            T_handle[:3, :3] = T_handle[:3, :3] @ FLIP_ABOUT_X
        sign = opening_sign(model, self.data, joint_id, T_handle, closed)
        return _Front(kind, site_id, joint_id, geoms, flip, sign, closed, source)

    def _moves(self, joint_id: int, site_id: int) -> bool:
        body, joint_body = int(self.model.site_bodyid[site_id]), int(self.model.jnt_bodyid[joint_id])
        while body != 0 and body != joint_body:
            body = int(self.model.body_parentid[body])
        return body == joint_body

    def _geoms_holding(self, site_id: int) -> tuple[int, ...]:
        """The part's geoms whose bounding box holds the site (the bar), or all of the part's geoms."""
        geoms = part_geoms(self.model, site_id)
        p = self.data.site_xpos[site_id]
        inside = [int(g) for g in geoms
                  if np.all(np.abs(self.data.geom_xmat[g].reshape(3, 3).T @ (p - self.data.geom_xpos[g])
                                   - self.model.geom_aabb[g, :3]) <= self.model.geom_aabb[g, 3:] + 0.002)]
        return tuple(inside) if inside else tuple(int(g) for g in geoms)

    # --- names ------------------------------------------------------------------------------------

    @property
    def front_names(self) -> list[str]:
        return list(self._fronts)

    def _front(self, front: str) -> _Front:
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
        f = self._front(front)
        if f.joint_id is None:
            return None
        hinge = self.model.jnt_type[f.joint_id] == mujoco.mjtJoint.mjJNT_HINGE
        return JointType.REVOLUTE if hinge else JointType.PRISMATIC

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
        f = self._front(front)
        T = site_pose(self.data, f.site_id)
        if f.flip_handle:
            T[:3, :3] = T[:3, :3] @ FLIP_ABOUT_X
        return T

    def _known_joint(self, front: str) -> _Front:
        f = self._front(front)
        if f.joint_id is None:
            raise InputError(f"the joint of {front!r} is unknown (give the object's joint to score it)")
        return f

    def front_opening(self, front: str) -> float:
        """The front's opening now (rad or m; 0 closed, positive open), from the simulator's joint."""
        f = self._known_joint(front)
        return f.open_sign * (float(self.data.qpos[self.model.jnt_qposadr[f.joint_id]]) - f.qpos_closed)

    def front_range(self, front: str) -> tuple[float, float]:
        """(closed, open limit) of the front's opening: rad or m; the limit is inf for an unlimited joint."""
        f = self._known_joint(front)
        if not self.model.jnt_limited[f.joint_id]:
            return 0.0, math.inf
        lo, hi = (float(v) for v in self.model.jnt_range[f.joint_id])
        return 0.0, (hi - f.qpos_closed) if f.open_sign > 0 else (f.qpos_closed - lo)

    def front_truth(self, front: str) -> JointTruth:
        """The front's joint as a :class:`~screwgraph.synthetic.JointTruth` of its handle.

        From MuJoCo's joint axis and anchor in the world (``data.xaxis``, ``data.xanchor``, which stay put
        as the joint itself moves). The twist is normalised and signed so that ``+theta`` opens;
        ``T_world_grasp0`` is the handle site's pose with the front closed (theta = 0), wherever the front
        is now; ``radius_m`` is the handle's distance from a hinge axis (None for sliding fronts).
        """
        f = self._known_joint(front)
        joint_type = self.front_joint_type(front)
        axis = f.open_sign * np.asarray(self.data.xaxis[f.joint_id], dtype=float)
        axis /= np.linalg.norm(axis)
        point = np.array(self.data.xanchor[f.joint_id], dtype=float)
        xi = twist_from_joint(joint_type, axis, point if joint_type is JointType.REVOLUTE else None)
        T0 = exp_twist(xi, -self.front_opening(front)).compose(gtsam.Pose3(self.handle_pose_world(front)))
        radius = None
        if joint_type is JointType.REVOLUTE:
            r = np.asarray(T0.translation()) - point
            radius = float(np.linalg.norm(r - (r @ axis) * axis))
        return JointTruth(joint_type, xi, T0, radius)

    def front_edge_offsets_m(self, front: str) -> tuple[float, float]:
        """Distances from the handle centre to the panel's (left, right) edges, seen from the front.

        Cabinet fronts: from the front's layout. Objects: from the bounding boxes of the part's geoms,
        measured across the handle's z in the horizontal (at least 2 cm each).
        """
        f = self._front(front)
        if f.source is not None:
            T = self.handle_pose_world(front)
            n, up = T[:3, 2], np.array([0.0, 0.0, 1.0]) - T[2, 2] * T[:3, 2]
            up = up if np.linalg.norm(up) > 1e-6 else T[:3, 0] - (T[:3, 0] @ n) * n
            right = np.cross(up, n) / np.linalg.norm(np.cross(up, n))
            across = (geom_corners_world(self.model, self.data, part_geoms(self.model, f.site_id)) - T[:3, 3]) @ right
            return max(0.02, -float(across.min(initial=0.0))), max(0.02, float(across.max(initial=0.0)))
        spec = self.front_spec(front)
        (right, _), _ = handle_layout(spec)
        return spec.width_m / 2 + float(right), spec.width_m / 2 - float(right)

    def tcp_pose_world(self) -> np.ndarray:
        """The simulator's TCP site pose (ground truth, for checks)."""
        return site_pose(self.data, self._tcp_site)

    def grasp_check(self, front: str) -> GraspCheck:
        """TCP-to-handle distance and which finger pads touch the handle, from the simulator's contacts.

        The handle is the cabinet front's bar or, for an object, the part's geoms whose bounding box holds
        the handle site (all of the part's geoms if none does).
        """
        held = self._front(front).grasp_geoms
        touching = [False, False]
        for geom1, geom2 in self.data.contact.geom[:self.data.ncon]:
            for handle, other in ((geom1, geom2), (geom2, geom1)):
                if handle in held:
                    for k, pad in enumerate(self._pad_geoms):
                        touching[k] |= bool(other == pad)
        distance = float(np.linalg.norm(self.tcp_pose_world()[:3, 3] - self.handle_pose_world(front)[:3, 3]))
        return GraspCheck(distance, (touching[0], touching[1]))
