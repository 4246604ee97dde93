"""Geometric fits to grasp positions: a 3-D line (prismatic) and a 3-D circle (revolute).

Only numpy. The estimator's initial guess (:mod:`~screwgraph.estimation.initial_guess`) starts from these
fits, and the Sturm-style baseline (:mod:`~screwgraph.experiments.baselines`) scores them with the BIC.
The circle is the PCA plane's algebraic (Kasa) circle refined on the geometric distance
(:mod:`~screwgraph.estimation.circle_refinement`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from screwgraph.errors import InputError
from screwgraph.estimation.circle_refinement import (
    circle_cost_after_step,
    refine_circle,
)

#: Circle radii are clamped to this times the points' RMS spread (collinear or nearly so data).
_MAX_RADIUS_RATIO = 1e6


@dataclass(frozen=True, eq=False)
class LineFit:
    """A 3-D line ``point + s * direction``; ``residuals[i] = x_i - (closest line point)``."""

    point: np.ndarray
    direction: np.ndarray
    residuals: np.ndarray


@dataclass(frozen=True, eq=False)
class CircleFit:
    """A circle of ``radius`` about ``centre`` in the plane with unit ``normal``.

    ``residuals[i] = x_i - (closest point on the circle)``; ``angles[i]`` is the angle of ``x_i``
    about ``normal`` (right-hand rule) measured from the first point, unwrapped, in radians.
    """

    centre: np.ndarray
    normal: np.ndarray
    radius: float
    residuals: np.ndarray
    angles: np.ndarray


def validated_positions(points, source: str | None = None) -> np.ndarray:
    """Validate ``points`` as a finite (N, 3) array with N >= 3 that is not a single point."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"positions must have shape (N, 3), got {pts.shape}", source=source)
    if pts.shape[0] < 3:
        raise InputError(f"need at least 3 positions to fit a joint, got {pts.shape[0]}",
                         source=source)
    if not np.all(np.isfinite(pts)):
        raise InputError("positions contain non-finite values", source=source)
    if np.ptp(pts, axis=0).max() <= 1e-12:
        raise InputError("all positions coincide: there is no motion to fit", source=source)
    return pts


def _principal_axes(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid, singular values and right singular vectors (rows, decreasing) of ``pts``."""
    centroid = pts.mean(axis=0)
    _, s, vt = np.linalg.svd(pts - centroid, full_matrices=False)
    return centroid, s, vt


def plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit ``e1, e2`` with ``e1 x e2 = normal`` (a right-handed frame ``e1, e2, normal``)."""
    helper = np.eye(3)[int(np.argmin(np.abs(normal)))]
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(normal, e1)


def _circle_residuals(pts, centre, normal, radius) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Height ``h`` above the plane, radial error ``rho - r`` and in-plane radial unit vectors.

    With ``d = x - c``, ``h = n . d`` and ``rho = |d - h n|``, the closest circle point is
    ``c + r u`` with ``u = (d - h n) / rho``, so ``x - (c + r u) = h n + (rho - r) u``.
    """
    d = pts - centre
    h = d @ normal
    radial = d - np.outer(h, normal)
    rho = np.linalg.norm(radial, axis=1)
    on_axis = rho < 1e-15
    safe_rho = np.where(on_axis, 1.0, rho)[:, None]
    u = np.where(on_axis[:, None], plane_basis(normal)[0], radial / safe_rho)
    return h, rho - radius, u


def _circle_angles(pts, centre, normal) -> np.ndarray:
    """Unwrapped angles of ``pts`` about ``normal`` through ``centre``, relative to the first."""
    e1, e2 = plane_basis(normal)
    d = pts - centre
    phi = np.unwrap(np.arctan2(d @ e2, d @ e1))
    return phi - phi[0]


def _make_circle_fit(pts, centre, normal, radius) -> CircleFit:
    """Build a :class:`CircleFit`, flipping ``normal`` so the last angle is not negative."""
    angles = _circle_angles(pts, centre, normal)
    if angles[-1] < 0.0:
        normal, angles = -normal, -angles
    h, dr, u = _circle_residuals(pts, centre, normal, radius)
    residuals = np.outer(h, normal) + dr[:, None] * u
    return CircleFit(centre=centre, normal=normal, radius=float(radius), residuals=residuals,
                     angles=angles)


def fit_line(points) -> LineFit:
    """Least-squares 3-D line (total least squares / PCA).

    The line passes through the centroid ``m`` along the first right singular vector ``d`` of the
    centred points (the direction of largest variance), which minimises the sum of squared
    perpendicular distances. ``d`` is signed so that ``(x_last - x_0) . d >= 0``.
    ``residuals = (x - m) - ((x - m) . d) d``.
    """
    pts = validated_positions(points)
    centroid, _, vt = _principal_axes(pts)
    direction = vt[0] / np.linalg.norm(vt[0])
    if (pts[-1] - pts[0]) @ direction < 0.0:
        direction = -direction
    d = pts - centroid
    residuals = d - np.outer(d @ direction, direction)
    return LineFit(point=centroid, direction=direction, residuals=residuals)


def _kasa_circle(pts, centroid, normal):
    """Algebraic (Kasa) circle fit in the plane through ``centroid`` with ``normal``.

    In plane coordinates ``(x, y)`` solve ``x^2 + y^2 + D x + E y + F = 0`` by linear least
    squares; centre ``(-D/2, -E/2)``, radius ``sqrt(D^2/4 + E^2/4 - F)``. Returns None when the
    system is rank deficient (collinear points).
    """
    e1, e2 = plane_basis(normal)
    d = pts - centroid
    x, y = d @ e1, d @ e2
    a = np.column_stack([x, y, np.ones_like(x)])
    sol, _, rank, sv = np.linalg.lstsq(a, -(x * x + y * y), rcond=None)
    if rank < 3 or sv[-1] < 1e-9 * sv[0]:
        return None
    cx, cy = -0.5 * sol[0], -0.5 * sol[1]
    r2 = cx * cx + cy * cy - sol[2]
    if not np.isfinite(r2) or r2 <= 0.0:
        return None
    return centroid + cx * e1 + cy * e2, float(np.sqrt(r2))


def _kasa_start(pts, centroid, normal):
    """The Kasa circle as a start ``(p, frame, kappa)`` for :func:`refine_circle`, or None.

    ``p`` is the circle point nearest the centroid, ``m`` points from it to the centre.
    """
    kasa = _kasa_circle(pts, centroid, normal)
    if kasa is None:
        return None
    centre, radius = kasa
    radial = (centroid - centre) - ((centroid - centre) @ normal) * normal
    norm = np.linalg.norm(radial)
    u = radial / norm if norm > 1e-12 * radius else plane_basis(normal)[0]
    return centre + radius * u, np.column_stack([np.cross(-u, normal), -u, normal]), 1.0 / radius


def fit_circle(points) -> CircleFit:
    """Fit a circle in 3-D: PCA plane, Kasa circle in that plane, geometric refinement.

    1. Plane through the centroid; normal = the right singular vector of the smallest singular
       value of the centred points.
    2. Kasa algebraic fit in that plane (:func:`_kasa_circle`).
    3. Levenberg-Marquardt on the geometric distance over centre, normal and radius (in the
       curvature form of :func:`refine_circle`) from the Kasa circle, if that fits better
       than the PCA line (near-straight data can give a wild Kasa circle). Unless that leaves less
       than half the PCA line's squared error (a clearly curved arc), it is also run from the
       PCA line as a circle of zero curvature, and the lower cost wins -- so the circle never
       fits worse than the line.

    The curvature is clamped to ``>= 1 / (1e6 x RMS spread)``: collinear points give a finite
    circle of that enormous radius, which is practically the line, so the BIC then prefers the
    line. The normal is signed so the angle from the first to the last point is positive.
    """
    pts = validated_positions(points)
    centroid, s, vt = _principal_axes(pts)
    max_radius = _MAX_RADIUS_RATIO * max(float(s[0]) / np.sqrt(pts.shape[0]), 1e-9)
    line_cost = float(s[1] ** 2 + s[2] ** 2)
    start = _kasa_start(pts, centroid, vt[2])
    if start is not None and circle_cost_after_step(pts, start, np.zeros(6))[1] >= line_cost:
        start = None
    fits = [] if start is None else [refine_circle(pts, *start)]
    if not fits or fits[0][0] > 0.5 * line_cost:
        line_frame = np.column_stack([vt[0], np.cross(vt[2], vt[0]), vt[2]])
        fits.append(refine_circle(pts, centroid, line_frame, 0.0))
    _, p, frame, kappa = min(fits, key=lambda fit: fit[0])
    kappa = float(np.copysign(max(abs(kappa), 1.0 / max_radius), kappa))
    return _make_circle_fit(pts, p + frame[:, 1] / kappa, frame[:, 2].copy(), 1.0 / abs(kappa))
