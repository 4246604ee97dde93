"""The crop of the ``geometric`` backend: the region growing runs on a crop around the click that grows.

:func:`geometric_mask` finds the seed plane in a small window around the click, bounds the panel by
scanning a few image rows and columns through the click's foot on that plane (:func:`_initial_roi`)
and runs the region growing of :mod:`~screwgraph.perception.plane_region` on that crop
(:func:`_grow_in_crop`). Where the mask comes within a guard band of a side of the crop that is not the
image's edge, that side moves out and the crop is processed again, so the mask is the one the whole
image would give, at a fraction of the cost (measured in docs/design-measurements.md).

``cfg`` is a :class:`~screwgraph.perception.click_segmentation.GeometricSegmentationConfig`.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from screwgraph.perception import PerceptionError
from screwgraph.perception.plane_region import (
    colour_grooves,
    grow,
    hull_mask,
    on_plane,
    protrusions,
    refit,
    refuse_floor,
    seed_plane,
    seed_window,
    without_specks,
)
from screwgraph.perception.point_cloud import (
    Plane,
    depth_noise_m,
    normals_cam,
    organized_points_cam,
    pixels_from_points_cam,
)
from screwgraph.robot_interface import RGBDFrame

#: The region of interest is bounded by scanning this many image rows and as many columns ...
_ROI_LINES = 9
#: ... this far apart (metres on the panel, at the click's depth), centred on the click's foot.
_ROI_LINE_SPACING_M = 0.04


def geometric_mask(frame, ui, vi, cfg, where) -> tuple[np.ndarray, Plane]:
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
    window = seed_window(frame, ui, vi, cfg)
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
    plane, tolerance = seed_plane(seed_points, seed_normals, seed.local(window), click_cam, sigma_m, cfg, where,
                                   T_world_cam=frame.T_world_cam)
    refuse_floor(frame, plane, click_cam, cfg, where)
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
    """The region growing of :mod:`~screwgraph.perception.plane_region` on one crop (click ``(ui, vi)``
    in crop pixels)."""
    points = crop.points()
    normals = normals_cam(points, step_px)
    grooves = colour_grooves(crop.rgb, cfg) if cfg.use_colour_grooves else np.zeros(crop.depth_m.shape, bool)
    for _ in range(2):  # grow, refit the plane to the region, grow again with the refined plane
        candidates = without_specks(on_plane(points, normals, plane, tolerance, cfg), cfg) & ~grooves
        region = grow(crop, points, candidates, plane, ui, vi, cfg)
        if region is None or region.sum() < 3:
            raise PerceptionError(f"the mask of {where} is empty: no pixel of the plane under the click")
        plane, tolerance = refit(points[region], tolerance / cfg.noise_factor, cfg)
    # Thin shadows (of the handle's posts, say) can cut a strip of the panel off the region; the strip is
    # still on the plane and inside the region's outline.
    hull = hull_mask(region)
    region |= hull & on_plane(points, normals, plane, tolerance, cfg)
    region |= protrusions(crop, points, region, hull, plane, tolerance, cfg)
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
        stop |= colour_grooves(strips, cfg)[4::9]
    length = stop.shape[1]
    before, after = stop[:, :centre], stop[:, centre:]
    lo = np.where(before.any(1), centre - np.argmax(before[:, ::-1], axis=1), 0)
    hi = np.where(after.any(1), centre + np.argmax(after, axis=1), length)
    return int(min(lo.min(), centre)), int(max(hi.max(), centre + 1))
