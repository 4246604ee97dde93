"""The grasp at the clicked point, from the RGB-D geometry around it: approach, closing axis, depth.

Usage::

    part = segment_click(frame, u, v)                  # the clicked part and its face plane
    grasp = handle_grasp(frame, part)                  # a HandleGrasp; grasp.T_world_handle for the controller
    print(grasp.shape, grasp.length_m, grasp.standoff_m)

Only the point is given (the paper's user clicks where to grasp); nothing of the object's model is read.
The grasp frame follows the handle-site convention the controller consumes
(:func:`~screwgraph.control.grasp_motions.grasp_candidates`): z out of the part along its face normal (the
approach is along -z), x along the handle, origin on the handle's centre line, so that fingers closing
along y hold it. Steps:

1. The part's face is the plane of the clicked part (the geometric mask's own plane, or a robust fit to
   the mask's points), its normal turned towards the camera.
2. The handle is what stands off that face near the click: pixels within ``search_radius_m`` of the click
   (measured in the face plane) that lie between ``min_standoff_m`` and ``max_standoff_m`` in front of it,
   whose foot on the plane falls on the part's mask (so a neighbouring front's handle is not taken). Of
   their connected pieces in the image, the one holding the click, else the nearest to it. A piece that
   holds the click is taken even where its feet fall off the mask: the user clicked that handle (a window's
   bar on its sash's stile, while the mask holds only the pane behind the click).
3. Its shape is read off its footprint on the face, by principal axes: a **bar** (vertical, horizontal or
   slanted; longer than ``bar_elongation`` times its width) is grasped across its long axis; a **knob**
   (a round or square pull, no long axis) is grasped with the fingers closing horizontally, x up along the
   face (along the footprint's longer axis when the face is horizontal). The centre line lies half the
   handle's visible width behind its front surface, which is right for round bars and knobs.

Not covered: a recessed pull or a flat panel with nothing standing off it (no handle is found and
:class:`~screwgraph.perception.PerceptionError` says so), and a handle farther than ``max_standoff_m`` from
its face. A click on the background, the floor or a pixel without depth is refused by
:func:`~screwgraph.perception.click_segmentation.segment_click` before this runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from screwgraph.errors import InputError
from screwgraph.estimation.geometric_fits import plane_basis
from screwgraph.perception import PerceptionError
from screwgraph.perception.click_segmentation import PartMask
from screwgraph.perception.point_cloud import (
    Plane,
    fit_plane,
    masked_cloud,
    organized_points_cam,
    pixels_from_points_cam,
)
from screwgraph.robot_interface import RGBDFrame

_EIGHT_CONNECTED = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class HandleGraspConfig:
    """How the handle is found near the click. Lengths in metres."""

    search_radius_m: float = 0.15
    """handle points are looked for within this distance of the click, measured in the face plane"""
    min_standoff_m: float = 0.008
    """a point at least this far in front of the face belongs to the handle (depth noise stays below it)"""
    max_standoff_m: float = 0.12
    """... and at most this far (anything farther is another object in front of the part)"""
    bar_elongation: float = 2.0
    """a handle whose footprint is this many times longer than wide is a bar, else a knob"""
    min_handle_points: int = 12
    """fewer handle points than this is no handle"""
    mask_dilation_px: int = 3
    """a handle point's foot on the face may fall this many pixels outside the part's mask (its edge)"""
    head_fraction: float = 0.6
    """the handle's head (its footprint) is its points at least this fraction of its front's standoff out"""

    def __post_init__(self):
        for name in ("search_radius_m", "min_standoff_m", "max_standoff_m", "bar_elongation"):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) <= 0:
                raise InputError(f"HandleGraspConfig.{name} must be a positive number, got {getattr(self, name)!r}")
        if self.max_standoff_m <= self.min_standoff_m:
            raise InputError(f"HandleGraspConfig.max_standoff_m ({self.max_standoff_m}) must exceed "
                             f"min_standoff_m ({self.min_standoff_m})")
        if self.bar_elongation < 1.0:
            raise InputError(f"HandleGraspConfig.bar_elongation must be at least 1, got {self.bar_elongation}")


@dataclass(frozen=True)
class HandleGrasp:
    """The grasp of the handle at a click, in the handle-site convention (see the module docstring)."""

    T_world_handle: np.ndarray  # (4, 4): z out of the part, x along the handle, origin on its centre line
    shape: str  # "bar" or "knob"
    length_m: float  # the handle's extent along x, as seen
    width_m: float  # its extent across, in the face plane (a round bar's diameter)
    standoff_m: float  # from the face to the handle's front surface
    n_points: int  # handle points used
    face_normal_world: np.ndarray  # (3,) unit, out of the part


def handle_grasp(frame: RGBDFrame, part: PartMask, config: HandleGraspConfig | None = None) -> HandleGrasp:
    """The grasp of the handle at ``part``'s click; raises PerceptionError when there is no handle near it."""
    config = config or HandleGraspConfig()
    plane = _face_plane(frame, part)
    points_cam, pixels = _window_points(frame, part, config)
    click_cam = np.asarray(part.grasp_point_cam, dtype=float)
    click_foot = click_cam - plane.signed_distance(click_cam[None])[0] * plane.normal
    height = plane.signed_distance(points_cam)
    feet = points_cam - height[:, None] * plane.normal
    near = np.linalg.norm(feet - click_foot, axis=1) <= config.search_radius_m
    standing_off = (height >= config.min_standoff_m) & (height <= config.max_standoff_m)
    candidates = near & standing_off
    on_part = candidates & _feet_on_part(frame, part.mask, feet, config.mask_dilation_px)
    where = f"the click (u, v) = {part.click_px}"
    label_of, at_click = _pieces(frame.depth_m.shape, pixels, candidates, part.click_px)
    clicked = candidates & (label_of == at_click) if at_click else np.zeros(len(pixels), dtype=bool)
    if on_part.sum() < config.min_handle_points and clicked.sum() < config.min_handle_points:
        raise PerceptionError(f"no handle stands off the part within {100 * config.search_radius_m:.0f} cm of {where} "
                              f"({int(on_part.sum())} points); a recessed pull or a flat panel has no grasp here")
    if clicked.sum() >= config.min_handle_points or np.any(on_part & clicked):
        piece = clicked  # the user clicked this handle: it is the one, wherever its feet fall on the mask
    else:  # the piece nearest to the click of those standing off the part itself
        distance = np.where(on_part, np.linalg.norm(feet - click_foot, axis=1), np.inf)
        piece = candidates & (label_of == label_of[int(np.argmin(distance))])
    if piece.sum() < config.min_handle_points:
        raise PerceptionError(f"the handle near {where} shows only {int(piece.sum())} points, fewer than "
                              f"{config.min_handle_points}; click nearer the handle or view it from closer")
    return _grasp_from_points(frame, plane, feet[piece], height[piece], config)


def _face_plane(frame: RGBDFrame, part: PartMask) -> Plane:
    """The part's face plane in the camera frame, its normal towards the camera."""
    plane = part.plane
    if plane is None:
        cloud = masked_cloud(frame, part.mask)
        if len(cloud.points_cam) < 3:
            raise PerceptionError(f"the part at the click (u, v) = {part.click_px} has too few points for a face")
        plane = fit_plane(cloud.points_cam, inlier_m=0.005)
    if plane.normal @ np.asarray(part.grasp_point_cam, dtype=float) > 0:  # the camera is at the origin
        plane = Plane(-plane.normal, -plane.offset, plane.weights)
    return plane


def _window_points(frame: RGBDFrame, part: PartMask, config: HandleGraspConfig) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) and pixels (N, 2) with depth in the image window that can hold the search radius."""
    u, v = part.click_px
    depth = float(np.asarray(part.grasp_point_cam)[2])
    half = int(np.ceil(config.search_radius_m * max(frame.K[0, 0], frame.K[1, 1]) / max(depth, 1e-3))) + 2
    h, w = frame.depth_m.shape
    v0, v1, u0, u1 = max(0, v - half), min(h, v + half + 1), max(0, u - half), min(w, u + half + 1)
    window = organized_points_cam(frame.depth_m[v0:v1, u0:u1], frame.K - np.array([[0, 0, u0], [0, 0, v0], [0, 0, 0]]))
    vv, uu = np.nonzero(np.isfinite(window[..., 2]))
    return window[vv, uu], np.column_stack([uu + u0, vv + v0])


def _feet_on_part(frame: RGBDFrame, mask: np.ndarray, feet_cam: np.ndarray, dilation_px: int) -> np.ndarray:
    """Whether each foot on the face projects onto the part's (slightly dilated) mask."""
    grown = ndimage.binary_dilation(mask, _EIGHT_CONNECTED, iterations=dilation_px) if dilation_px else mask
    fu, fv = np.round(pixels_from_points_cam(frame.K, feet_cam)).astype(int).T
    h, w = mask.shape
    inside = (fu >= 0) & (fu < w) & (fv >= 0) & (fv < h) & (feet_cam[:, 2] > 0)
    on_part = np.zeros(len(feet_cam), dtype=bool)
    on_part[inside] = grown[fv[inside], fu[inside]]
    return on_part


def _pieces(shape, pixels, candidates, click_px) -> tuple[np.ndarray, int]:
    """The connected pieces (in the image, 8-connected) of the candidate pixels: each pixel's piece label
    (0: not a candidate), and the label of the piece holding the clicked pixel (0: none does). A piece may
    overhang the part's edge (a long bar does)."""
    image = np.zeros(shape, dtype=bool)
    image[pixels[candidates, 1], pixels[candidates, 0]] = True
    labels, _ = ndimage.label(image, structure=_EIGHT_CONNECTED)
    return labels[pixels[:, 1], pixels[:, 0]], int(labels[click_px[1], click_px[0]])


def _grasp_from_points(frame: RGBDFrame, plane: Plane, feet_cam, height, config) -> HandleGrasp:
    """The grasp frame of the handle points: footprint axes in the face, centre line behind the front."""
    n = plane.normal
    e1, e2 = plane_basis(n)
    front = float(np.percentile(height, 90))
    # The footprint is the handle's head: posts and stems, lower and narrower, would bias its axes and centre.
    head = height >= config.head_fraction * front
    feet_cam = feet_cam[head]
    centre_foot = feet_cam.mean(axis=0)
    flat = np.column_stack([(feet_cam - centre_foot) @ e1, (feet_cam - centre_foot) @ e2])
    _, vecs = np.linalg.eigh(flat.T @ flat)
    major = vecs[:, 1]  # eigh sorts ascending: the last is the long axis
    along = flat @ major
    across = flat @ np.array([-major[1], major[0]])
    length, width = float(np.ptp(along)), float(np.ptp(across))
    R_world_cam = np.asarray(frame.T_world_cam, dtype=float)[:3, :3]
    major_cam = major[0] * e1 + major[1] * e2
    if length >= config.bar_elongation * max(width, 1e-6):
        shape, x_cam = "bar", major_cam
        centre_foot = centre_foot + 0.5 * (along.max() + along.min()) * major_cam  # the bar's middle
    else:
        shape, x_cam = "knob", _up_in_face(R_world_cam, n, major_cam)
    centre_cam = centre_foot + max(front - 0.5 * width, 0.5 * front) * n
    x_cam = x_cam / np.linalg.norm(x_cam)  # both choices lie in the face already
    if (R_world_cam @ x_cam)[2] < 0:  # a repeatable sign: x up the face (the controller tries both ways)
        x_cam = -x_cam
    T_cam_handle = np.eye(4)
    T_cam_handle[:3, :3] = np.column_stack([x_cam, np.cross(n, x_cam), n])
    T_cam_handle[:3, 3] = centre_cam
    T_world_handle = np.asarray(frame.T_world_cam, dtype=float) @ T_cam_handle
    return HandleGrasp(T_world_handle, shape, length, width, front, int(head.sum()), R_world_cam @ n)


def _up_in_face(R_world_cam: np.ndarray, normal_cam: np.ndarray, fallback_cam: np.ndarray) -> np.ndarray:
    """The world's up direction projected into the face (the footprint's long axis on a horizontal face)."""
    up_cam = R_world_cam.T @ np.array([0.0, 0.0, 1.0])
    in_face = up_cam - (up_cam @ normal_cam) * normal_cam
    return in_face if np.linalg.norm(in_face) > 0.3 else fallback_cam
