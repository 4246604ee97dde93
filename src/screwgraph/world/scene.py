"""The scene: what is in the world (cabinets, objects, camera, robot base) and how it becomes a MuJoCo model.

A :class:`SceneDescription` is plain data, readable from and writable to JSON or TOML by
:mod:`screwgraph.world.scene_io` (the format is documented in ``docs/scenes.md``); :func:`build_scene`
composes the floor, lights, cabinets, bring-your-own objects, the RGB-D camera ``scene_camera`` and,
optionally, the robot into one model.

World frame: z up, the robot base at the origin facing +x (unless ``robot_base_*`` says otherwise).
:data:`DEFAULT_SCENE` has one cabinet 0.8 m in front of the robot, facing it, with four look-alike fronts
(a left-hinged door, a right-hinged door, a drawer and a top-hinged flap) whose handles are 0.43-0.78 m
high and 0.74-0.76 m from the base horizontally.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import mujoco
import numpy as np

from screwgraph.errors import InputError
from screwgraph.robots.mobile_base import MOBILE_BASE
from screwgraph.world.cabinet import CabinetSpec, FrontSpec
from screwgraph.world.cabinet_mjcf import add_cabinet
from screwgraph.world.camera import CAMERA_NAME, D435_FOVY_DEG
from screwgraph.world.handle_point import HandleMark, add_handle_site
from screwgraph.world.objects import add_object_file
from screwgraph.world.validation import check_finite, check_number, check_vector

ROBOT_PREFIX = "robot/"
ROBOT_BASE_BODY = "iiwa_base"


@dataclass(frozen=True)
class CameraPlacement:
    """The fixed scene camera: where it is, the point it looks at (image centre), resolution and fovy."""

    position_world_m: tuple[float, float, float] = (-0.3, 0.5, 1.3)
    look_at_world_m: tuple[float, float, float] = (0.8, 0.0, 0.55)
    width_px: int = 640
    height_px: int = 480
    fovy_deg: float = D435_FOVY_DEG

    def __post_init__(self):
        check_vector("camera", "position_m", self.position_world_m)
        check_vector("camera", "look_at_m", self.look_at_world_m)
        if np.linalg.norm(np.subtract(self.look_at_world_m, self.position_world_m)) < 1e-6:
            raise InputError("camera: look_at_m must differ from position_m")
        for field in ("width_px", "height_px"):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, int) or not 16 <= value <= 4096:
                raise InputError(f"camera: {field} must be an integer in [16, 4096], got {value!r}")
        check_number("camera", "fovy_deg", self.fovy_deg, 1.0, 170.0)

    def R_world_cam_mujoco(self) -> np.ndarray:
        """Camera orientation in MuJoCo's convention (x right, y up, looking along -z), image upright."""
        forward = np.subtract(self.look_at_world_m, self.position_world_m)
        forward /= np.linalg.norm(forward)
        up = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
        right = np.cross(forward, up)
        right /= np.linalg.norm(right)
        return np.column_stack([right, np.cross(right, forward), -forward])


@dataclass(frozen=True)
class ObjectPlacement:
    """A bring-your-own MJCF object: the file, its name prefix and its pose (yaw about world z)."""

    path: str
    name: str
    position_world_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float = 0.0
    #: Where a handle given only as a point is (:func:`~screwgraph.world.handle_point.locate_handle`): it is
    #: added to the object as the site ``handle_point.HANDLE_SITE``. Not part of scene files.
    handle: HandleMark | None = None

    def __post_init__(self):
        if not isinstance(self.path, str) or not self.path:
            raise InputError(f"object: file must be a path string, got {self.path!r}")
        if not isinstance(self.name, str) or not self.name or "/" in self.name:
            raise InputError(f"object: name must be a non-empty string without '/', got {self.name!r}")
        check_vector(f"object {self.name!r}", "position_m", self.position_world_m)
        check_finite(f"object {self.name!r}", "yaw_deg", self.yaw_deg)


@dataclass(frozen=True)
class SceneDescription:
    """Everything :func:`build_scene` needs. Names of cabinets, fronts and objects must be unique."""

    cabinets: tuple[CabinetSpec, ...]
    camera: CameraPlacement = CameraPlacement()
    robot_base_position_world_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    robot_base_yaw_deg: float = 0.0
    timestep_s: float = 0.002
    objects: tuple[ObjectPlacement, ...] = ()
    #: The arm stands on the wheeled platform of :mod:`screwgraph.robots.mobile_base` (a static box under
    #: its base, which is then ``MOBILE_BASE.height_m`` up: give that as the base position's z).
    robot_platform: bool = False

    def __post_init__(self):
        check_vector("robot_base", "position_m", self.robot_base_position_world_m)
        if not isinstance(self.robot_platform, bool):
            raise InputError(f"robot_base: platform must be true or false, got {self.robot_platform!r}")
        check_finite("robot_base", "yaw_deg", self.robot_base_yaw_deg)
        check_number("scene", "timestep_s", self.timestep_s, 0.0, 0.01)
        names = [c.name for c in self.cabinets] + self.front_names() + [o.name for o in self.objects]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise InputError(f"scene: names must be unique across cabinets, fronts and objects: {duplicates}")

    def front_names(self) -> list[str]:
        return [f.name for c in self.cabinets for f in c.fronts]

    def cabinet_of(self, front_name: str) -> CabinetSpec:
        for cabinet in self.cabinets:
            if any(f.name == front_name for f in cabinet.fronts):
                return cabinet
        raise InputError(f"unknown front {front_name!r}; fronts in the scene: {', '.join(self.front_names())}")


def T_world_base_of(desc: SceneDescription) -> np.ndarray:
    """Pose of the robot base in the world (from the scene description)."""
    yaw = math.radians(desc.robot_base_yaw_deg)
    T = np.eye(4)
    T[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = desc.robot_base_position_world_m
    return T


def _default_cabinet() -> CabinetSpec:
    door = dict(width_m=0.4, height_m=0.35)
    return CabinetSpec(
        name="cabinet", position_world_m=(0.8, 0.0, 0.0), yaw_deg=180.0, depth_m=0.45, plinth_height_m=0.25,
        rows=((FrontSpec("front_a", "left", **door), FrontSpec("front_b", "right", **door)),
              (FrontSpec("front_c", "drawer", **door), FrontSpec("front_d", "top", **door))))


DEFAULT_SCENE = SceneDescription(cabinets=(_default_cabinet(),))


def _yaw_quat(yaw_deg: float) -> list[float]:
    yaw = math.radians(yaw_deg)
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def _add_environment(spec: mujoco.MjSpec) -> None:
    """Checkered floor, a key light, a fill light and a headlight."""
    spec.add_texture(name="floor_checker", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=[0.3, 0.32, 0.35],
                     rgb2=[0.42, 0.44, 0.47], width=512, height=512)
    floor = spec.add_material(name="floor", texrepeat=[8, 8], reflectance=0.05)
    floor.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_checker"
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5.0, 5.0, 0.05],
                            material="floor")
    spec.worldbody.add_light(name="key_light", pos=[0.0, -1.0, 3.0], dir=[0.3, 0.3, -1.0],
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, diffuse=[0.6, 0.6, 0.6],
                             castshadow=True)
    spec.worldbody.add_light(name="fill_light", pos=[-1.0, 1.0, 2.5], dir=[0.5, -0.3, -1.0],
                             diffuse=[0.3, 0.3, 0.3], castshadow=False)
    spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]


def _add_camera(spec: mujoco.MjSpec, camera: CameraPlacement) -> None:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, camera.R_world_cam_mujoco().flatten())
    spec.worldbody.add_camera(name=CAMERA_NAME, pos=list(camera.position_world_m), quat=quat.tolist(),
                              fovy=float(camera.fovy_deg))
    spec.visual.global_.offwidth = max(camera.width_px, 640)
    spec.visual.global_.offheight = max(camera.height_px, 480)
    # The near clip plane is znear x extent; a small value lets the camera see close objects.
    spec.visual.map.znear = 0.005


#: Solver options a robot model may be tuned for. Attaching keeps only the parent's options (and warns
#: about each that differs), so the scene adopts the robot's; the timestep stays the scene's.
_ROBOT_SOLVER_OPTIONS = ("integrator", "cone", "impratio", "solver", "iterations", "tolerance", "ls_iterations",
                         "ls_tolerance", "noslip_iterations", "noslip_tolerance", "jacobian")


def _attach_robot(spec: mujoco.MjSpec, desc: SceneDescription, robot_spec: mujoco.MjSpec) -> None:
    for option in _ROBOT_SOLVER_OPTIONS:
        setattr(spec.option, option, getattr(robot_spec.option, option))
    # Attach a copy: MuJoCo attaches a spec by reference, and only once, and moves the body out of it.
    child = robot_spec.copy()
    base = child.body(ROBOT_BASE_BODY)
    if base is None:
        raise InputError(f"the robot spec has no body {ROBOT_BASE_BODY!r} to attach")
    frame = spec.worldbody.add_frame(pos=list(desc.robot_base_position_world_m),
                                     quat=_yaw_quat(desc.robot_base_yaw_deg))
    frame.attach_body(base, ROBOT_PREFIX, "")


def _add_platform(spec: mujoco.MjSpec, desc: SceneDescription) -> None:
    """The mobile base's box, from the floor up to the arm's base (static; it touches the robot and objects)."""
    x, y, z = desc.robot_base_position_world_m
    if z <= 0.0:
        raise InputError(f"robot_base: a platform needs the arm's base above the floor (z {z:g} m); "
                         f"the mobile base mounts it {MOBILE_BASE.height_m:g} m up")
    yaw = math.radians(desc.robot_base_yaw_deg)
    centre_x = 0.5 * (MOBILE_BASE.front_m - MOBILE_BASE.back_m)
    body = spec.worldbody.add_body(name="robot_platform", pos=[x + math.cos(yaw) * centre_x,
                                                                y + math.sin(yaw) * centre_x, 0.5 * z],
                                   quat=_yaw_quat(desc.robot_base_yaw_deg))
    body.add_geom(name="robot_platform", type=mujoco.mjtGeom.mjGEOM_BOX,
                  size=[0.5 * (MOBILE_BASE.front_m + MOBILE_BASE.back_m), MOBILE_BASE.half_width_m, 0.5 * z],
                  rgba=list(MOBILE_BASE.rgba))


def build_scene_spec(desc: SceneDescription, robot_spec: mujoco.MjSpec | None = None) -> mujoco.MjSpec:
    """The scene as an editable ``MjSpec`` (compile it, or add more to it first).

    The robot's body ``iiwa_base`` (and everything below it, with its actuators and sensors) is attached at
    the robot base pose with every name prefixed by ``robot/``; the robot spec itself is not changed.
    Physics: ``desc.timestep_s`` and the implicit-fast integrator, which keeps the damped cabinet joints
    stable; with a robot, the robot spec's solver options (integrator, friction cone, impratio, noslip
    iterations, ...) replace the scene's, since attaching would otherwise drop them.
    """
    spec = mujoco.MjSpec()
    spec.modelname = "screwgraph_scene"
    spec.compiler.degree = False
    spec.option.timestep = desc.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    _add_environment(spec)
    for cabinet in desc.cabinets:
        add_cabinet(spec, cabinet)
    for obj in desc.objects:
        edit = None if obj.handle is None else partial(add_handle_site, mark=obj.handle)
        add_object_file(spec, obj.path, obj.position_world_m, obj.yaw_deg, name=obj.name, edit=edit)
    _add_camera(spec, desc.camera)
    if desc.robot_platform:
        _add_platform(spec, desc)
    if robot_spec is not None:
        _attach_robot(spec, desc, robot_spec)
    return spec


def build_scene(desc: SceneDescription, robot_spec: mujoco.MjSpec | None = None) -> mujoco.MjModel:
    """Compile the scene described by ``desc`` (see :func:`build_scene_spec`)."""
    return build_scene_spec(desc, robot_spec).compile()
