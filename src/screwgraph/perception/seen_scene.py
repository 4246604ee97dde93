"""What the camera saw around the clicked part, as world points: where the arm must not go.

Usage::

    scene = seen_scene(frame, part_mask.mask, T_world_handle)
    scene.obstacles_world   # (n, 3): everything seen but the part, its handle and the floor
    scene.part_world        # (m, 3): the clicked part's face, which moves with the joint

The base placement (:func:`~screwgraph.control.base_placement.choose_base_pose`) keeps the arm clear of
both: of the obstacles at the pose it arrives in and along the opening, and of the part as each joint
hypothesis would move it. Why: the placement knew only the part's face plane and the platform's
footprint. Meta-World's window stands on a table behind a 12 cm wall; a second stance 0.3 m up put the
arm's home posture 5 cm into that wall (campaign seed 11, #47, #103, #159, #215), and a flap whose handle
is near its hinge swings its far edge onto the wrist (docs/campaign.md, seventh round).

The points come from the depth image on a ``stride_px`` grid, binned to ``voxel_m`` cubes (one point per
cube), so that a 640 x 480 view gives a few thousand points. Dropped: pixels without depth, points below
``floor_band_m`` (the floor is the IK's own limit), and, from the obstacles, the part's mask grown by
``part_dilation_px`` and every point within ``handle_radius_m`` of the handle (the gripper goes there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from screwgraph.errors import InputError
from screwgraph.perception.point_cloud import organized_points_cam, transform_points
from screwgraph.robot_interface import RGBDFrame

__all__ = ["SeenScene", "seen_scene", "voxel_points"]


@dataclass(frozen=True)
class SeenScene:
    """The view's points in the world frame (m): ``obstacles_world`` (n, 3), ``part_world`` (m, 3)."""

    obstacles_world: np.ndarray
    part_world: np.ndarray


def voxel_points(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One point (the first) per ``voxel_m`` cube that holds any of ``points`` (n, 3)."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if not len(points):
        return points
    _, first = np.unique(np.floor(points / voxel_m).astype(np.int64), axis=0, return_index=True)
    return points[np.sort(first)]


def seen_scene(frame: RGBDFrame, part_mask: np.ndarray, T_world_handle: np.ndarray, stride_px: int = 4,
               voxel_m: float = 0.02, floor_band_m: float = 0.03, part_dilation_px: int = 3,
               handle_radius_m: float = 0.15) -> SeenScene:
    """The view's obstacles and the clicked part's points (see the module docstring)."""
    mask = np.asarray(part_mask, dtype=bool)
    if mask.shape != frame.depth_m.shape:
        raise InputError(f"the part mask must be {frame.depth_m.shape} like the frame's depth, got {mask.shape}")
    for name, value in (("stride_px", stride_px), ("part_dilation_px", part_dilation_px)):
        if isinstance(value, bool) or not isinstance(value, int) or value < (1 if name == "stride_px" else 0):
            raise InputError(f"seen_scene's {name} must be a{' positive' if name == 'stride_px' else ' non-negative'} "
                             f"integer, got {value!r}")
    for name, value in (("voxel_m", voxel_m), ("handle_radius_m", handle_radius_m)):
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
            raise InputError(f"seen_scene's {name} must be a positive number of metres, got {value!r}")
    cam = organized_points_cam(np.asarray(frame.depth_m, dtype=float), np.asarray(frame.K, dtype=float))
    grid = np.zeros(mask.shape, dtype=bool)
    grid[::stride_px, ::stride_px] = True
    grid &= np.isfinite(cam[..., 2])
    world = transform_points(np.asarray(frame.T_world_cam, dtype=float), cam[grid])
    above = world[:, 2] >= floor_band_m
    on_part = mask[grid]
    # Grown by 4-connected steps (ndimage's default structure); 0 iterations would grow until nothing changes.
    near_part = (ndimage.binary_dilation(mask, iterations=part_dilation_px) if part_dilation_px else mask)[grid]
    handle = np.asarray(T_world_handle, dtype=float)[:3, 3]
    near_handle = np.linalg.norm(world - handle, axis=1) < handle_radius_m
    obstacles = voxel_points(world[above & ~near_part & ~near_handle], voxel_m)
    part = voxel_points(world[above & on_part], voxel_m)
    return SeenScene(obstacles_world=obstacles, part_world=part)
