"""Flow as the velocity field of a rigid body, ``f(p) = omega x p + v``, and the re-weighted least squares on it.

A twist ``x = [omega; v]`` (6,) gives every point the velocity ``omega x p + v = [-[p]x  I] x``, linear in
``x``; a revolute joint (pitch 0) is the same field written ``omega x (p - q)``, whose Jacobian in
``omega`` and the axis point's two free coordinates is :func:`revolute_jacobian`. Residuals are per-point
3-vectors; the weighted solves and the Huber weights treat each point's three components together, so a
point is down-weighted as a whole. Both the linear screw fit and the covariance of every fit use these.
"""

from __future__ import annotations

import numpy as np

from screwgraph.screw import skew


def rigid_velocities(x: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``omega x p + v`` for each row ``p``."""
    return np.cross(x[:3], points) + x[3:]


def huber_weights(residual: np.ndarray, cfg) -> tuple[np.ndarray, float]:
    """Huber weights of per-point residual vectors, and the robust residual scale they use."""
    r = np.linalg.norm(residual, axis=1)
    scale = max(float(np.median(r)) / 1.54, 1e-12)  # the median of a 3-D Gaussian's norm is 1.54 sigma
    return np.minimum(1.0, cfg.huber_k * scale / np.maximum(r, 1e-300)), scale


def rigid_design(points: np.ndarray) -> np.ndarray:
    """The ``(N, 3, 6)`` stack of ``[-[p]x  I]``: the flow of point ``p`` is ``A @ [omega; v]``."""
    A = np.zeros((len(points), 3, 6))
    A[:, :, :3] = -_skews(points)
    A[:, :, 3:] = np.eye(3)
    return A


def _skews(p: np.ndarray) -> np.ndarray:
    """The ``(N, 3, 3)`` stack of ``[p]x``."""
    out = np.zeros((len(p), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -p[:, 2], p[:, 1], -p[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = p[:, 2], -p[:, 1], p[:, 0]
    return out


def normal_matrix(A: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``sum_i w_i A_i^T A_i`` for an ``(N, 3, k)`` stack of ``A_i``."""
    flat = A.reshape(-1, A.shape[2])
    return (flat * np.repeat(w, 3)[:, None]).T @ flat


def solve_weighted(A: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``argmin_x sum_i w_i |b_i - A_i x|^2``."""
    flat = A.reshape(-1, A.shape[2])
    rhs = (flat * np.repeat(w, 3)[:, None]).T @ b.reshape(-1)
    return np.linalg.lstsq(normal_matrix(A, w), rhs, rcond=None)[0]


def revolute_jacobian(points: np.ndarray, omega: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``d r_i / d(omega, y)`` of ``r_i = f_i - omega x (p_i - q)`` with ``q = q0 + E y``, and ``E``.

    ``d r / d omega = [p - q]x`` and ``d r / d y = [omega]x E``, where the columns of ``E`` (3, 2) are
    normal to ``omega``, so that ``q`` only moves off the axis.
    """
    E = np.linalg.svd(omega[None])[2][1:].T
    J = np.concatenate([_skews(points - q), np.broadcast_to(skew(omega) @ E, (len(points), 3, 2))], axis=2)
    return J, E
