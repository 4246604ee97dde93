"""A simulated world ready for a trial: a scene with the iiwa attached, its robot, camera and ground truth.

:class:`SimWorld` builds a :class:`~screwgraph.world.scene.SceneDescription` with the robot of
:mod:`screwgraph.iiwa_model` (names prefixed ``robot/``), puts the arm in its home posture with the gripper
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
in the world), signed so that ``+theta`` opens: see :func:`opening_sign`. The handle site's z axis is
taken to point out of the part towards whoever opens it; :func:`handle_z_points_into_part` catches a
site written the other way round, and the world then uses the site's frame turned by 180 deg about its x.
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
from screwgraph.world.cabinet import FrontSpec
from screwgraph.world.cabinet_mjcf import handle_layout
from screwgraph.world.camera import SimCamera
from screwgraph.world.objects import load_object_spec
from screwgraph.world.scene import DEFAULT_SCENE, ROBOT_PREFIX, ObjectPlacement, SceneDescription, build_scene
from screwgraph.world.sim_robot import SimRobot

PAD_GEOMS = ("pad_left", "pad_right")
#: Where :func:`place_object_in_reach` puts a handle: this far in front of the robot base, horizontally,
#: at a height in this range. Measured with examples/objects/door.xml and drawer.xml (no prior): both open
#: with the handle 0.72-0.8 m away at 0.55-0.85 m high; at 0.45 m high the drawer's path leaves the arm's
#: workspace, and at 0.65 m away a handle 0.55 m high has no pre-grasp (the elbow's range).
PLACEMENT_REACH_M = 0.75
PLACEMENT_HEIGHT_RANGE_M = (0.55, 0.85)
#: The handle's motion counts as "out of the part" (sets the opening sign) when its component along the
#: handle's z is at least this fraction of its speed; otherwise (a door sliding in its own plane) the
#: joint's range decides.
_NORMAL_MOTION_FRACTION = 0.2
_FLIP_ABOUT_X = np.diag([1.0, -1.0, -1.0])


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


# --- geometry of a model's parts (any MjModel with fresh kinematics) -----------------------------------


def _site_pose(data: mujoco.MjData, site_id: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = data.site_xmat[site_id].reshape(3, 3)
    T[:3, 3] = data.site_xpos[site_id]
    return T


def part_geoms(model: mujoco.MjModel, site_id: int) -> np.ndarray:
    """Ids of the geoms rigidly attached to the body of ``site_id`` (the part the handle is on)."""
    weld = model.body_weldid[model.site_bodyid[site_id]]
    return np.flatnonzero(model.body_weldid[model.geom_bodyid] == weld)


def _geom_corners_world(model: mujoco.MjModel, data: mujoco.MjData, geoms) -> np.ndarray:
    """(8 n, 3) corners of the geoms' bounding boxes in the world; planes (unbounded) are left out."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    corners = [data.geom_xpos[g] + (model.geom_aabb[g, :3] + signs * model.geom_aabb[g, 3:])
               @ data.geom_xmat[g].reshape(3, 3).T
               for g in geoms if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE]
    return np.concatenate(corners) if corners else np.zeros((0, 3))


def handle_z_points_into_part(model: mujoco.MjModel, data: mujoco.MjData, site_id: int) -> bool:
    """Whether the site's z axis points into its part rather than out of it (the convention).

    A handle stands out of its part, so the centre of the part's bounding box (panel, handle, drawer box)
    lies behind the handle along the outward normal. A site more than 5 mm in front of that centre
    along its own ``-z`` has its z the wrong way round; closer than that the test cannot tell.
    """
    corners = _geom_corners_world(model, data, part_geoms(model, site_id))
    if len(corners) == 0:
        return False
    centre = 0.5 * (corners.min(axis=0) + corners.max(axis=0))
    T = _site_pose(data, site_id)
    return float((T[:3, 3] - centre) @ T[:3, 2]) < -0.005


def opening_sign(model: mujoco.MjModel, data: mujoco.MjData, joint_id: int, T_world_handle: np.ndarray,
                 qpos_closed: float) -> float:
    """+1 or -1: the sign of the joint's motion that opens the part, from the closed value ``qpos_closed``.

    Opening moves the handle out of the part, along the handle's z (towards the robot). Where the
    handle's motion is nearly perpendicular to that z (a door sliding in its own plane), opening is the
    direction in which the joint's range leaves more room (+1 for an unlimited joint). Raises InputError
    when the chosen direction has no room at all (the site's z probably points into the part).
    """
    axis = np.asarray(data.xaxis[joint_id], dtype=float)
    p = T_world_handle[:3, 3]
    if model.jnt_type[joint_id] == mujoco.mjtJoint.mjJNT_HINGE:
        velocity = np.cross(axis, p - data.xanchor[joint_id])
    else:
        velocity = axis
    outward = float(velocity @ T_world_handle[:3, 2])
    lo, hi = (float(v) for v in model.jnt_range[joint_id])
    limited = bool(model.jnt_limited[joint_id])
    if abs(outward) >= _NORMAL_MOTION_FRACTION * np.linalg.norm(velocity):
        sign = 1.0 if outward > 0 else -1.0
    else:
        sign = 1.0 if not limited or hi - qpos_closed >= qpos_closed - lo else -1.0
    room = (hi - qpos_closed) if sign > 0 else (qpos_closed - lo)
    if limited and room <= 1e-9:
        raise InputError(f"joint {model.joint(joint_id).name!r} cannot open: moving its handle out along the "
                         f"site's z axis leaves its range [{lo:g}, {hi:g}] at once (closed at {qpos_closed:g}); "
                         "check that the handle site's z points out of the part")
    return sign


def place_object_in_reach(path: str, handle_site: str, name: str,
                          T_world_base: np.ndarray = np.eye(4)) -> ObjectPlacement:
    """A placement of the object file ``path`` whose handle the arm reaches comfortably.

    The object is turned about z so that its handle's z axis (out of the part, horizontally) points at
    the robot base, and moved so that the handle is ``PLACEMENT_REACH_M`` straight in front of the base
    (along the base's x) at its own height above the floor, clipped to ``PLACEMENT_HEIGHT_RANGE_M``: a
    low handle lifts the object, a high one lowers it but never puts the object's lowest point below the
    floor. A handle facing up or down keeps the object's own yaw. Raises InputError for a bad file or site.
    """
    model = load_object_spec(path).compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    site_id = _lookup(model, mujoco.mjtObj.mjOBJ_SITE, "site", handle_site, "", model.nsite, path)
    T_obj_handle = _site_pose(data, site_id)
    if handle_z_points_into_part(model, data, site_id):
        T_obj_handle[:3, :3] = T_obj_handle[:3, :3] @ _FLIP_ABOUT_X
    z = T_obj_handle[:3, 2]
    # Yaw in the base frame that turns the handle's horizontal z onto the base's -x (facing the robot).
    yaw = math.pi - math.atan2(z[1], z[0]) if math.hypot(z[0], z[1]) > 0.2 else 0.0
    c, s = math.cos(yaw), math.sin(yaw)
    p_rotated = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ T_obj_handle[:3, 3]
    corners = _geom_corners_world(model, data, range(model.ngeom))
    lowest = float(corners[:, 2].min()) if len(corners) else 0.0
    lift = float(np.clip(p_rotated[2], *PLACEMENT_HEIGHT_RANGE_M)) - p_rotated[2]
    lift = max(lift, -lowest) if lift < 0 else lift
    R_world_base = T_world_base[:3, :3]
    position = T_world_base[:3, 3] + R_world_base @ [PLACEMENT_REACH_M - p_rotated[0], -p_rotated[1], 0.0]
    position[2] = lift  # heights are above the floor, wherever the base stands
    yaw_deg = math.degrees(math.atan2(R_world_base[1, 0], R_world_base[0, 0]) + yaw)
    yaw_deg = 180.0 - (180.0 - yaw_deg) % 360.0  # in (-180, 180]
    # Rounded for a readable --object-pose; "+ 0.0" turns -0.0 into 0.0.
    position_world_m = tuple(round(float(v), 4) + 0.0 for v in position)
    return ObjectPlacement(path=str(path), name=name, position_world_m=position_world_m,
                           yaw_deg=round(yaw_deg, 3) + 0.0)


def _lookup(model, obj_type, word: str, name: str, prefix: str, count: int, source: str | None) -> int:
    """Id of ``prefix + name``; InputError listing the names under ``prefix`` (the file's names) if none."""
    found = mujoco.mj_name2id(model, obj_type, prefix + name)
    if found >= 0:
        return found
    names = [mujoco.mj_id2name(model, obj_type, i) or "" for i in range(count)]
    listing = ", ".join(n[len(prefix):] for n in names if n and n.startswith(prefix)) or "(none)"
    raise InputError(f"unknown {word} {name!r}; {word}s in the file: {listing}", source=source)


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
        site_id = _lookup(model, mujoco.mjtObj.mjOBJ_SITE, "site", obj.handle_site, prefix, model.nsite, source)
        if model.body_weldid[model.site_bodyid[site_id]] == 0:
            raise InputError(f"site {obj.handle_site!r} is on a part that cannot move (no joint between it and "
                             "the world); give the site of a handle on a door, drawer or lid", source=source)
        flip = handle_z_points_into_part(model, self.data, site_id)
        geoms = self._geoms_holding(site_id)
        if obj.joint is None:
            return _Front("unknown", site_id, None, geoms, flip, source=source)
        joint_id = _lookup(model, mujoco.mjtObj.mjOBJ_JOINT, "joint", obj.joint, prefix, model.njnt, source)
        kind = {mujoco.mjtJoint.mjJNT_HINGE: "hinge", mujoco.mjtJoint.mjJNT_SLIDE: "slide"}.get(
            mujoco.mjtJoint(model.jnt_type[joint_id]))
        if kind is None:
            raise InputError(f"joint {obj.joint!r} is a {mujoco.mjtJoint(model.jnt_type[joint_id]).name[6:].lower()} "
                             "joint; only hinge and slide joints can be scored", source=source)
        if not self._moves(joint_id, site_id):
            raise InputError(f"joint {obj.joint!r} does not move site {obj.handle_site!r} (the site's body is not "
                             "below the joint's body)", source=source)
        closed = float(model.qpos0[model.jnt_qposadr[joint_id]])
        T_handle = _site_pose(self.data, site_id)
        if flip:
            T_handle[:3, :3] = T_handle[:3, :3] @ _FLIP_ABOUT_X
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
        T = _site_pose(self.data, f.site_id)
        if f.flip_handle:
            T[:3, :3] = T[:3, :3] @ _FLIP_ABOUT_X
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
            across = (_geom_corners_world(self.model, self.data, part_geoms(self.model, f.site_id)) - T[:3, 3]) @ right
            return max(0.02, -float(across.min(initial=0.0))), max(0.02, float(across.max(initial=0.0)))
        spec = self.front_spec(front)
        (right, _), _ = handle_layout(spec)
        return spec.width_m / 2 + float(right), spec.width_m / 2 - float(right)

    def tcp_pose_world(self) -> np.ndarray:
        """The simulator's TCP site pose (ground truth, for checks)."""
        return _site_pose(self.data, self._tcp_site)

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
