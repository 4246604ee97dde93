"""The mask of the part a user clicked in an RGB-D frame (the paper uses Segment Anything for this step).

Usage::

    part = segment_click(frame, u, v)                      # geometric region growing (default)
    part = segment_click(frame, u, v, backend="oracle")    # the simulator's segmentation, for ablations
    part = segment_click(frame, u, v, backend="sam", sam_checkpoint="sam_vit_b_01ec64.pth")

Backends (:data:`BACKENDS`):

* ``geometric``: the clicked part is taken to be planar, as a door, flap or drawer front is. A plane is
  found robustly in a small metric window around the click (the click is usually on the handle, so the
  panel behind it dominates the window); the pixels on that plane, with normals along it, that are not
  on a dark colour groove (the shadow line of the 3 mm gap between flush fronts) form the candidates, and
  the 4-connected candidate region at the foot of the click is the panel. Connectivity is what separates
  coplanar neighbours: the gap between two fronts shows up as a line of pixels that are deeper than the
  plane (through the gap the camera sees the neighbour's edge or the carcass) and darker than their
  surroundings. Missed pixels of such a line leave narrow channels, which an erosion cuts. Holes are
  filled, and parts that stand off the panel towards the camera by up to ``protrusion_max_m`` and whose
  foot on the plane lies on the panel (the handle) are added. Noisy depth is measured (second
  differences in the window) and widens the plane tolerance and the normals' baseline; isolated
  off-plane specks are ignored; the gap lines in colour then still separate the fronts. All of this
  runs on a crop around the click that grows until the mask keeps clear of its sides, which gives the
  whole image's mask at a fraction of the cost (27-38 ms per mask on the default scene on one core of
  this machine, against 150-250 ms for the whole image; see ``_geometric_mask``).
* ``oracle``: the pixels with the clicked pixel's id in ``frame.segmentation`` (a simulator's body ids).
* ``sam``: Segment Anything with a local checkpoint; needs the ``segment_anything`` package, never
  downloads anything.

Every failure raises :class:`~screwgraph.perception.PerceptionError` (or ``InputError`` for a backend that
is not available) with a one-line message, so that the caller can run without a vision prior.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError

from screwgraph.errors import InputError
from screwgraph.perception import PerceptionError
from screwgraph.perception.point_cloud import (Plane, depth_noise_m, fit_plane, normals_cam, organized_points_cam,
                                              pixel_of, pixels_from_points_cam, rays_cam_from_pixels)
from screwgraph.robot_interface import RGBDFrame

BACKENDS = ("geometric", "oracle", "sam")
#: The region of interest is bounded by scanning this many image rows and as many columns ...
_ROI_LINES = 9
#: ... this far apart (metres on the panel, at the click's depth), centred on the click's foot.
_ROI_LINE_SPACING_M = 0.04
#: Plane refits use at most this many of a region's points.
_REFIT_POINTS = 4096
_FOUR_CONNECTED = ndimage.generate_binary_structure(2, 1)
_EIGHT_CONNECTED = ndimage.generate_binary_structure(2, 2)


@dataclass(frozen=True)
class GeometricSegmentationConfig:
    """Tuning of the ``geometric`` backend; the defaults suit a D435-like camera 1-2 m from a cabinet."""

    seed_radius_m: float = 0.08  #: radius of the window around the click in which the seed plane is found
    seed_min_support: float = 0.3  #: a seed plane needs this fraction of the best plane's support
    plane_tolerance_m: float = 0.0005  #: smallest distance from the plane that still counts as on it
    noise_factor: float = 3.0  #: the tolerance is at least this many robust residual stds of the seed fit
    normal_tolerance_deg: float = 25.0  #: largest angle between a pixel's normal and the plane's
    groove_contrast: float = 0.03  #: a pixel this much darker than its 5x5 grey closing is a gap line
    use_colour_grooves: bool = True  #: also stop at dark gap lines (needed when the depth is noisy)
    speck_px: int = 12  #: smaller patches of off-plane pixels are depth noise, not edges, and are ignored
    leak_cut_px: int = 1  #: channels up to twice this wide (a gap line's missed pixels) are cut
    protrusion_max_m: float = 0.12  #: handles stand off the panel towards the camera by at most this
    horizontal_tolerance_deg: float = 20.0  #: a plane this close to horizontal and low is the floor, refused
    floor_height_m: float = 0.15  #: ... low: the click is less than this above the world's z = 0
    min_pixels: int = 50  #: fewer masked pixels with depth than this is an empty mask


@dataclass(frozen=True)
class PartMask:
    """The mask of a clicked part, with the click and its 3D point (the grasp point) in the camera frame."""

    mask: np.ndarray  # (h, w) bool
    click_px: tuple[int, int]  # (u, v)
    grasp_point_cam: np.ndarray  # (3,) back-projection of the clicked pixel
    backend: str
    plane: Plane | None = None  # the panel plane (camera frame, normal towards the camera), geometric only


def segment_click(frame: RGBDFrame, u: float, v: float, backend: str = "geometric",
                  config: GeometricSegmentationConfig | None = None, sam_checkpoint: str | None = None,
                  sam_model_type: str | None = None) -> PartMask:
    """The mask of the part under the clicked pixel ``(u, v)`` (column, row); see the module docstring."""
    if backend not in BACKENDS:
        raise InputError(f"unknown segmentation backend {backend!r}; use one of {', '.join(BACKENDS)}")
    config = config or GeometricSegmentationConfig()
    ui, vi = _check_click(frame, u, v)
    where = f"the click (u, v) = ({ui}, {vi})"
    grasp_cam = rays_cam_from_pixels(frame.K, np.array([[ui, vi]]))[0] * float(frame.depth_m[vi, ui])
    plane = None
    if backend == "geometric":
        mask, plane = _geometric_mask(frame, ui, vi, config, where)
    elif backend == "oracle":
        mask = _oracle_mask(frame, ui, vi, where)
    else:
        mask = _sam_mask(frame, ui, vi, sam_checkpoint, sam_model_type)
    n_pixels = int((mask & (frame.depth_m > 0)).sum())
    if n_pixels < config.min_pixels:
        raise PerceptionError(f"the mask of {where} is empty: {n_pixels} pixels with depth, fewer than "
                              f"{config.min_pixels}; click on the middle of a door or drawer front")
    return PartMask(mask, (ui, vi), grasp_cam, backend, plane)


def _check_click(frame: RGBDFrame, u: float, v: float) -> tuple[int, int]:
    pixel = pixel_of(frame, u, v)
    h, w = frame.depth_m.shape
    if pixel is None:
        raise PerceptionError(f"the click (u, v) = ({u}, {v}) is outside the {w}x{h} image")
    if not frame.depth_m[pixel[1], pixel[0]] > 0:
        raise PerceptionError(f"no valid depth at the click (u, v) = {pixel}: the camera measured nothing "
                              "there; click on the part itself")
    return pixel


def _oracle_mask(frame: RGBDFrame, ui: int, vi: int, where: str) -> np.ndarray:
    if frame.segmentation is None:
        raise PerceptionError("the frame has no segmentation image (only a simulator provides one); "
                              "use backend='geometric'")
    part_id = int(frame.segmentation[vi, ui])
    if part_id < 0:
        raise PerceptionError(f"{where} is on the background (segmentation id -1), not on a part")
    return frame.segmentation == part_id


# --- geometric backend ---------------------------------------------------------------------------------


def _geometric_mask(frame, ui, vi, cfg, where) -> tuple[np.ndarray, Plane]:
    """The panel's mask and plane; the work is done in a region of interest (ROI) around the click.

    Only the seed window (padded for the normals' support) is processed to find the seed plane. A few
    image rows and columns through the click's foot on that plane then bound the panel (see
    :func:`_initial_roi`), and the region growing runs on that crop. If the mask comes within
    :func:`_guard_px` of a side of the crop that is not the image's edge, that side moves out (by half
    the crop's size) and the crop is processed again, so the result is the one the whole image would
    give: every operation (normals, grooves, specks, erosion, hull, protrusions) reaches at most the
    guard's width.
    """
    h, w = frame.depth_m.shape
    window = _seed_window(frame, ui, vi, cfg)
    sigma_m = depth_noise_m(frame.depth_m[window])
    # Noisy depth needs a longer baseline for its normals: about two noise stds per step.
    pixel_m = float(frame.depth_m[vi, ui]) / frame.K[0, 0]
    step_px = int(np.clip(np.ceil(sigma_m / (2.0 * pixel_m)), 1, 4))
    guard = _guard_px(step_px, cfg)
    seed_box = _padded((window[0].start, window[0].stop, window[1].start, window[1].stop), 3 * step_px + 2, h, w)
    seed = _Crop(frame, seed_box)
    seed_points = seed.points()
    seed_normals = normals_cam(seed_points, step_px)
    click_cam = seed_points[vi - seed_box[0], ui - seed_box[2]]
    plane, tolerance = _seed_plane(seed_points, seed_normals, seed.local(window), click_cam, sigma_m, cfg, where)
    _refuse_floor(frame, plane, click_cam, cfg, where)
    box = _initial_roi(frame, plane, tolerance, click_cam, window, guard, cfg)
    while True:
        crop = _Crop(frame, box)
        local_mask, local_plane = _grow_in_crop(crop, step_px, plane, tolerance, ui - box[2], vi - box[0], cfg, where)
        touching = _touching_sides(local_mask, box, guard, h, w)
        if not touching:
            break
        box = _expanded(box, touching, h, w)
    mask = np.zeros((h, w), bool)
    mask[box[0]:box[1], box[2]:box[3]] = local_mask
    return mask, local_plane


class _Crop:
    """A rectangle ``(v0, v1, u0, u1)`` of a frame, with its own intrinsics (principal point shifted)."""

    def __init__(self, frame: RGBDFrame, box: tuple[int, int, int, int]):
        v0, v1, u0, u1 = box
        self.box = box
        self.depth_m = frame.depth_m[v0:v1, u0:u1]
        self.rgb = frame.rgb[v0:v1, u0:u1]
        self.K = frame.K.copy()
        self.K[0, 2] -= u0
        self.K[1, 2] -= v0
        self.T_world_cam = frame.T_world_cam

    def points(self) -> np.ndarray:
        """The crop's organized camera-frame points (the same values as the whole image's)."""
        return organized_points_cam(self.depth_m, self.K)

    def local(self, window: tuple[slice, slice]) -> tuple[slice, slice]:
        v0, _, u0, _ = self.box
        return slice(window[0].start - v0, window[0].stop - v0), slice(window[1].start - u0, window[1].stop - u0)


def _grow_in_crop(crop: _Crop, step_px, plane, tolerance, ui, vi, cfg, where) -> tuple[np.ndarray, Plane]:
    """The region growing of the module docstring on one crop (click ``(ui, vi)`` in crop pixels)."""
    points = crop.points()
    normals = normals_cam(points, step_px)
    grooves = _colour_grooves(crop.rgb, cfg) if cfg.use_colour_grooves else np.zeros(crop.depth_m.shape, bool)
    for _ in range(2):  # grow, refit the plane to the region, grow again with the refined plane
        candidates = _without_specks(_on_plane(points, normals, plane, tolerance, cfg), cfg) & ~grooves
        region = _grow(crop, points, candidates, plane, ui, vi, cfg)
        if region is None or region.sum() < 3:
            raise PerceptionError(f"the mask of {where} is empty: no pixel of the plane under the click")
        plane, tolerance = _refit(points[region], tolerance / cfg.noise_factor, cfg)
    # Thin shadows (of the handle's posts, say) can cut a strip of the panel off the region; the strip is
    # still on the plane and inside the region's outline.
    hull = _hull_mask(region)
    region |= hull & _on_plane(points, normals, plane, tolerance, cfg)
    region |= _protrusions(crop, points, region, hull, plane, tolerance, cfg)
    return ndimage.binary_fill_holes(region), plane


def _guard_px(step_px: int, cfg) -> int:
    """How far from a crop's edge its result can differ from the whole image's: the normals' support
    (``3 step_px``), the grooves' 5 x 5 closing (4 px), a speck cut by the edge (``speck_px``) and the
    channel cut (``leak_cut_px + 1``), plus a pixel."""
    return max(3 * step_px, 4, cfg.speck_px, cfg.leak_cut_px + 1) + 1


def _padded(box, pad: int, h: int, w: int) -> tuple[int, int, int, int]:
    v0, v1, u0, u1 = box
    return max(v0 - pad, 0), min(v1 + pad, h), max(u0 - pad, 0), min(u1 + pad, w)


def _touching_sides(mask: np.ndarray, box, guard: int, h: int, w: int) -> tuple[str, ...]:
    """The sides of the crop (``top``, ``bottom``, ``left``, ``right``) that are not the image's edge and
    that the mask comes within ``guard`` pixels of."""
    rows, cols = np.any(mask, axis=1), np.any(mask, axis=0)
    if not rows.any():
        return ()
    r = np.flatnonzero(rows)
    c = np.flatnonzero(cols)
    v0, v1, u0, u1 = box
    sides = []
    if v0 > 0 and r[0] < guard:
        sides.append("top")
    if v1 < h and r[-1] >= (v1 - v0) - guard:
        sides.append("bottom")
    if u0 > 0 and c[0] < guard:
        sides.append("left")
    if u1 < w and c[-1] >= (u1 - u0) - guard:
        sides.append("right")
    return tuple(sides)


def _expanded(box, sides, h: int, w: int) -> tuple[int, int, int, int]:
    """``box`` with each of ``sides`` moved out by half the box's size (at least 32 pixels)."""
    v0, v1, u0, u1 = box
    dv, du = max((v1 - v0) // 2, 32), max((u1 - u0) // 2, 32)
    return (max(v0 - dv, 0) if "top" in sides else v0, min(v1 + dv, h) if "bottom" in sides else v1,
            max(u0 - du, 0) if "left" in sides else u0, min(u1 + du, w) if "right" in sides else u1)


def _initial_roi(frame, plane: Plane, tolerance: float, click_cam, window, guard: int, cfg):
    """A crop ``(v0, v1, u0, u1)`` that probably holds the whole panel: the extent of the panel along
    rows and columns around the click's foot on the plane, an eighth larger each way, with
    the seed window and the guard band.

    Along each line a pixel counts as the panel's unless it has no depth, lies behind the plane by more
    than the tolerance, stands off it by more than ``protrusion_max_m`` or is on a dark groove; the panel
    ends at the first such pixel. A line can end early on the handle, its shadow
    or a gap line that crosses it at a slant, so there are :data:`_ROI_LINES` rows and as many columns,
    :data:`_ROI_LINE_SPACING_M` apart around the foot, and the crop spans the longest runs. A crop that
    is too small only costs a second pass (the mask touches its side, which then moves out); one that
    reaches into a coplanar neighbour only costs time.
    """
    h, w = frame.depth_m.shape
    foot = click_cam - (float(click_cam @ plane.normal) - plane.offset) * plane.normal
    fu, fv = pixels_from_points_cam(frame.K, foot[None])[0]
    if not np.all(np.isfinite([fu, fv])):
        fu, fv = (window[1].start + window[1].stop) // 2, (window[0].start + window[0].stop) // 2
    fu, fv = int(np.clip(round(fu), 0, w - 1)), int(np.clip(round(fv), 0, h - 1))
    spacing_px = _ROI_LINE_SPACING_M * frame.K[0, 0] / float(foot[2]) if foot[2] > 0 else 10.0
    offsets = np.unique(np.round(np.arange(-(_ROI_LINES // 2), _ROI_LINES // 2 + 1) * spacing_px).astype(int))
    rows, cols = fv + offsets, fu + offsets
    u_lo, u_hi = _panel_runs(frame, plane, tolerance, cfg, rows[(rows >= 0) & (rows < h)], fu, along_rows=True)
    v_lo, v_hi = _panel_runs(frame, plane, tolerance, cfg, cols[(cols >= 0) & (cols < w)], fv, along_rows=False)
    pad_v = (v_hi - v_lo) // 8 + guard
    pad_u = (u_hi - u_lo) // 8 + guard
    box = (max(v_lo - pad_v, 0), min(v_hi + pad_v, h), max(u_lo - pad_u, 0), min(u_hi + pad_u, w))
    seed = _padded((window[0].start, window[0].stop, window[1].start, window[1].stop), guard, h, w)
    return min(box[0], seed[0]), max(box[1], seed[1]), min(box[2], seed[2]), max(box[3], seed[3])


def _panel_runs(frame, plane: Plane, tolerance: float, cfg, lines: np.ndarray, centre: int,
                along_rows: bool) -> tuple[int, int]:
    """``[lo, hi)``: the union of the runs of panel pixels through ``centre`` along image rows ``lines``
    (``along_rows``) or columns ``lines``; ``[centre, centre + 1)`` when there are none."""
    if len(lines) == 0:
        return centre, centre + 1
    depth = frame.depth_m if along_rows else frame.depth_m.T
    (fa, ca), (fx, cx) = ((frame.K[0, 0], frame.K[0, 2]), (frame.K[1, 1], frame.K[1, 2])) if along_rows else \
        ((frame.K[1, 1], frame.K[1, 2]), (frame.K[0, 0], frame.K[0, 2]))
    n_along, n_across = (plane.normal[0], plane.normal[1]) if along_rows else (plane.normal[1], plane.normal[0])
    z = depth[lines].astype(float)  # (lines, length)
    along = (np.arange(z.shape[1]) - ca) / fa
    across = (lines.astype(float) - cx) / fx
    height = z * (n_along * along[None] + n_across * across[:, None] + plane.normal[2]) - plane.offset
    stop = ~(z > 0) | (height < -tolerance) | (height > cfg.protrusion_max_m)
    if cfg.use_colour_grooves:
        # Each line's 9-pixel strip, stacked: a 5 x 5 closing at a strip's middle line sees only its strip.
        # (Beyond the image edge the strip is mirrored, as the closing's own boundary rule does.)
        index = (lines[:, None] + np.arange(-4, 5)[None]).ravel()
        index = np.where(index < 0, -index - 1, np.where(index >= depth.shape[0],
                                                         2 * depth.shape[0] - index - 1, index))
        strips = frame.rgb[index] if along_rows else frame.rgb[:, index].transpose(1, 0, 2)
        stop |= _colour_grooves(strips, cfg)[4::9]
    length = stop.shape[1]
    before, after = stop[:, :centre], stop[:, centre:]
    lo = np.where(before.any(1), centre - np.argmax(before[:, ::-1], axis=1), 0)
    hi = np.where(after.any(1), centre + np.argmax(after, axis=1), length)
    return int(min(lo.min(), centre)), int(max(hi.max(), centre + 1))


def _refuse_floor(frame, plane: Plane, click_cam: np.ndarray, cfg, where: str) -> None:
    """Refuse a click on the floor: a horizontal plane less than ``floor_height_m`` above z = 0.

    Only low planes: an oven door or a flap opened towards horizontal is a part to click on (measured on
    unseen cabinets: 6 of 126 views of opened fronts were refused while every horizontal plane was).
    """
    n_world = frame.T_world_cam[:3, :3] @ plane.normal
    tilt_deg = math.degrees(math.acos(min(1.0, abs(float(n_world[2])))))
    height_m = float(frame.T_world_cam[2, :3] @ click_cam + frame.T_world_cam[2, 3])
    if tilt_deg < cfg.horizontal_tolerance_deg and height_m < cfg.floor_height_m:
        raise PerceptionError(f"{where} is on a horizontal surface (the floor: {height_m:.2f} m high, normal "
                              f"{tilt_deg:.0f} deg from vertical), not on a door or drawer front")


def _colour_grooves(rgb: np.ndarray, cfg) -> np.ndarray:
    """Thin dark lines (at most 4 px wide): pixels much darker than the grey closing of their 5x5 patch."""
    grey3 = np.asarray(rgb, dtype=np.uint16).sum(axis=-1)  # 3 x the grey value, exact in integers
    closed3 = ndimage.grey_closing(grey3, size=(5, 5))
    return (closed3 - grey3) > cfg.groove_contrast * np.maximum(closed3, 3)


def _seed_window(frame, ui, vi, cfg) -> tuple[slice, slice]:
    """The square of about ``seed_radius_m`` around the click, in pixels at the click's depth."""
    r = int(np.clip(cfg.seed_radius_m * frame.K[0, 0] / float(frame.depth_m[vi, ui]), 5, 80))
    return slice(max(vi - r, 0), vi + r + 1), slice(max(ui - r, 0), ui + r + 1)


def _seed_plane(points, normals, window, click_cam, sigma_m: float, cfg, where: str) -> tuple[Plane, float]:
    """The plane of the clicked part: the best-supported plane in the window, or a well-supported plane
    nearer to the click in front of it.

    Plane proposals are triangles of window pixels a third of the window apart (long enough for noisy
    depth); a proposal's support is the number of window pixels on it, with normals along it. A click on
    a handle hits a bar that stands off its panel, and behind a panel edge there may be a larger plinth
    or floor: so the planes are taken in turn (most support first, among the pixels no earlier plane
    took), and a later one wins if it lies between the earlier one and the click and has at least
    ``seed_min_support`` of the first one's support. Supports are counted on every other pixel of the
    window in each direction (a quarter of them); the chosen plane's pixels are all those on it.
    """
    n_hyp, offsets = _triangle_planes(points[window])
    p, n = points[window].reshape(-1, 3), normals[window].reshape(-1, 3)
    rows, cols = np.indices(points[window].shape[:2])
    ok = np.isfinite(p[:, 2]) & (np.abs(n).sum(1) > 0)
    counted = (((rows % 2 == 0) & (cols % 2 == 0)).ravel())[ok]
    p, n = p[ok], n[ok]
    if len(p) < 10 or len(offsets) == 0 or not counted.any():
        raise PerceptionError(f"no surface around {where}: too few pixels with depth")
    tol = max(3.0 * cfg.plane_tolerance_m, cfg.noise_factor * sigma_m)
    cos_tol = math.cos(math.radians(cfg.normal_tolerance_deg))

    def on_planes(rows_p, rows_n, which=slice(None)):  # (pixels, proposals): on the plane, normal along it
        return (np.abs(rows_p @ n_hyp[which].T - offsets[which]) < tol) & (rows_n @ n_hyp[which].T > cos_tol)

    on = on_planes(p[counted], n[counted])
    height = n_hyp @ click_cam - offsets  # > 0: the click is in front of the plane
    on_counts = on.astype(np.float32)  # supports as one matrix product (exact: counts < 2^24)
    free, limit, first, h_chosen = np.ones(len(on), bool), np.inf, None, None
    for _ in range(3):
        support = np.where((height > -tol) & (height < limit - tol), free.astype(np.float32) @ on_counts, 0)
        h = int(np.argmax(support))
        if support[h] == 0 or (first is not None and support[h] < cfg.seed_min_support * first):
            break
        first = support[h] if first is None else first
        h_chosen, limit, free = h, height[h], free & ~on[:, h]
    if h_chosen is None:  # the click is behind every plane: take the best supported one
        h_chosen = int(np.argmax(on.sum(0)))
    chosen = on_planes(p, n, slice(h_chosen, h_chosen + 1))[:, 0]
    if chosen.sum() < 3:
        raise PerceptionError(f"no plane around {where}: the surface there is not flat")
    return _refit(p[chosen], sigma_m, cfg)


def _triangle_planes(window_points: np.ndarray, n_side: int = 15) -> tuple[np.ndarray, np.ndarray]:
    """Planes through pixel triangles ``(a, a + d right, a + d down)`` on a grid of ``n_side^2`` anchors.

    Returns unit normals (towards the camera) and offsets of the triangles whose pixels have depth.
    """
    h, w, _ = window_points.shape
    d = max(2, min(h, w) // 3)
    rows = np.linspace(0, h - 1 - d, n_side).astype(int)
    cols = np.linspace(0, w - 1 - d, n_side).astype(int)
    r, c = (a.ravel() for a in np.meshgrid(rows, cols, indexing="ij"))
    a, b, e = window_points[r, c], window_points[r, c + d], window_points[r + d, c]
    normal = np.cross(e - a, b - a)  # (down) x (right): towards the camera
    length = np.linalg.norm(normal, axis=1)
    ok = np.isfinite(length) & (length > 0)
    normal = normal[ok] / length[ok, None]
    return normal, np.sum(normal * a[ok], axis=1)


def _refit(points: np.ndarray, sigma_m: float, cfg) -> tuple[Plane, float]:
    """Robust refit, oriented towards the camera; the tolerance from the residuals' robust spread.

    A region of tens of thousands of pixels is fitted on every k-th of its points (at most
    :data:`_REFIT_POINTS`, in raster order, so spread over the whole region): a plane's parameters from
    4096 points differ from those of all points by far less than the tolerance. The weights are those of
    every point.
    """
    inlier_m = max(cfg.plane_tolerance_m, sigma_m)
    sample = points[::-(-len(points) // _REFIT_POINTS)] if len(points) > _REFIT_POINTS else points
    fit = fit_plane(sample, inlier_m=inlier_m)
    normal, offset = fit.normal, fit.offset
    if offset > 0:  # the camera (the origin) must be on the side the normal points to
        normal, offset = -normal, -offset
    residual = sample @ normal - offset
    sigma = 1.4826 * float(np.median(np.abs(residual - np.median(residual))))
    weights = fit.weights if sample is points else 1.0 / (1.0 + ((points @ normal - offset) / inlier_m) ** 2)
    return Plane(normal, offset, weights), max(cfg.plane_tolerance_m, cfg.noise_factor * sigma)


def _on_plane(points, normals, plane: Plane, tolerance: float, cfg) -> np.ndarray:
    distance = np.abs(points @ plane.normal - plane.offset)
    aligned = normals @ plane.normal > math.cos(math.radians(cfg.normal_tolerance_deg))
    return (np.nan_to_num(distance, nan=np.inf) < tolerance) & aligned


def _without_specks(candidates: np.ndarray, cfg) -> np.ndarray:
    """The candidates with small (8-connected) holes filled: noise, where edges form long chains."""
    labels, _ = ndimage.label(~candidates, structure=_EIGHT_CONNECTED)
    sizes = np.bincount(labels.ravel())
    return candidates | ((sizes < cfg.speck_px)[labels] & (labels > 0))


def _grow(frame, points, candidates, plane: Plane, ui, vi, cfg) -> np.ndarray | None:
    """The 4-connected candidate region at the foot of the click, cut at narrow channels.

    Where a gap line between two fronts was missed for a pixel or two, the candidates of both fronts
    touch through a narrow channel. Eroding by ``leak_cut_px`` cuts such channels; the region found on
    the eroded candidates then grows back by ``leak_cut_px + 1`` steps, but only within the candidates.
    """
    core = ndimage.binary_erosion(candidates, _FOUR_CONNECTED, iterations=cfg.leak_cut_px)
    labels, _ = ndimage.label(core, structure=_FOUR_CONNECTED)
    seed_label = _seed_label(frame, points, labels, plane, ui, vi, cfg)
    if seed_label == 0:
        return None
    return ndimage.binary_dilation(labels == seed_label, _FOUR_CONNECTED, iterations=cfg.leak_cut_px + 1,
                                   mask=candidates)


def _seed_label(frame, points, labels, plane: Plane, ui, vi, cfg) -> int:
    """The component that covers most of a small disk around the click's foot on the plane.

    The click is usually on the handle, which stands off the panel; its foot on the plane is the
    handle's base, on the panel it belongs to. The disk (``seed_radius_m / 2``) is large enough that
    specks of noise next to the foot do not win and small enough to stay on the clicked panel.
    """
    p = points[vi, ui]
    foot = p - (float(p @ plane.normal) - plane.offset) * plane.normal
    fu, fv = pixels_from_points_cam(frame.K, foot[None])[0]
    if not np.all(np.isfinite([fu, fv])):
        fu, fv = ui, vi
    radius = max(3.0, 0.5 * cfg.seed_radius_m * frame.K[0, 0] / float(foot[2]))
    cv, cu = np.nonzero(labels)
    if len(cu) == 0:
        return 0
    d2 = (cu - fu) ** 2 + (cv - fv) ** 2
    near = labels[cv[d2 <= radius**2], cu[d2 <= radius**2]]
    if len(near) == 0:
        nearest = int(np.argmin(d2))
        return int(labels[cv[nearest], cu[nearest]])
    return int(np.argmax(np.bincount(near)))


def _hull_mask(region: np.ndarray) -> np.ndarray:
    """The pixels inside the convex hull of ``region`` (the region itself if it is degenerate)."""
    v, u = np.nonzero(region & ~ndimage.binary_erosion(region))
    try:
        hull = ConvexHull(np.column_stack([u, v]).astype(float))
    except (QhullError, ValueError):
        return region.copy()
    v0, v1, u0, u1 = v.min(), v.max() + 1, u.min(), u.max() + 1
    # Pixel (u, v) is inside when a u + b v + c <= 0.5 for every hull facet (a, b, c): per row, an
    # interval of u between the facets that face left (a < 0) and those that face right (a > 0).
    a, b, c = hull.equations.T
    rows = np.arange(v0, v1, dtype=float)[:, None]
    bound = (0.5 - c - b * rows) / np.where(a == 0, 1.0, a)  # (rows, facets)
    lo = np.max(np.where(a < 0, bound, -np.inf), axis=1)
    hi = np.min(np.where(a > 0, bound, np.inf), axis=1)
    flat_ok = np.all(np.where(a == 0, b * rows + c <= 0.5, True), axis=1)
    cols = np.arange(u0, u1, dtype=float)
    inside = (cols >= lo[:, None]) & (cols <= hi[:, None]) & flat_ok[:, None]
    out = np.zeros_like(region)
    out[v0:v1, u0:u1] = inside
    return out


def _protrusions(frame, points, region, hull, plane: Plane, tolerance: float, cfg) -> np.ndarray:
    """Pixels in front of the panel (up to ``protrusion_max_m``) attached to it whose foot is on it."""
    height = np.nan_to_num(points @ plane.normal - plane.offset, nan=-1.0)
    cv, cu = np.nonzero((height > tolerance) & (height < cfg.protrusion_max_m))
    feet = points[cv, cu] - height[cv, cu][:, None] * plane.normal
    fu, fv = np.round(pixels_from_points_cam(frame.K, feet)).astype(int).T
    h, w = region.shape
    ok = (fu >= 0) & (fu < w) & (fv >= 0) & (fv < h)
    ok[ok] = hull[fv[ok], fu[ok]]
    on_panel = np.zeros_like(region)
    on_panel[cv[ok], cu[ok]] = True
    labels, _ = ndimage.label(on_panel, structure=_EIGHT_CONNECTED)
    touching = np.unique(labels[ndimage.binary_dilation(region, _EIGHT_CONNECTED) & on_panel])
    return np.isin(labels, touching[touching > 0])


# --- Segment Anything backend --------------------------------------------------------------------------


def _sam_mask(frame, ui, vi, checkpoint: str | None, model_type: str | None) -> np.ndarray:
    try:
        import segment_anything  # noqa: F401  (an optional dependency)
    except ImportError:
        raise InputError("the 'sam' backend needs the segment_anything package (pip install "
                         "segment-anything); use backend='geometric' without it") from None
    if checkpoint is None or not os.path.isfile(checkpoint):
        raise InputError(f"the 'sam' backend needs sam_checkpoint, the path of a local Segment Anything "
                         f"checkpoint (.pth); got {checkpoint!r} (nothing is downloaded)")
    predictor = _sam_predictor(os.path.abspath(checkpoint), model_type or _sam_model_type(checkpoint))
    predictor.set_image(np.ascontiguousarray(frame.rgb))
    masks, scores, _ = predictor.predict(point_coords=np.array([[ui, vi]], dtype=float),
                                         point_labels=np.array([1]), multimask_output=True)
    return np.asarray(masks[int(np.argmax(scores))], dtype=bool)


def _sam_model_type(checkpoint: str) -> str:
    name = os.path.basename(checkpoint).lower()
    for model_type in ("vit_h", "vit_l", "vit_b"):
        if model_type in name:
            return model_type
    raise InputError(f"cannot tell the SAM model type from {name!r}; pass sam_model_type "
                     "('vit_h', 'vit_l' or 'vit_b')")


@functools.lru_cache(maxsize=2)
def _sam_predictor(checkpoint: str, model_type: str):
    import segment_anything

    if model_type not in segment_anything.sam_model_registry:
        raise InputError(f"unknown SAM model type {model_type!r}; use vit_h, vit_l or vit_b")
    return segment_anything.SamPredictor(segment_anything.sam_model_registry[model_type](checkpoint=checkpoint))
