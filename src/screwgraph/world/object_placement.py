"""Automatic placement of a bring-your-own object: its handle in comfortable reach of the arm.

Usage:
    placement = place_object_in_reach("examples/objects/door.xml", "handle", "door")
    print(placement.position_world_m, placement.yaw_deg)
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from screwgraph.world.handle_point import HandleMark
from screwgraph.world.objects import load_object_spec
from screwgraph.world.part_geometry import (
    FLIP_ABOUT_X,
    handle_z_points_into_part,
    lookup_id,
    lowest_point_m,
    site_pose,
)
from screwgraph.world.scene import ObjectPlacement

#: Where :func:`place_object_in_reach` puts a handle: this far in front of the robot base, horizontally,
#: at a height in this range. Measured with examples/objects/door.xml and drawer.xml (no prior): both open
#: with the handle 0.72-0.8 m away at 0.55-0.85 m high; at 0.45 m high the drawer's path leaves the arm's
#: workspace, and at 0.65 m away a handle 0.55 m high has no pre-grasp (the elbow's range).
PLACEMENT_REACH_M = 0.75
PLACEMENT_HEIGHT_RANGE_M = (0.55, 0.85)

def place_object_in_reach(path: str, handle_site: str | None, name: str,
                          T_world_base: np.ndarray | None = None, handle: HandleMark | None = None) -> ObjectPlacement:
    """A placement of the object file ``path`` whose handle the arm reaches comfortably.

    The object is turned about z so that its handle's z axis (out of the part, horizontally) points at
    the robot base, and moved so that the handle is ``PLACEMENT_REACH_M`` straight in front of the base
    (along the base's x) at its own height above the floor, clipped to ``PLACEMENT_HEIGHT_RANGE_M``: a
    low handle lifts the object, a high one lowers it but never puts the object's lowest point below the
    floor. A handle facing up or down keeps the object's own yaw. ``T_world_base`` defaults to the identity.

    With ``handle`` (a handle given as a point, :func:`~screwgraph.world.handle_point.locate_handle`), its
    point and out-of-part direction are used instead of a site's frame (``handle_site`` is then ignored),
    and the placement carries it. Raises InputError for a bad file or site.
    """
    T_world_base = np.eye(4) if T_world_base is None else T_world_base
    model = load_object_spec(path).compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    if handle is not None:
        p_handle, z = np.array(handle.point_obj), np.array(handle.normal_obj)
    else:
        site_id = lookup_id(model, mujoco.mjtObj.mjOBJ_SITE, "site", handle_site, "", model.nsite, path)
        T_obj_handle = site_pose(data, site_id)
        if handle_z_points_into_part(model, data, site_id):
            T_obj_handle[:3, :3] = T_obj_handle[:3, :3] @ FLIP_ABOUT_X
        p_handle, z = T_obj_handle[:3, 3], T_obj_handle[:3, 2]
    # Yaw in the base frame that turns the handle's horizontal z onto the base's -x (facing the robot).
    yaw = math.pi - math.atan2(z[1], z[0]) if math.hypot(z[0], z[1]) > 0.2 else 0.0
    c, s = math.cos(yaw), math.sin(yaw)
    p_rotated = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ p_handle
    lowest = lowest_point_m(model, data)  # planes (the file's own floor, left out of the scene) do not count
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
                           yaw_deg=round(yaw_deg, 3) + 0.0, handle=handle)
