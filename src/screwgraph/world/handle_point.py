"""The handle at a point of someone else's object file: the part it is on, the joint that moves it, a frame.

Usage::

    mark = locate_handle("microwave.xml", point=(0.13, -0.3, 0.19))   # a point in the file's frame
    mark = locate_handle("door.xml", site="handle")                    # a site's position only
    print(mark.body_name, mark.joint_name, mark.normal_obj)

A user gives only a point: ``--handle-point x,y,z`` or the *position* of a site (``--handle-site``, whose
orientation follows its authors' conventions, so it is not trusted). What the world needs around that
point, it derives here from the file's geometry, with the object on its own at its closed pose:

* **the part**: the geom nearest the point (its bounding box within :data:`MAX_POINT_GAP_M`) and the body
  it is welded to; a point in the air, on the floor or on a static part is an InputError saying so;
* **the joint**: the one hinge or slide joint that moves that body (a free or ball joint, or several
  joints, are errors that name them);
* **a frame**, z out of the part and x along the handle, for the simulator's own uses only: placing the
  object so that the handle faces the robot, the sign of the joint that opens, and scoring the grasp.
  The out-of-part direction is the normal of the part's face that the handle stands on, straight behind
  the point (a face of a geom's bounding box, meshes' included); where the point stands in front of no
  such face, the mean of the directions from which a ray reaches the handle itself
  (:data:`N_RAY_DIRECTIONS` over the sphere); x is the handle geom's longest extent across that
  direction (a knob's x is the world's vertical across it).

The grasp the robot uses is not this frame: it comes from the camera view at the point
(:func:`~screwgraph.perception.handle_grasp.handle_grasp`). :func:`add_handle_site` writes the frame into
the object's spec as the site :data:`HANDLE_SITE`, which the rest of the world then treats like a handle
site of the file's own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from screwgraph.errors import InputError
from screwgraph.world.objects import load_object_spec
from screwgraph.world.part_geometry import lookup_id

#: The name of the site :func:`add_handle_site` adds at the handle (unprefixed).
HANDLE_SITE = "screwgraph_handle"
#: A point farther than this from every geom's bounding box is on no part.
MAX_POINT_GAP_M = 0.02
#: Geoms of the part within this of the point are "the handle" (a bar and its posts, visual and collision).
_HANDLE_GEOM_GAP_M = 0.005
#: Rays cast at the point from this many directions spread evenly over the sphere.
N_RAY_DIRECTIONS = 400
_RAY_START_M = 1.0
#: The face a handle stands on is at most this far behind the handle's point.
_MAX_STANDOFF_M = 0.15
#: An in-face extent of the handle geom this much longer than the other makes it a bar; otherwise a knob.
_BAR_ASPECT = 1.5


@dataclass(frozen=True)
class HandleMark:
    """Where the handle is in an object file (object frame, closed pose) and what moves it.

    ``body_index`` is the body's index in the file (as compiled alone, 0 the world); ``pos_body`` and
    ``quat_body`` (w, x, y, z) place :data:`HANDLE_SITE` in that body's frame. ``joint_name`` is the joint
    found (named as in the file, or :data:`UNNAMED_JOINT` when the file left it unnamed).
    """

    source: str
    body_index: int
    body_name: str
    pos_body: tuple[float, float, float]
    quat_body: tuple[float, float, float, float]
    joint_index: int
    joint_name: str
    point_obj: tuple[float, float, float]
    normal_obj: tuple[float, float, float]
    along_obj: tuple[float, float, float]
    handle_shape: str  # 'bar' or 'knob': the handle geom's extents across the normal


#: The name given to the joint found when the file left it unnamed (unprefixed).
UNNAMED_JOINT = "screwgraph_joint"


def locate_handle(path: str | Path, *, point=None, site: str | None = None) -> HandleMark:
    """The handle at ``point`` (x, y, z in the file's frame) or at the position of ``site``: one of them.

    Raises InputError for a bad file, an unknown site, a point on no part or on a part that cannot move,
    and a part moved by no single hinge or slide joint.
    """
    if (point is None) == (site is None):
        raise InputError("give the handle as a point or as a site, not both or neither")
    source = str(path)
    model = load_object_spec(path).compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    if site is not None:
        site_id = lookup_id(model, mujoco.mjtObj.mjOBJ_SITE, "site", site, "", model.nsite, source)
        p = np.array(data.site_xpos[site_id], dtype=float)
        body = int(model.site_bodyid[site_id])
        what = f"site {site!r}"
        nearest, gap = _nearest_geom(model, data, p, body_weld=int(model.body_weldid[body]))
    else:
        p = _checked_point(point)
        what = f"the point ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})"
        nearest, gap = _nearest_geom(model, data, p)
        if nearest is None or gap > MAX_POINT_GAP_M:
            far = "the file has no geoms" if nearest is None else \
                f"the nearest geom ({_geom_label(model, nearest)}) is {100 * gap:.1f} cm away"
            raise InputError(f"{what} is on no part of the object: {far}; give a point on the handle, in the "
                             "file's frame (metres)", source=source)
        body = int(model.geom_bodyid[nearest])
    weld = int(model.body_weldid[body])
    if weld == 0:
        on = f"on {_geom_label(model, nearest)}, " if nearest is not None else ""
        raise InputError(f"{what} is {on}a part that cannot move (no joint between it and the world); give a "
                         "point on the handle of a door, drawer or lid", source=source)
    joint = _moving_joint(model, weld, what, source)
    handle_geoms = [g for g in np.flatnonzero(model.body_weldid[model.geom_bodyid] == weld)
                    if _box_gap(model, data, int(g), p) <= max(_HANDLE_GEOM_GAP_M, gap + _HANDLE_GEOM_GAP_M)]
    part = [int(g) for g in np.flatnonzero(model.body_weldid[model.geom_bodyid] == weld)]
    normal = _outward_direction(model, data, p, set(int(g) for g in handle_geoms), what, source)
    face = _face_behind(model, data, p, [g for g in part if g not in handle_geoms], normal)
    normal = normal if face is None else face
    along, shape = _along_handle(model, data, nearest, normal)
    R_world = np.column_stack([along, np.cross(normal, along), normal])
    R_body = data.xmat[body].reshape(3, 3).T @ R_world
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, R_body.flatten())
    pos_body = data.xmat[body].reshape(3, 3).T @ (p - data.xpos[body])
    return HandleMark(source=source, body_index=body, body_name=model.body(body).name, pos_body=_tuple(pos_body),
                      quat_body=_tuple(quat), joint_index=joint,
                      joint_name=model.joint(joint).name or UNNAMED_JOINT, point_obj=_tuple(p),
                      normal_obj=_tuple(normal), along_obj=_tuple(along), handle_shape=shape)


def add_handle_site(spec: mujoco.MjSpec, mark: HandleMark) -> None:
    """Add :data:`HANDLE_SITE` (and a name for an unnamed joint) to ``spec``, the object file's spec."""
    # By name where the body has one: compiling may fuse static bodies (a URDF's root link), so the compiled
    # index need not be the spec's.
    body = spec.body(mark.body_name) if mark.body_name else None
    if body is None:
        bodies = list(spec.bodies)
        if not mark.body_name and 0 < mark.body_index < len(bodies) and not bodies[mark.body_index].name:
            body = bodies[mark.body_index]
        else:
            raise InputError(f"the object file changed: it has no body {mark.body_name or mark.body_index!r}",
                             source=mark.source)
    body.add_site(name=HANDLE_SITE, pos=list(mark.pos_body), quat=list(mark.quat_body), size=[0.005, 0, 0],
                  rgba=[1, 0.2, 0.2, 0], group=5)
    if mark.joint_name == UNNAMED_JOINT:
        joints = list(spec.joints)
        joint = joints[mark.joint_index] if mark.joint_index < len(joints) else None
        if joint is None or joint.name or joint.type not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            raise InputError(f"the object file changed: joint {mark.joint_index} is not the unnamed hinge or slide "
                             "joint found at the handle", source=mark.source)
        joint.name = UNNAMED_JOINT


def _checked_point(point) -> np.ndarray:
    try:
        p = np.array([float(v) for v in point], dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"the handle point must be three numbers x,y,z, got {point!r}") from None
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InputError(f"the handle point must be three finite numbers x,y,z, got {point!r}")
    return p


def _tuple(v) -> tuple:
    return tuple(float(x) + 0.0 for x in v)


def _geom_label(model: mujoco.MjModel, geom: int) -> str:
    name = model.geom(geom).name
    body = model.body(int(model.geom_bodyid[geom])).name
    kind = mujoco.mjtGeom(model.geom_type[geom]).name[7:].lower()
    label = f"geom {name!r}" if name else f"a {kind} geom"
    return f"{label} of body {body!r}" if body and body != "world" else f"{label} of the world body"


def _box_gap(model: mujoco.MjModel, data: mujoco.MjData, geom: int, p: np.ndarray) -> float:
    """Distance from ``p`` to the geom's bounding box (0 inside); a plane's distance to its surface."""
    R = data.geom_xmat[geom].reshape(3, 3)
    local = R.T @ (p - data.geom_xpos[geom])
    if model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_PLANE:
        return abs(float(local[2]))
    outside = np.maximum(np.abs(local - model.geom_aabb[geom, :3]) - model.geom_aabb[geom, 3:], 0.0)
    return float(np.linalg.norm(outside))


def _nearest_geom(model, data, p, body_weld: int | None = None) -> tuple[int | None, float]:
    """The geom whose box is nearest ``p`` (the smallest box among those that hold it), and the gap."""
    best, best_key = None, (math.inf, math.inf)
    for g in range(model.ngeom):
        if body_weld is not None and model.body_weldid[model.geom_bodyid[g]] != body_weld:
            continue
        gap = _box_gap(model, data, g, p)
        volume = math.inf if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE else float(np.prod(model.geom_aabb[g, 3:]))
        key = (round(gap, 4), volume)
        if key < best_key:
            best, best_key = g, key
    return best, (math.inf if best is None else best_key[0])


def _moving_joint(model: mujoco.MjModel, weld: int, what: str, source: str) -> int:
    """The single hinge or slide joint of the part's (welded) body."""
    first, count = int(model.body_jntadr[weld]), int(model.body_jntnum[weld])
    joints = list(range(first, first + count))
    kinds = {j: mujoco.mjtJoint(model.jnt_type[j]) for j in joints}
    usable = [j for j in joints if kinds[j] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)]
    names = ", ".join(f"{model.joint(j).name or '(unnamed)'} ({kinds[j].name[6:].lower()})" for j in joints)
    if any(kinds[j] in (mujoco.mjtJoint.mjJNT_FREE, mujoco.mjtJoint.mjJNT_BALL) for j in joints):
        raise InputError(f"{what} is on a part with a free or ball joint ({names}); give a point on a door, "
                         "drawer or lid (one hinge or slide joint)", source=source)
    if len(usable) != 1:
        raise InputError(f"{what} is on a part moved by {len(usable)} joints ({names}); only a part with "
                         "one hinge or slide joint can be opened", source=source)
    return usable[0]


def _sphere_directions(n: int) -> np.ndarray:
    """``n`` unit vectors spread evenly over the sphere (a Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = math.pi * (1.0 + math.sqrt(5.0)) * i
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _outward_direction(model, data, p, handle_geoms: set[int], what: str, source: str) -> np.ndarray:
    """The mean of the directions from which a ray reaches the handle's own geoms first."""
    geom_hit = np.zeros(1, dtype=np.int32)
    seen = []
    for d in _sphere_directions(N_RAY_DIRECTIONS):
        start = p + _RAY_START_M * d
        distance = mujoco.mj_ray(model, data, start, -d, None, 1, -1, geom_hit)
        if distance >= 0 and int(geom_hit[0]) in handle_geoms:
            seen.append(d)
    if not seen:
        raise InputError(f"{what} cannot be seen from anywhere (it is inside the object); give a point on the "
                         "handle's surface", source=source)
    mean = np.mean(seen, axis=0)
    norm = float(np.linalg.norm(mean))
    if norm < 0.2:  # seen from all round: a handle standing free, with no face behind it
        raise InputError(f"{what} is seen from all sides alike, so which way the part faces is unclear; give a "
                         "point on a handle that stands on a door, drawer or lid", source=source)
    return mean / norm


def _face_behind(model, data, p, geoms, seen_from: np.ndarray) -> np.ndarray | None:
    """The outward normal of the box face the handle stands on: of the faces of the part's other geoms that
    ``p`` lies straight in front of (within :data:`_MAX_STANDOFF_M`, facing within 60 deg of the directions
    the handle is seen from), the largest (a door's panel or stile, not a post of the handle); None if there
    is none (the rays' mean is then used).
    """
    best, best_area = None, 0.0
    for g in geoms:
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            continue
        R = data.geom_xmat[g].reshape(3, 3)
        local = R.T @ (p - data.geom_xpos[g]) - model.geom_aabb[g, :3]
        over = np.abs(local) - model.geom_aabb[g, 3:]
        outside = np.flatnonzero(over > 0)
        if len(outside) != 1:  # inside the box, or off an edge or a corner of it
            continue
        k = int(outside[0])
        normal = np.sign(local[k]) * R[:, k]
        area = float(np.prod(np.delete(model.geom_aabb[g, 3:], k)))
        if over[k] < _MAX_STANDOFF_M and normal @ seen_from > 0.5 and area > best_area:
            best, best_area = normal, area
    return best


def _along_handle(model, data, geom: int | None, normal: np.ndarray) -> tuple[np.ndarray, str]:
    """The handle geom's longest extent across ``normal`` (a bar), or the vertical across it (a knob)."""
    def across(v):
        v = np.asarray(v, dtype=float) - (v @ normal) * normal
        n = np.linalg.norm(v)
        return v / n if n > 1e-6 else None

    if geom is not None and model.geom_type[geom] != mujoco.mjtGeom.mjGEOM_PLANE:
        R = data.geom_xmat[geom].reshape(3, 3)
        half = model.geom_aabb[geom, 3:]
        # The geom's axes with their half-extents seen across the normal, longest first.
        seen = sorted(((float(half[k]) * float(np.linalg.norm(R[:, k] - (R[:, k] @ normal) * normal)), k)
                       for k in range(3)), reverse=True)
        if seen[0][0] > _BAR_ASPECT * seen[1][0]:
            along = across(R[:, seen[0][1]])
            if along is not None:
                return along, "bar"
    for up in ([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]):
        along = across(np.array(up))
        if along is not None:
            return along, "knob"
    raise AssertionError("unreachable: two orthogonal directions cannot both be parallel to the normal")
