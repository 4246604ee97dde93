"""Baseline joint estimators that screwgraph is compared against.

Two baselines, both returning a :class:`BaselineEstimate`:

* :func:`two_pose_estimate` -- the "two-pose shortcut": the screw of the relative motion between
  the first and the last grasp pose, ``xi_body = Log(T_0^-1 T_last)``, moved to the world frame
  with the adjoint of ``T_0``.
* :func:`sturm_estimate` -- in the style of Sturm, Stachniss and Burgard ("A probabilistic
  framework for learning kinematic models of articulated objects", JAIR 41, 2011): fit a line
  (prismatic) and a circle in a plane (revolute) to the grasp *positions*, and choose between them
  with the Bayesian information criterion.

Only numpy is used for the fits; gtsam only for ``Pose3.Logmap`` / ``AdjointMap`` in the shortcut.

Conventions. Twists are 6-vectors ``[omega, v]`` (GTSAM's Pose3 tangent order), spatial twists in
the trajectory's world frame. Estimates are normalised: revolute ``|omega| = 1`` and
``v = -omega x p`` for any point ``p`` on the axis (zero pitch); prismatic ``omega = 0`` and
``|v| = 1``. The sign is chosen so that the motion from the first to the last measurement is
``Exp(theta * xi) T_0`` with ``theta > 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from .errors import InputError
from .trajectory import Trajectory

#: Two-pose rule: prismatic when the rotation angle (rad) is below this times the translation (m).
TWO_POSE_PRISMATIC_RATIO_PER_M = 0.01
#: Parameter counts used by the BIC: a 3-D line has 4 (2 for the direction, 2 for the point on
#: the plane through the origin perpendicular to it); a 3-D circle has 6 (centre 3, normal 2,
#: radius 1). The per-point positions along the model are latent and not counted, as in Sturm et al.
LINE_PARAMETERS = 4
CIRCLE_PARAMETERS = 6
#: Circle radii are clamped to this times the points' RMS spread (collinear or nearly so data).
_MAX_RADIUS_RATIO = 1e6


@dataclass(frozen=True, eq=False)
class BaselineEstimate:
    """A joint estimate from a baseline.

    Attributes:
        joint_type: "revolute" or "prismatic".
        twist_world: (6,) normalised spatial twist ``[omega, v]`` in the world frame.
        axis_direction: (3,) unit direction (``omega`` for revolute, ``v`` for prismatic).
        axis_point: (3,) the point on the axis closest to the first position; None if prismatic.
        type_probabilities: {"revolute": p, "prismatic": 1 - p} where the method gives them
            (Sturm: BIC weights), else None.
        bic: {"revolute": BIC, "prismatic": BIC} for the Sturm baseline, else None.
    """

    joint_type: str
    twist_world: np.ndarray
    axis_direction: np.ndarray
    axis_point: np.ndarray | None
    type_probabilities: dict[str, float] | None = None
    bic: dict[str, float] | None = None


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


# ----------------------------------------------------------------------------------------------
# Helpers
# ----------------------------------------------------------------------------------------------


def _as_points(points, source: str | None = None) -> np.ndarray:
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


def _plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
    u = np.where(on_axis[:, None], _plane_basis(normal)[0], radial / safe_rho)
    return h, rho - radius, u


def _circle_angles(pts, centre, normal) -> np.ndarray:
    """Unwrapped angles of ``pts`` about ``normal`` through ``centre``, relative to the first."""
    e1, e2 = _plane_basis(normal)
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


# ----------------------------------------------------------------------------------------------
# Model fits
# ----------------------------------------------------------------------------------------------


def fit_line(points) -> LineFit:
    """Least-squares 3-D line (total least squares / PCA).

    The line passes through the centroid ``m`` along the first right singular vector ``d`` of the
    centred points (the direction of largest variance), which minimises the sum of squared
    perpendicular distances. ``d`` is signed so that ``(x_last - x_0) . d >= 0``.
    ``residuals = (x - m) - ((x - m) . d) d``.
    """
    pts = _as_points(points)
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
    e1, e2 = _plane_basis(normal)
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


def _tangent_form_error(q: np.ndarray, kappa: float, derivatives: bool = True):
    """Signed in-plane circle error ``e`` (and ``de/ds, de/dw, de/dkappa``), Karimaki form.

    Local coordinates ``q = (s, w, h)`` are taken in a frame ``[t, m, n]`` at a point ``p`` of
    the circle: tangent ``t``, ``m = n x t`` towards the centre ``p + m / kappa``, normal ``n``.
    ``rho - R = (kappa (s^2 + w^2) - 2 w) / (1 + sqrt(kappa^2 s^2 + (1 - kappa w)^2))`` (up to
    sign when ``kappa < 0``), which is smooth through ``kappa = 0``, where it is the line's
    ``-w``.
    """
    s, w = q[:, 0], q[:, 1]
    r2 = s * s + w * w
    root = np.maximum(np.sqrt((kappa * s) ** 2 + (1.0 - kappa * w) ** 2), 1e-12)
    den = 1.0 + root
    e = (kappa * r2 - 2.0 * w) / den
    if not derivatives:
        return e
    ratio = e / (root * den)
    de_ds = 2.0 * kappa * s / den - ratio * kappa * kappa * s
    de_dw = (2.0 * kappa * w - 2.0) / den + ratio * kappa * (1.0 - kappa * w)
    de_dk = r2 / den - ratio * (kappa * s * s - w * (1.0 - kappa * w))
    return e, de_ds, de_dw, de_dk


def _circle_system(pts, p, frame, kappa, jacobian: bool = True):
    """Residuals ``[h; e]`` (2N) and, if asked, their Jacobian (2N, 6) in the local chart.

    Chart ``[dw, dh, phi (3), dkappa]``: ``p <- p + dw m + dh n``, ``frame <- frame Exp(phi)``,
    ``kappa <- kappa + dkappa``; so ``dq/d(dw) = -e_y``, ``dq/d(dh) = -e_z``, ``dq/dphi = [q]_x``
    (``q = frame^T (x - p)`` and ``Exp(phi)^T q ~ q + q x phi``).
    """
    q = (pts - p) @ frame
    n = q.shape[0]
    if not jacobian:
        e = _tangent_form_error(q, kappa, derivatives=False)
        return np.concatenate([q[:, 2], e]), None, None
    s, w, h = q[:, 0], q[:, 1], q[:, 2]
    e, de_ds, de_dw, de_dk = _tangent_form_error(q, kappa)
    jac = np.zeros((2 * n, 6))
    jac[:n, 1], jac[:n, 2], jac[:n, 3] = -1.0, -w, s
    jac[n:, 0], jac[n:, 2], jac[n:, 3] = -de_dw, de_dw * h, -de_ds * h
    jac[n:, 4], jac[n:, 5] = de_ds * w - de_dw * s, de_dk
    return np.concatenate([h, e]), jac, _rotation_curvature(q, e, de_ds, de_dw)


def _rotation_curvature(q, e, de_ds, de_dw) -> np.ndarray:
    """The rotation part of ``sum_i r_i Hess(r_i)`` that Gauss-Newton drops (6 x 6).

    With ``c_i = (e de/ds, e de/dw, h)`` (residual times ``d r / d q``) and
    ``d^2 q_k / dphi_a dphi_b = (delta_ka q_b + delta_kb q_a) / 2 - q_k delta_ab``, the
    ``phi``-block is ``(C + C^T) / 2 - tr(C) I`` for ``C = sum_i c_i q_i^T``; the translation
    rows get ``-(e_y x e_a) . sum c`` and ``-(e_z x e_a) . sum c``. For a noisy line this exactly
    cancels ``J^T J`` along the rotation about the line (a gauge), which Gauss-Newton misses.
    """
    c = np.column_stack([e * de_ds, e * de_dw, q[:, 2]])
    cq = c.T @ q
    out = np.zeros((6, 6))
    out[2:5, 2:5] = 0.5 * (cq + cq.T) - np.trace(cq) * np.eye(3)
    c_sum = c.sum(axis=0)
    for row, axis in ((0, 1), (1, 2)):
        mixed = -np.cross(np.eye(3)[axis], np.eye(3)) @ c_sum
        out[row, 2:5] = out[2:5, row] = mixed
    return out


def _so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rodrigues' formula ``Exp(phi) = I + sin(a) K + (1 - cos(a)) K^2``, ``K = [phi / a]_x``."""
    angle = float(np.linalg.norm(phi))
    if angle < 1e-15:
        return np.eye(3)
    kx, ky, kz = phi / angle
    k = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def _circle_trial(pts, state, step):
    """Apply ``step`` in the chart of :func:`_circle_system` to ``state = (p, frame, kappa)``;
    return the new state and its cost (``inf`` if not finite)."""
    p, frame, kappa = state
    new = (p + step[0] * frame[:, 1] + step[1] * frame[:, 2], frame @ _so3_exp(step[2:5]),
           kappa + step[5])
    r, _, _ = _circle_system(pts, *new, jacobian=False)
    cost = float(r @ r)
    return new, (cost if np.isfinite(cost) else np.inf)


def _newton_step(damped_jtj, curvature, gradient) -> np.ndarray:
    """Solve ``(J^T J + damping + S) step = -J^T r``, dropping ``S`` if that is not positive."""
    try:
        chol = np.linalg.cholesky(damped_jtj + curvature)
    except np.linalg.LinAlgError:
        return np.linalg.solve(damped_jtj, -gradient)
    return -np.linalg.solve(chol.T, np.linalg.solve(chol, gradient))


def _refine_circle(pts, p, frame, kappa, iterations: int = 20):
    """Geometric circle fit by Levenberg-Marquardt: minimise ``sum_i h_i^2 + e_i^2``.

    ``h_i`` is the height of point ``i`` above the circle's plane and ``e_i`` its in-plane
    distance to the circle, so ``h_i^2 + e_i^2`` is its squared distance to the circle. The
    6 parameters (chart of :func:`_circle_system`) are the circle's 3 (centre) + 2 (normal) + 1
    (radius) degrees of freedom; sliding ``p`` along the circle is a gauge and is left out.
    Near a line, rotating the plane about the tangent is almost a gauge: with noisy points
    ``J^T J`` overstates the curvature there and Gauss-Newton steps come out far too short, so
    the rotation part of the dropped second-order term is added back (:func:`_rotation_curvature`,
    when that keeps the system positive definite) and an accepted step is extended by doubling
    while the cost keeps falling. Stops when an accepted step lowers the cost by less than
    ``1e-4 cost / N`` (about ``1e-4 sigma^2``: statistically nothing) or when the step, in units
    of the points' RMS spread, is below ``1e-13``. Returns ``(cost, p, frame, kappa)``.
    """
    scale = float(np.sqrt(np.mean(np.sum((pts - pts.mean(axis=0)) ** 2, axis=1))))
    unit = np.array([1.0 / scale, 1.0 / scale, 1.0, 1.0, 1.0, scale])
    state, lam = (p, frame, kappa), 1e-3
    r, jac, curv = _circle_system(pts, *state)
    cost = float(r @ r)
    for _ in range(iterations):
        jtj = jac.T @ jac
        damping = np.diag(lam * np.diag(jtj) + 1e-12 * (np.trace(jtj) / 6.0 + 1e-30))
        step = _newton_step(jtj + damping, curv, jac.T @ r)
        tiny_step = np.max(np.abs(step * unit)) < 1e-13
        best = _circle_trial(pts, state, step)
        if best[1] >= cost:
            lam *= 10.0
            if tiny_step or lam > 1e12:
                break
            continue
        for alpha in (2.0, 4.0, 8.0, 16.0, 32.0, 64.0):
            trial = _circle_trial(pts, state, alpha * step)
            if trial[1] >= best[1]:
                break
            best = trial
        converged = tiny_step or cost - best[1] <= 1e-4 * cost / pts.shape[0]
        state, cost = best
        r, jac, curv = _circle_system(pts, *state)
        lam = max(lam / 10.0, 1e-12)
        if converged:
            break
    return (cost, *state)


def _kasa_start(pts, centroid, normal):
    """The Kasa circle as a start ``(p, frame, kappa)`` for :func:`_refine_circle`, or None.

    ``p`` is the circle point nearest the centroid, ``m`` points from it to the centre.
    """
    kasa = _kasa_circle(pts, centroid, normal)
    if kasa is None:
        return None
    centre, radius = kasa
    radial = (centroid - centre) - ((centroid - centre) @ normal) * normal
    norm = np.linalg.norm(radial)
    u = radial / norm if norm > 1e-12 * radius else _plane_basis(normal)[0]
    return centre + radius * u, np.column_stack([np.cross(-u, normal), -u, normal]), 1.0 / radius


def fit_circle(points) -> CircleFit:
    """Fit a circle in 3-D: PCA plane, Kasa circle in that plane, geometric refinement.

    1. Plane through the centroid; normal = the right singular vector of the smallest singular
       value of the centred points.
    2. Kasa algebraic fit in that plane (:func:`_kasa_circle`).
    3. Levenberg-Marquardt on the geometric distance over centre, normal and radius (in the
       curvature form of :func:`_refine_circle`) from the Kasa circle, if that fits better
       than the PCA line (near-straight data can give a wild Kasa circle). Unless that leaves less
       than half the PCA line's squared error (a clearly curved arc), it is also run from the
       PCA line as a circle of zero curvature, and the lower cost wins -- so the circle never
       fits worse than the line.

    The curvature is clamped to ``>= 1 / (1e6 x RMS spread)``: collinear points give a finite
    circle of that enormous radius, which is practically the line, so the BIC then prefers the
    line. The normal is signed so the angle from the first to the last point is positive.
    """
    pts = _as_points(points)
    centroid, s, vt = _principal_axes(pts)
    max_radius = _MAX_RADIUS_RATIO * max(float(s[0]) / np.sqrt(pts.shape[0]), 1e-9)
    line_cost = float(s[1] ** 2 + s[2] ** 2)
    start = _kasa_start(pts, centroid, vt[2])
    if start is not None and _circle_trial(pts, start, np.zeros(6))[1] >= line_cost:
        start = None
    fits = [] if start is None else [_refine_circle(pts, *start)]
    if not fits or fits[0][0] > 0.5 * line_cost:
        line_frame = np.column_stack([vt[0], np.cross(vt[2], vt[0]), vt[2]])
        fits.append(_refine_circle(pts, centroid, line_frame, 0.0))
    _, p, frame, kappa = min(fits, key=lambda fit: fit[0])
    kappa = float(np.copysign(max(abs(kappa), 1.0 / max_radius), kappa))
    return _make_circle_fit(pts, p + frame[:, 1] / kappa, frame[:, 2].copy(), 1.0 / abs(kappa))


# ----------------------------------------------------------------------------------------------
# Model selection
# ----------------------------------------------------------------------------------------------


def gaussian_log_likelihood(residuals, sigma_position_m: float) -> float:
    """``log L = -|r|^2 / (2 sigma^2) - (n / 2) log(2 pi sigma^2)``, ``n`` = number of scalars.

    Each coordinate of each (N, 3) position residual is taken as independent ``N(0, sigma^2)``.
    """
    r = np.asarray(residuals, dtype=float).ravel()
    s2 = float(sigma_position_m) ** 2
    return float(-0.5 * (r @ r) / s2 - 0.5 * r.size * np.log(2.0 * np.pi * s2))


def bic_scores(line: LineFit, circle: CircleFit, sigma_position_m: float) -> dict[str, float]:
    """``BIC = -2 log L + k log n`` per model, with ``n = 3 N`` scalar observations.

    ``k = 4`` for the line (prismatic) and ``k = 6`` for the circle (revolute); lower is better.
    """
    _check_sigma(sigma_position_m, "sigma_position_m")
    n = line.residuals.size
    return {
        "prismatic": -2.0 * gaussian_log_likelihood(line.residuals, sigma_position_m)
        + LINE_PARAMETERS * np.log(n),
        "revolute": -2.0 * gaussian_log_likelihood(circle.residuals, sigma_position_m)
        + CIRCLE_PARAMETERS * np.log(n),
    }


def bic_probabilities(bic: dict[str, float]) -> dict[str, float]:
    """BIC weights: ``p_m = exp(-BIC_m / 2) / sum_j exp(-BIC_j / 2)`` (computed stably)."""
    best = min(bic.values())
    w = {m: float(np.exp(-0.5 * (b - best))) for m, b in bic.items()}
    total = sum(w.values())
    return {m: v / total for m, v in w.items()}


def _check_sigma(value, name: str) -> None:
    if not (np.isfinite(value) and value > 0.0):
        raise InputError(f"{name} must be a positive finite number, got {value!r}")


# ----------------------------------------------------------------------------------------------
# Estimators
# ----------------------------------------------------------------------------------------------


def _revolute_estimate(direction, point, first_position, **extra) -> BaselineEstimate:
    """Zero-pitch revolute estimate about the line ``point + s * direction`` (direction unit)."""
    a = direction / np.linalg.norm(direction)
    closest = point + a * (a @ (first_position - point))
    twist = np.concatenate([a, -np.cross(a, closest)])
    return BaselineEstimate("revolute", twist, a, closest, **extra)


def _prismatic_estimate(direction, **extra) -> BaselineEstimate:
    d = direction / np.linalg.norm(direction)
    return BaselineEstimate("prismatic", np.concatenate([np.zeros(3), d]), d, None, **extra)


def two_pose_estimate(trajectory: Trajectory) -> BaselineEstimate:
    """The two-pose shortcut: the screw of ``T_0^-1 T_last``, in the world frame.

    ``xi_body = Log(T_0^-1 T_last) = [w, v]`` and ``xi_world = Ad_{T_0} xi_body`` (so that
    ``T_last = Exp(xi_world) T_0``). Rule: **prismatic** if the rotation angle
    ``|w| < 0.01 * |v| / (1 m)``, else **revolute**.

    * Revolute: ``a = w_world / |w|``, ``v' = v_world / |w| = -a x p + pitch a``; the point
      ``p = a x v'`` is on the screw axis (the pitch part drops out of the cross product), and the
      zero-pitch twist about that line is ``[a, -a x p]`` (``v'`` minus its part along ``a``).
    * Prismatic: the direction of ``x_last - x_0`` (``= R_0 * translation(T_0^-1 T_last)``).

    ``theta = |w|`` (or the translation length) is positive by construction. Requires orientations.
    """
    if not trajectory.has_orientation:
        raise InputError("two_pose_estimate needs orientations; this trajectory has positions only",
                         source=trajectory.source)
    if len(trajectory) < 2:
        raise InputError(f"need at least 2 poses, got {len(trajectory)}", source=trajectory.source)
    t0, t_last = trajectory.pose(0), trajectory.pose(len(trajectory) - 1)
    xi_body = np.asarray(gtsam.Pose3.Logmap(t0.between(t_last)), dtype=float)
    angle, trans = np.linalg.norm(xi_body[:3]), np.linalg.norm(xi_body[3:])
    if angle <= 1e-12 and trans <= 1e-12:
        raise InputError("first and last poses are equal: there is no motion",
                         source=trajectory.source)
    p0 = np.asarray(trajectory.positions_world[0], dtype=float)
    if angle < TWO_POSE_PRISMATIC_RATIO_PER_M * trans:
        return _prismatic_estimate(trajectory.positions_world[-1] - p0)
    xi_world = t0.AdjointMap() @ xi_body
    a, v = xi_world[:3] / angle, xi_world[3:] / angle
    return _revolute_estimate(a, np.cross(a, v), p0)


def sturm_estimate(trajectory: Trajectory, sigma_position_m: float,
                   sigma_rotation_rad: float | None = None) -> BaselineEstimate:
    """Sturm-style model selection between a line and a circle fitted to the positions.

    Fits :func:`fit_line` and :func:`fit_circle`, scores them with :func:`bic_scores` (Gaussian
    position noise ``sigma_position_m`` per coordinate; ``k`` = 4 and 6, ``n = 3 N``), and returns
    the model with the lower BIC, with ``type_probabilities`` from the BIC weights.

    Revolute: axis direction = the circle normal (signed so that the swept angle is positive),
    axis point = the point of the axis line closest to the first position. Prismatic: the line
    direction (signed so the last point is ahead of the first).

    ``sigma_rotation_rad`` is accepted for signature parity with the factor-graph estimator and
    validated, but not used: like the original method, this baseline uses positions only.
    """
    _check_sigma(sigma_position_m, "sigma_position_m")
    if sigma_rotation_rad is not None:
        _check_sigma(sigma_rotation_rad, "sigma_rotation_rad")
    pts = _as_points(trajectory.positions_world, source=trajectory.source)
    line, circle = fit_line(pts), fit_circle(pts)
    bic = bic_scores(line, circle, sigma_position_m)
    probs = bic_probabilities(bic)
    extra = {"type_probabilities": probs, "bic": bic}
    if bic["revolute"] < bic["prismatic"]:
        return _revolute_estimate(circle.normal, circle.centre, pts[0], **extra)
    return _prismatic_estimate(line.direction, **extra)
