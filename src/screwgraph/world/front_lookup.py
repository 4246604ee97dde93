"""Where a front lives in a compiled scene: its handle site, its joint, the geoms a grasp holds, the sign that opens.

A *front* is any (handle site, joint) pair of the model: a cabinet front ``f`` is (``f_handle``,
``f_joint``); a bring-your-own object's part is an :class:`ObjectFront`, named after the object, whose
joint may be unknown (None). The handle site's z axis is taken to point out of the part towards whoever
opens it; :func:`~screwgraph.world.part_geometry.handle_z_points_into_part` catches a site written the
other way round, and the front is then marked ``flip_handle``: its frame is used turned by 180 deg about x.
An object's joint is signed so that ``+theta`` opens (:func:`~screwgraph.world.part_geometry.opening_sign`).

Looking up an object's part checks what a file can get wrong (unknown names, a handle on a static part, a
ball joint, a joint that does not move the handle) and raises InputError naming the file.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from screwgraph.errors import InputError
from screwgraph.world.cabinet import FrontSpec
from screwgraph.world.handle_point import HANDLE_SITE
from screwgraph.world.part_geometry import (
    FLIP_ABOUT_X,
    handle_z_points_into_part,
    lookup_id,
    opening_sign,
    part_geoms,
    site_pose,
)
from screwgraph.world.scene import SceneDescription


@dataclass(frozen=True)
class ObjectFront:
    """The part of a bring-your-own object (``SceneDescription.objects``) to open, named after the object.

    ``handle_site`` and ``joint`` are named as in the object's file (without the ``<object>/`` prefix);
    ``joint`` None means the truth is unknown: :meth:`~screwgraph.world.sim_world.SimWorld.front_truth`
    and ``front_opening`` raise.
    """

    object_name: str
    handle_site: str
    joint: str | None = None


@dataclass(frozen=True)
class ModelFront:
    """Where a front lives in the compiled model."""

    kind: str  # a cabinet front's kind; for an object's part the joint's 'hinge' or 'slide', or 'unknown'
    site_id: int
    joint_id: int | None
    grasp_geoms: tuple[int, ...]  # what the finger pads must touch to hold the handle
    flip_handle: bool  # the site's z points into the part: use its frame turned about x
    open_sign: float = 1.0  # the sign of qpos that opens
    qpos_closed: float = 0.0
    source: str | None = None  # an object's file; None for a cabinet front


def cabinet_front(model: mujoco.MjModel, spec: FrontSpec) -> ModelFront:
    """A procedural cabinet front: its names follow :mod:`screwgraph.world.cabinet_mjcf`, its site is upright."""
    joint_id = model.joint(f"{spec.name}_joint").id
    return ModelFront(spec.kind, model.site(f"{spec.name}_handle").id, joint_id,
                      (model.geom(f"{spec.name}_handle_bar").id,), flip_handle=False)


def object_front(model: mujoco.MjModel, data: mujoco.MjData, desc: SceneDescription, obj: ObjectFront) -> ModelFront:
    """The part of a scene object named by ``obj``; ``data`` holds the closed pose (fresh kinematics)."""
    placement = next((o for o in desc.objects if o.name == obj.object_name), None)
    if placement is None:
        names = ", ".join(o.name for o in desc.objects) or "(none)"
        raise InputError(f"unknown object {obj.object_name!r}; objects in the scene: {names}")
    prefix, source = placement.name + "/", placement.path
    site_id = lookup_id(model, mujoco.mjtObj.mjOBJ_SITE, "site", obj.handle_site, prefix, model.nsite, source)
    if model.body_weldid[model.site_bodyid[site_id]] == 0:
        raise InputError(f"site {obj.handle_site!r} is on a part that cannot move (no joint between it and "
                         "the world); give the site of a handle on a door, drawer or lid", source=source)
    # A site found from a point (handle_point.HANDLE_SITE) has its z out of the part by construction.
    flip = obj.handle_site != HANDLE_SITE and handle_z_points_into_part(model, data, site_id)
    geoms = _geoms_holding(model, data, site_id)
    if obj.joint is None:
        return ModelFront("unknown", site_id, None, geoms, flip, source=source)
    joint_id = lookup_id(model, mujoco.mjtObj.mjOBJ_JOINT, "joint", obj.joint, prefix, model.njnt, source)
    kind = {mujoco.mjtJoint.mjJNT_HINGE: "hinge", mujoco.mjtJoint.mjJNT_SLIDE: "slide"}.get(
        mujoco.mjtJoint(model.jnt_type[joint_id]))
    if kind is None:
        raise InputError(f"joint {obj.joint!r} is a {mujoco.mjtJoint(model.jnt_type[joint_id]).name[6:].lower()} "
                         "joint; only hinge and slide joints can be scored", source=source)
    if not _moves(model, joint_id, site_id):
        raise InputError(f"joint {obj.joint!r} does not move site {obj.handle_site!r} (the site's body is not "
                         "below the joint's body)", source=source)
    closed = float(model.qpos0[model.jnt_qposadr[joint_id]])
    T_world_handle = site_pose(data, site_id)
    if flip:
        T_world_handle[:3, :3] = T_world_handle[:3, :3] @ FLIP_ABOUT_X
    sign = opening_sign(model, data, joint_id, T_world_handle, closed)
    return ModelFront(kind, site_id, joint_id, geoms, flip, sign, closed, source)


def _moves(model: mujoco.MjModel, joint_id: int, site_id: int) -> bool:
    """Whether the site's body is the joint's body or below it."""
    body, joint_body = int(model.site_bodyid[site_id]), int(model.jnt_bodyid[joint_id])
    while body != 0 and body != joint_body:
        body = int(model.body_parentid[body])
    return body == joint_body


def _geoms_holding(model: mujoco.MjModel, data: mujoco.MjData, site_id: int) -> tuple[int, ...]:
    """The part's geoms whose bounding box holds the site (the bar), or all of the part's geoms."""
    geoms = part_geoms(model, site_id)
    p = data.site_xpos[site_id]
    inside = [int(g) for g in geoms
              if np.all(np.abs(data.geom_xmat[g].reshape(3, 3).T @ (p - data.geom_xpos[g])
                               - model.geom_aabb[g, :3]) <= model.geom_aabb[g, 3:] + 0.002)]
    return tuple(inside) if inside else tuple(int(g) for g in geoms)
