"""Where a new view finds a part's points seen before it moved: in place, seen past, or hidden.

Usage::

    change = view_change(part_world, frame_now)             # (n,) int8
    moved = part_world[change == SEEN_PAST]                  # the part, where it was
    static = part_world[change == IN_PLACE]                  # not the part: it stayed

Why: the click's mask (:mod:`~screwgraph.perception.click_segmentation`) is grown over the plane of the
clicked front and stops at the gap lines between fronts. A gap line that renders as a dotted line of a
pixel, or not at all, lets the mask grow over the coplanar front next to it: campaign seed 16 #9 and #273,
bottom flaps 0.33 and 0.28 m tall whose masks went on over the fronts above (and their handles), to 0.75 and
0.65 m. Once the part has moved, the two come apart. At the pixel each point projects to, the new frame sees

* ``IN_PLACE``: a surface within ``tolerance_m`` of the point (along the pixel's ray): it stayed;
* ``SEEN_PAST``: a surface farther than the point: what was there has gone (into the cabinet behind a flap
  that opened);
* ``HIDDEN``: a surface nearer than the point, or nothing (the arm holding the part, the part itself turned
  towards the camera, or the point out of the image): the view cannot tell.

Confirming the points where the estimated motion took them instead fails on a bottom flap seen from above:
its outer face, which the camera saw closed, faces the floor once open (seed 16 #273: 20 of 825 points).
"""

from __future__ import annotations

import math

import numpy as np

from screwgraph.errors import InputError
from screwgraph.perception.point_cloud import project_points_world
from screwgraph.robot_interface import RGBDFrame

__all__ = ["HIDDEN", "IN_PLACE", "SEEN_PAST", "view_change"]

IN_PLACE, SEEN_PAST, HIDDEN = 0, 1, 2


def view_change(points_world: np.ndarray, frame: RGBDFrame, tolerance_m: float = 0.01) -> np.ndarray:
    """(n,) int8: for each point (n, 3, world), ``IN_PLACE``, ``SEEN_PAST`` or ``HIDDEN`` in ``frame``; see the
    module docstring."""
    points = np.asarray(points_world, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"points_world must be (n, 3), got shape {points.shape}")
    if not (isinstance(tolerance_m, (int, float)) and math.isfinite(tolerance_m) and tolerance_m > 0):
        raise InputError(f"tolerance_m must be a positive number of metres, got {tolerance_m!r}")
    change = np.full(len(points), HIDDEN, dtype=np.int8)
    if not len(points):
        return change
    uv, z = project_points_world(frame, points)
    h, w = frame.depth_m.shape
    with np.errstate(invalid="ignore"):
        u, v = np.round(uv[:, 0]), np.round(uv[:, 1])
        inside = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < w) & (v >= 0) & (v < h) & (z > 0)
    depth = np.asarray(frame.depth_m, dtype=float)[v[inside].astype(int), u[inside].astype(int)]
    # Along the ray: the surface seen at the pixel less the point, as distances from the camera.
    cam = points[inside] - np.asarray(frame.T_world_cam, dtype=float)[:3, 3]
    beyond = (depth - z[inside]) * np.linalg.norm(cam, axis=1) / z[inside]
    seen = depth > 0
    change[np.flatnonzero(inside)[seen & (np.abs(beyond) < tolerance_m)]] = IN_PLACE
    change[np.flatnonzero(inside)[seen & (beyond >= tolerance_m)]] = SEEN_PAST
    return change
