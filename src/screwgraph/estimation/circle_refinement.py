"""Geometric refinement of a circle fit: Levenberg-Marquardt on each point's distance to the circle.

The circle is parameterised in tangent (Karimaki) form at one of its points, so that the curvature may pass
through zero: a straight line is a circle of curvature 0, and near-straight arcs stay well conditioned.
"""

from __future__ import annotations

import numpy as np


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


def circle_cost_after_step(pts, state, step):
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


def refine_circle(pts, p, frame, kappa, iterations: int = 20):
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
        best = circle_cost_after_step(pts, state, step)
        if best[1] >= cost:
            lam *= 10.0
            if tiny_step or lam > 1e12:
                break
            continue
        for alpha in (2.0, 4.0, 8.0, 16.0, 32.0, 64.0):
            trial = circle_cost_after_step(pts, state, alpha * step)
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
