"""The region growing of the ``geometric`` backend: the clicked panel as a connected region of its plane.

The clicked part is taken to be planar, as a door, flap or drawer front is. A plane is found robustly
in a small metric window around the click (:func:`seed_plane`; the click is usually on the handle, so
the panel behind it dominates the window); the pixels on that plane, with normals along it, that are
not on a dark colour groove (the shadow line of the 3 mm gap between flush fronts) form the candidates,
and the 4-connected candidate region at the foot of the click is the panel. Connectivity is what
separates coplanar neighbours: the gap between two fronts shows up as a line of pixels that are deeper
than the plane (through the gap the camera sees the neighbour's edge or the carcass) and darker than
their surroundings. Missed pixels of such a line leave narrow channels, which an erosion cuts. Holes
are filled, and parts that stand off the panel towards the camera by up to ``protrusion_max_m`` and
whose foot on the plane lies on the panel (the handle) are added. Noisy depth is measured (second
differences in the window) and widens the plane tolerance and the normals' baseline; isolated
off-plane specks are ignored; the gap lines in colour then still separate the fronts. A low horizontal
plane (the floor) is refused.

These are the steps; :mod:`~screwgraph.perception.segmentation_crop` runs them on a crop around the
click. ``cfg`` is a :class:`~screwgraph.perception.click_segmentation.GeometricSegmentationConfig`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError

from screwgraph.perception import PerceptionError
from screwgraph.perception.point_cloud import Plane, fit_plane, pixels_from_points_cam

#: Plane refits use at most this many of a region's points.
_REFIT_POINTS = 4096
_FOUR_CONNECTED = ndimage.generate_binary_structure(2, 1)
_EIGHT_CONNECTED = ndimage.generate_binary_structure(2, 2)


def refuse_floor(frame, plane: Plane, click_cam: np.ndarray, cfg, where: str) -> None:
    """Refuse a click whose plane is the floor: horizontal, and less than ``floor_height_m`` above z = 0
    where the click's foot meets it (the plane's height, not the click's: a click on a low handle in front
    of the floor has the floor's plane behind it, and :func:`seed_plane` takes the floor only when nothing
    else is there).

    Only low planes: an oven door or a flap opened towards horizontal is a part to click on (measured on
    unseen cabinets: 6 of 126 views of opened fronts were refused while every horizontal plane was).
    """
    n_world = frame.T_world_cam[:3, :3] @ plane.normal
    tilt_deg = math.degrees(math.acos(min(1.0, abs(float(n_world[2])))))
    foot_cam = click_cam - (float(plane.normal @ click_cam) - plane.offset) * plane.normal
    height_m = float(frame.T_world_cam[2, :3] @ foot_cam + frame.T_world_cam[2, 3])
    if tilt_deg < cfg.horizontal_tolerance_deg and height_m < cfg.floor_height_m:
        raise PerceptionError(f"{where} is on a horizontal surface (the floor: {height_m:.2f} m high, normal "
                              f"{tilt_deg:.0f} deg from vertical), not on a door or drawer front")


def floor_proposals(n_hyp: np.ndarray, on: np.ndarray, points: np.ndarray, T_world_cam, cfg) -> np.ndarray:
    """Which plane proposals are the floor: horizontal within ``horizontal_tolerance_deg``, with the mean
    world height of their supporting ``points`` below ``floor_height_m``. ``on``: (points, proposals)."""
    T = np.asarray(T_world_cam, dtype=float)
    up = n_hyp @ T[2, :3]  # the world z component of each (camera-frame) normal
    flat = np.abs(up) > math.cos(math.radians(cfg.horizontal_tolerance_deg))
    z = points @ T[2, :3] + T[2, 3]
    counts = on.sum(axis=0)
    height = (z @ on.astype(np.float64)) / np.maximum(counts, 1)
    return flat & (counts > 0) & (height < cfg.floor_height_m)


def colour_grooves(rgb: np.ndarray, cfg) -> np.ndarray:
    """Thin dark lines (at most 4 px wide): pixels much darker than the grey closing of their 5x5 patch."""
    grey3 = np.asarray(rgb, dtype=np.uint16).sum(axis=-1)  # 3 x the grey value, exact in integers
    closed3 = ndimage.grey_closing(grey3, size=(5, 5))
    return (closed3 - grey3) > cfg.groove_contrast * np.maximum(closed3, 3)


def seed_window(frame, ui, vi, cfg) -> tuple[slice, slice]:
    """The square of about ``seed_radius_m`` around the click, in pixels at the click's depth."""
    r = int(np.clip(cfg.seed_radius_m * frame.K[0, 0] / float(frame.depth_m[vi, ui]), 5, 80))
    return slice(max(vi - r, 0), vi + r + 1), slice(max(ui - r, 0), ui + r + 1)


def seed_plane(points, normals, window, click_cam, sigma_m: float, cfg, where: str,
               T_world_cam=None) -> tuple[Plane, float]:
    """The plane of the clicked part: the best-supported plane in the window, or a well-supported plane
    nearer to the click in front of it.

    Plane proposals are triangles of window pixels a third of the window apart (long enough for noisy
    depth); a proposal's support is the number of window pixels on it, with normals along it. A click on
    a handle hits a bar that stands off its panel, and behind a panel edge there may be a larger plinth
    or floor: so the planes are taken in turn (most support first, among the pixels no earlier plane
    took), and a later one wins if it lies between the earlier one and the click and has at least
    ``seed_min_support`` of the first one's support and is no narrower than a panel (the flat face of a
    lever handle in front of its door is narrower: :data:`_MIN_PANEL_SPREAD_M`). Supports are counted on every other pixel of the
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
    if T_world_cam is not None:
        floor = floor_proposals(n_hyp, on, p[counted], T_world_cam, cfg)
        if not floor.all():  # (only floor around the click: the caller's refuse_floor says so)
            n_hyp, offsets, on, height = n_hyp[~floor], offsets[~floor], on[:, ~floor], height[~floor]
    on_counts = on.astype(np.float32)  # supports as one matrix product (exact: counts < 2^24)
    free, limit, first, h_chosen = np.ones(len(on), bool), np.inf, None, None
    for _ in range(3):
        support = np.where((height > -tol) & (height < limit - tol), free.astype(np.float32) @ on_counts, 0)
        h = int(np.argmax(support))
        if support[h] == 0 or (first is not None and support[h] < cfg.seed_min_support * first):
            break
        if first is not None and _narrow_spread(p[counted][free & on[:, h]]) < _MIN_PANEL_SPREAD_M:
            break  # the face of a handle in front of the panel (a lever's), not a part
        first = support[h] if first is None else first
        h_chosen, limit, free = h, height[h], free & ~on[:, h]
    if h_chosen is None:  # the click is behind every plane: take the best supported one
        h_chosen = int(np.argmax(on.sum(0)))
    chosen = on_planes(p, n, slice(h_chosen, h_chosen + 1))[:, 0]
    if chosen.sum() < 3:
        raise PerceptionError(f"no plane around {where}: the surface there is not flat")
    return refit(p[chosen], sigma_m, cfg)


#: The standard deviation of a nearer plane's pixels across its narrower direction must reach this for it
#: to be a panel: 1.8 cm is a strip about 6 cm wide; the front face of robosuite's door lever (4 cm tall) is
#: 1.2 cm, a drawer front filling the seed window about 4.6 cm.
_MIN_PANEL_SPREAD_M = 0.018


def _narrow_spread(points: np.ndarray) -> float:
    """The standard deviation of ``points`` along their second principal direction (0 for < 3 points)."""
    if len(points) < 3:
        return 0.0
    centred = points - points.mean(axis=0)
    return float(np.linalg.svd(centred, compute_uv=False)[1] / math.sqrt(len(points)))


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


def refit(points: np.ndarray, sigma_m: float, cfg) -> tuple[Plane, float]:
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


def on_plane(points, normals, plane: Plane, tolerance: float, cfg) -> np.ndarray:
    distance = np.abs(points @ plane.normal - plane.offset)
    aligned = normals @ plane.normal > math.cos(math.radians(cfg.normal_tolerance_deg))
    return (np.nan_to_num(distance, nan=np.inf) < tolerance) & aligned


def without_specks(candidates: np.ndarray, cfg) -> np.ndarray:
    """The candidates with small (8-connected) holes filled: noise, where edges form long chains."""
    labels, _ = ndimage.label(~candidates, structure=_EIGHT_CONNECTED)
    sizes = np.bincount(labels.ravel())
    return candidates | ((sizes < cfg.speck_px)[labels] & (labels > 0))


def grow(frame, points, candidates, plane: Plane, ui, vi, cfg) -> np.ndarray | None:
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


def hull_mask(region: np.ndarray) -> np.ndarray:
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


def protrusions(frame, points, region, hull, plane: Plane, tolerance: float, cfg) -> np.ndarray:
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
