"""Geometry of an RGB-D frame: pixels <-> rays, depth -> points (and normals), points -> pixels, planes.

Conventions (those of :class:`~screwgraph.robot_interface.RGBDFrame`): the OpenCV camera frame (x right,
y down, z forward); a pixel is ``(u, v)`` = (column, row) with pixel centres on integers, so the pixel
``(u, v)`` with depth ``z`` (distance along the optical axis, 0 = no depth) back-projects to
``p_cam = z * K^-1 [u, v, 1]``. Arrays of pixels are ``(N, 2)`` in ``(u, v)`` order; images are indexed
``image[v, u]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy import ndimage

from screwgraph.errors import InputError
from screwgraph.robot_interface import RGBDFrame


def rays_cam_from_pixels(K: np.ndarray, pixels_uv: np.ndarray) -> np.ndarray:
    """Viewing rays ``K^-1 [u, v, 1]`` of ``(N, 2)`` pixels, scaled to ``z = 1`` (times depth: the point)."""
    uv = np.atleast_2d(np.asarray(pixels_uv, dtype=float))
    x = (uv[:, 0] - K[0, 2]) / K[0, 0]
    y = (uv[:, 1] - K[1, 2]) / K[1, 1]
    return np.column_stack([x, y, np.ones(len(uv))])


def pixels_from_points_cam(K: np.ndarray, points_cam: np.ndarray) -> np.ndarray:
    """Sub-pixel ``(u, v)`` of ``(N, 3)`` camera-frame points (NaN for points not in front of the camera)."""
    p = np.atleast_2d(np.asarray(points_cam, dtype=float))
    z = np.where(p[:, 2] > 0, p[:, 2], np.nan)
    return np.column_stack([K[0, 0] * p[:, 0] / z + K[0, 2], K[1, 1] * p[:, 1] / z + K[1, 2]])


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """``points_a = R_a_b points_b + t_a_b`` for ``(N, 3)`` points."""
    p = np.atleast_2d(np.asarray(points_b, dtype=float))
    return p @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def project_points_world(frame: RGBDFrame, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel ``(u, v)`` and optical-axis depth (m) of ``(N, 3)`` world points in ``frame``'s image."""
    points_cam = transform_points(np.linalg.inv(frame.T_world_cam), points_world)
    return pixels_from_points_cam(frame.K, points_cam), points_cam[:, 2]


def pixel_of(frame: RGBDFrame, u: float, v: float) -> tuple[int, int] | None:
    """The integer pixel ``(u, v)`` nearest to a sub-pixel position, or None if it is not in the image."""
    if not (np.isfinite(u) and np.isfinite(v)):
        return None
    ui, vi = int(round(float(u))), int(round(float(v)))
    h, w = frame.depth_m.shape
    return (ui, vi) if 0 <= ui < w and 0 <= vi < h else None


def organized_points_cam(depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """The ``(h, w, 3)`` camera-frame point of every pixel; NaN where there is no depth (``depth_m <= 0``)."""
    h, w = depth_m.shape
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    z = np.where(depth_m > 0, depth_m, np.nan).astype(float)
    return np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=-1)


def normals_cam(points: np.ndarray, step_px: int = 1) -> np.ndarray:
    """Unit normals ``(h, w, 3)`` of an organized cloud, towards the camera; zero where undefined.

    From central differences over ``step_px`` pixels (longer for noisy depth), averaged over a square of
    ``4 step_px + 1`` pixels. Computed in single precision, channel by channel (twice as fast as double:
    the segmentation compares normals only with a 25 deg tolerance).
    """
    s = step_px
    p = np.asarray(points).astype(np.float32)
    h, w, _ = p.shape
    du = np.full((3, h, w), np.nan, np.float32)
    dv = np.full((3, h, w), np.nan, np.float32)
    du[:, :, s:-s] = np.moveaxis(p[:, 2 * s:] - p[:, :-2 * s], -1, 0)
    dv[:, s:-s] = np.moveaxis(p[2 * s:] - p[:-2 * s], -1, 0)
    # (y down) x (x right) = -z: towards the camera.
    n = np.stack([dv[1] * du[2] - dv[2] * du[1], dv[2] * du[0] - dv[0] * du[2], dv[0] * du[1] - dv[1] * du[0]])
    with np.errstate(invalid="ignore", divide="ignore"):
        n /= np.sqrt(np.sum(n * n, axis=0))
    n = np.nan_to_num(n, nan=0.0, posinf=0.0, neginf=0.0)
    # Averaging unit normals (not raw cross products) keeps a one-pixel depth step from tilting its
    # neighbours' normals by more than a few degrees.
    n = ndimage.uniform_filter(n, size=(1, 4 * s + 1, 4 * s + 1))
    norm = np.sqrt(np.sum(n * n, axis=0))
    out = np.where(norm > 0.5, n / np.maximum(norm, 1e-12), 0.0)
    return np.moveaxis(out, 0, -1)


def depth_noise_m(depth_m: np.ndarray) -> float:
    """Robust std of the depth noise, from the median second difference along rows.

    A plane's depth has almost no second difference along a row (its inverse depth has none). For white
    noise of std sigma, ``z[u-1] - 2 z[u] + z[u+1]`` has std ``sqrt(6) sigma``; its median
    absolute value is ``0.6745 sqrt(6) sigma``. Edges are a small fraction of the pixels and do not move
    the median.
    """
    z = np.where(depth_m > 0, depth_m.astype(float), np.nan)
    second = np.abs(z[:, :-2] - 2.0 * z[:, 1:-1] + z[:, 2:])
    second = second[np.isfinite(second)]
    return float(np.median(second)) / (0.6745 * math.sqrt(6.0)) if len(second) else 0.0


def context_ring(mask: np.ndarray, depth_m: np.ndarray, K: np.ndarray, width_m: float) -> np.ndarray:
    """The pixels around ``mask``, outside it, whose points lie near the masked part: the surroundings
    (carcass, frame, neighbouring fronts) that the flow network sees as context.

    A pixel is in the ring when it has depth, is within ``width_m * fx / z`` pixels of the nearest masked
    pixel with depth (``z``: the mask's median depth; at least one pixel), so that the band is about
    ``width_m`` wide at any image size and distance, and its point is within ``2 * width_m`` of that
    pixel's point: what shows behind a depth step (a wall, the far floor) is left out. Returns an
    ``(h, w)`` bool image, all False for a mask without depth.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != depth_m.shape:
        raise InputError(f"a mask must have the depth image's shape {depth_m.shape}, got {mask.shape}")
    if not width_m > 0:
        raise InputError(f"the context ring's width must be positive, got {width_m}")
    has_depth = depth_m > 0
    seed = mask & has_depth
    ring = np.zeros_like(mask)
    if not seed.any():
        return ring
    radius = max(1, int(round(width_m * float(K[0, 0]) / float(np.median(depth_m[seed])))))
    rows, cols = np.nonzero(seed)
    r0, r1 = max(rows.min() - radius, 0), min(rows.max() + radius + 1, mask.shape[0])
    c0, c1 = max(cols.min() - radius, 0), min(cols.max() + radius + 1, mask.shape[1])
    distance_px, (near_r, near_c) = ndimage.distance_transform_edt(~seed[r0:r1, c0:c1], return_indices=True)
    candidate = (distance_px <= radius) & ~mask[r0:r1, c0:c1] & has_depth[r0:r1, c0:c1]
    v, u = np.nonzero(candidate)
    points = rays_cam_from_pixels(K, np.column_stack([u + c0, v + r0])) * depth_m[v + r0, u + c0][:, None]
    nv, nu = near_r[v, u] + r0, near_c[v, u] + c0
    nearest = rays_cam_from_pixels(K, np.column_stack([nu, nv])) * depth_m[nv, nu][:, None]
    keep = np.linalg.norm(points - nearest, axis=1) <= 2.0 * width_m
    ring[v[keep] + r0, u[keep] + c0] = True
    return ring


@dataclass(frozen=True)
class MaskedCloud:
    """The points of the masked pixels that have depth, in the camera frame, with their pixels."""

    points_cam: np.ndarray  # (N, 3)
    pixels_uv: np.ndarray  # (N, 2) int, (column, row)
    T_world_cam: np.ndarray  # (4, 4)

    @property
    def points_world(self) -> np.ndarray:
        return transform_points(self.T_world_cam, self.points_cam)

    def __len__(self) -> int:
        return len(self.points_cam)


def masked_cloud(frame: RGBDFrame, mask: np.ndarray) -> MaskedCloud:
    """Back-project the pixels of ``mask`` (an ``(h, w)`` boolean image) that have depth."""
    mask = np.asarray(mask)
    if mask.shape != frame.depth_m.shape or mask.dtype != bool:
        raise InputError(f"a mask must be a boolean image of shape {frame.depth_m.shape}, "
                         f"got {mask.dtype} {mask.shape}")
    v, u = np.nonzero(mask & (frame.depth_m > 0))
    pixels = np.column_stack([u, v])
    points = rays_cam_from_pixels(frame.K, pixels) * frame.depth_m[v, u].astype(float)[:, None]
    return MaskedCloud(points, pixels, np.asarray(frame.T_world_cam, dtype=float))


class Plane(NamedTuple):
    """The plane ``normal . p = offset`` (unit normal), with the weights of its robust fit per point."""

    normal: np.ndarray
    offset: float
    weights: np.ndarray

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, dtype=float) @ self.normal - self.offset


def fit_plane(points: np.ndarray, weights: np.ndarray | None = None, inlier_m: float | None = None,
              iterations: int = 5) -> Plane:
    """Weighted total-least-squares plane, made robust by re-weighting (Cauchy) when ``inlier_m`` is given.

    Each iteration fits the plane through the weighted centroid with the normal along the weighted
    scatter's smallest eigenvector, then sets ``w_i = w0_i / (1 + (d_i / inlier_m)^2)`` from the
    distances ``d_i``, so that points off the plane (a handle standing off a panel) stop pulling it.
    """
    p = np.asarray(points, dtype=float)
    w0 = np.ones(len(p)) if weights is None else np.asarray(weights, dtype=float)
    if len(p) < 3 or w0.sum() <= 0:
        raise InputError(f"a plane fit needs at least 3 weighted points, got {len(p)}")
    w = w0.copy()
    for _ in range(iterations if inlier_m is not None else 1):
        centroid = (w[:, None] * p).sum(0) / w.sum()
        d = p - centroid
        _, vecs = np.linalg.eigh((w[:, None] * d).T @ d)
        normal = vecs[:, 0]
        if inlier_m is not None:
            w = w0 / (1.0 + (d @ normal / inlier_m) ** 2)
    return Plane(normal, float(normal @ centroid), w)
