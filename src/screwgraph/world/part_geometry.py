"""Geometry of a model's movable parts: the handle site's frame, the part's geoms, which way a joint opens.

Works on any compiled MjModel with fresh kinematics (a scene, or a bring-your-own object file on its
own); :mod:`screwgraph.world.front_lookup`, :mod:`screwgraph.world.front_truth` and
:mod:`screwgraph.world.object_placement` use it.
"""

from __future__ import annotations

import mujoco
import numpy as np

from screwgraph.errors import InputError

#: The handle's motion counts as "out of the part" (sets the opening sign) when its component along the
#: handle's z is at least this fraction of its speed; otherwise (a door sliding in its own plane) the
#: joint's range decides.
_NORMAL_MOTION_FRACTION = 0.2
FLIP_ABOUT_X = np.diag([1.0, -1.0, -1.0])


def site_pose(data: mujoco.MjData, site_id: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = data.site_xmat[site_id].reshape(3, 3)
    T[:3, 3] = data.site_xpos[site_id]
    return T


def part_geoms(model: mujoco.MjModel, site_id: int) -> np.ndarray:
    """Ids of the geoms rigidly attached to the body of ``site_id`` (the part the handle is on)."""
    weld = model.body_weldid[model.site_bodyid[site_id]]
    return np.flatnonzero(model.body_weldid[model.geom_bodyid] == weld)


def geom_corners_world(model: mujoco.MjModel, data: mujoco.MjData, geoms) -> np.ndarray:
    """(8 n, 3) corners of the geoms' bounding boxes in the world; planes (unbounded) are left out."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    corners = [data.geom_xpos[g] + (model.geom_aabb[g, :3] + signs * model.geom_aabb[g, 3:])
               @ data.geom_xmat[g].reshape(3, 3).T
               for g in geoms if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE]
    return np.concatenate(corners) if corners else np.zeros((0, 3))


def lowest_point_m(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """The lowest z of the model's geoms' bounding boxes (planes, such as a file's own floor, left out); 0 if none."""
    corners = geom_corners_world(model, data, range(model.ngeom))
    return float(corners[:, 2].min()) if len(corners) else 0.0


def handle_z_points_into_part(model: mujoco.MjModel, data: mujoco.MjData, site_id: int) -> bool:
    """Whether the site's z axis points into its part rather than out of it (the convention).

    A handle stands out of its part, so the centre of the part's bounding box (panel, handle, drawer box)
    lies behind the handle along the outward normal. A site more than 5 mm in front of that centre
    along its own ``-z`` has its z the wrong way round; closer than that the test cannot tell.
    """
    corners = geom_corners_world(model, data, part_geoms(model, site_id))
    if len(corners) == 0:
        return False
    centre = 0.5 * (corners.min(axis=0) + corners.max(axis=0))
    T = site_pose(data, site_id)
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


def lookup_id(model, obj_type, word: str, name: str, prefix: str, count: int, source: str | None) -> int:
    """Id of ``prefix + name``; InputError listing the names under ``prefix`` (the file's names) if none."""
    found = mujoco.mj_name2id(model, obj_type, prefix + name)
    if found >= 0:
        return found
    names = [mujoco.mj_id2name(model, obj_type, i) or "" for i in range(count)]
    listing = ", ".join(n[len(prefix):] for n in names if n and n.startswith(prefix)) or "(none)"
    raise InputError(f"unknown {word} {name!r}; {word}s in the file: {listing}", source=source)
