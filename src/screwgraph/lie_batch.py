"""SE(3) and SO(3) maths over stacks: Exp, Log, adjoints and Jacobians of N twists in one numpy call.

The same maps as GTSAM's ``Pose3.Expmap``, ``Pose3.Logmap``, ``Pose3.AdjointMap``, ``ExpmapDerivative`` (the
right Jacobian ``Jr``) and ``LogmapDerivative`` (``Jr^-1``), in GTSAM's twist order ``[omega, v]``, for arrays
whose first axis runs over measurements. The estimator's factors use them to evaluate every measurement of a
graph in one Python call instead of one call each (issue 12). A pose is a pair ``(R, t)`` of arrays of shape
``(N, 3, 3)`` and ``(N, 3)``.

Formulas (Barfoot, "State Estimation for Robotics", section 7.1; ``th = |omega|``):

* ``Exp(omega) = I + a W + b W^2`` with ``W = [omega]x``, ``a = sin th / th``, ``b = (1 - cos th) / th^2``;
* ``Jl(omega) = I + b W + c W^2`` with ``c = (th - sin th) / th^3``, ``Jr(omega) = Jl(-omega)``;
* ``Jl(omega)^-1 = I - W / 2 + d W^2`` with ``d = 1 / th^2 - (1 + cos th) / (2 th sin th)``;
* ``Exp([omega, v]) = (Exp(omega), Jl(omega) v)``; the SE(3) left Jacobian is ``[[Jl, 0], [Q, Jl]]`` with
  Barfoot's ``Q(v, omega)``, and the right one ``Jr(xi) = Jl(-xi)``.

Coefficients whose closed form cancels switch to their Taylor series below ``SMALL_ANGLE``; the series are
kept to the term whose size there is below 1e-15. Rotations within
``NEAR_PI_COS`` of a half turn are handed to GTSAM's ``Rot3.Logmap`` one by one: there the axis must come
from the symmetric part of R, and such residuals are rare in a fit.
"""

from __future__ import annotations

import gtsam
import numpy as np

#: Below this angle (rad) the coefficients that cancel use their Taylor series.
SMALL_ANGLE = 0.1
#: Below this angle (rad) every coefficient does (``th^2`` may underflow).
TINY_ANGLE = 1e-8
#: ``cos th`` below which the SO(3) Log is taken by GTSAM, element by element.
NEAR_PI_COS = -0.999


def norm(x: np.ndarray) -> np.ndarray:
    """The Euclidean norms along the last axis (``np.linalg.norm(x, axis=-1)``, at a fraction of its overhead)."""
    return np.sqrt(np.einsum("...i,...i->...", x, x))


def skew(w: np.ndarray) -> np.ndarray:
    """``(N, 3) -> (N, 3, 3)``: the matrices ``[w]x``."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], -w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -w[..., 1], w[..., 0]
    return out


#: Taylor series in ``th^2`` (Horner order) of the coefficients that cancel in closed form.
_SERIES = {
    "c": (1.0 / 6.0, -1.0 / 120.0, 1.0 / 5040.0, -1.0 / 362880.0),
    "c2": (1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0, -1.0 / 3628800.0),
    "c3": (1.0 / 120.0, -1.0 / 2520.0, 1.0 / 120960.0, -1.0 / 9979200.0),
    "d": (1.0 / 12.0, 1.0 / 720.0, 1.0 / 30240.0, 1.0 / 1209600.0),
}


def _closed(name: str, t, s, co):
    if name == "c":
        return (t - s) / t**3
    if name == "c2":
        return (t * t + 2.0 * co - 2.0) / (2.0 * t**4)
    if name == "c3":
        return (2.0 * t - 3.0 * s + t * co) / (2.0 * t**5)
    return 1.0 / (t * t) - (1.0 + co) / (2.0 * t * s)


def _coefficients(th: np.ndarray, names: str = "a b c c2 c3 d"):
    """The coefficients ``names`` (of ``a, b, c, c2, c3, d``) for each angle (module docstring).

    ``a`` and ``b`` are computed without cancellation (``b = 2 sin^2(th/2) / th^2``) down to ``TINY_ANGLE``;
    ``c``, ``c2``, ``c3`` and ``d`` subtract nearly equal terms, whose rounding error grows like
    ``1 / th^2`` to ``1 / th^4``, so below ``SMALL_ANGLE`` they come from their series to ``th^6`` (the next
    terms are below 1e-15 there). A stack whose angles all lie on one side evaluates only that side.
    """
    small = th < SMALL_ANGLE
    n_small = int(np.count_nonzero(small))
    mixed = 0 < n_small < small.size
    t2 = th * th
    if n_small < small.size:
        ts = np.where(small, 1.0, th) if mixed else th
        s, co = np.sin(ts), np.cos(ts)
    out = []
    for name in names.split():
        if name in ("a", "b"):
            out.append(_sin_coefficient(name, th, t2))
            continue
        if n_small:
            p0, p1, p2, p3 = _SERIES[name]
            series = p0 + t2 * (p1 + t2 * (p2 + t2 * p3))
        if n_small == small.size:
            out.append(series)
        elif not mixed:
            out.append(_closed(name, ts, s, co))
        else:
            out.append(np.where(small, series, _closed(name, ts, s, co)))
    return out


def _sin_coefficient(name: str, th, t2):
    """``a = sin th / th`` or ``b = 2 sin^2(th/2) / th^2``, with their limits below ``TINY_ANGLE``."""
    tiny = th < TINY_ANGLE
    any_tiny = bool(np.any(tiny))
    t = np.where(tiny, 1.0, th) if any_tiny else th
    if name == "a":
        value = np.sin(t) / t
        return np.where(tiny, 1.0 - t2 / 6.0, value) if any_tiny else value
    value = 2.0 * (np.sin(0.5 * t) / t) ** 2
    return np.where(tiny, 0.5 - t2 / 24.0, value) if any_tiny else value


def _poly(W: np.ndarray, first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """``I + first W + second W^2`` for stacks of skew matrices ``W``."""
    return np.eye(3) + first[..., None, None] * W + second[..., None, None] * (W @ W)


def so3_exp(w: np.ndarray) -> np.ndarray:
    """``(N, 3) -> (N, 3, 3)``: rotation matrices ``Exp(w)``."""
    w = np.asarray(w, dtype=float)
    a, b = _coefficients(norm(w), "a b")
    return _poly(skew(w), a, b)


def so3_left_jacobian(w: np.ndarray) -> np.ndarray:
    """``Jl(w)``; GTSAM's ``Rot3.ExpmapDerivative(w)`` is ``Jr(w) = Jl(-w)``."""
    w = np.asarray(w, dtype=float)
    b, c = _coefficients(norm(w), "b c")
    return _poly(skew(w), b, c)


def so3_left_jacobian_inverse(w: np.ndarray) -> np.ndarray:
    """``Jl(w)^-1``."""
    w = np.asarray(w, dtype=float)
    (d,) = _coefficients(norm(w), "d")
    return _poly(skew(w), np.full(d.shape, -0.5), d)


def so3_log(R: np.ndarray) -> np.ndarray:
    """``(N, 3, 3) -> (N, 3)``: ``Log(R)``, the rotation vector of angle in ``[0, pi]``."""
    R = np.asarray(R, dtype=float)
    cos_th = np.clip(0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0), -1.0, 1.0)
    axis2 = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    sin_th = 0.5 * norm(axis2)
    th = np.arctan2(sin_th, cos_th)
    small = th < TINY_ANGLE  # th / sin th has no cancellation above
    s = np.where(small, 1.0, sin_th)
    scale = np.where(small, 0.5 + th * th / 12.0 + 7.0 * th**4 / 720.0, 0.5 * th / s)
    w = scale[..., None] * axis2
    for i in np.flatnonzero(cos_th < NEAR_PI_COS):
        w[i] = gtsam.Rot3.Logmap(gtsam.Rot3(R[i]))
    return w


def se3_exp(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 6) -> (R, t)``: the poses ``Exp(xi)`` (GTSAM's ``Pose3.Expmap``)."""
    xi = np.asarray(xi, dtype=float)
    w, v = xi[..., :3], xi[..., 3:]
    a, b, c = _coefficients(norm(w), "a b c")
    W = skew(w)
    R = _poly(W, a, b)
    t = np.einsum("...ij,...j->...i", _poly(W, b, c), v)
    return R, t


def se3_log(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``(R, t) -> (N, 6)``: ``Log`` of the poses (GTSAM's ``Pose3.Logmap``)."""
    w = so3_log(R)
    v = np.einsum("...ij,...j->...i", so3_left_jacobian_inverse(w), np.asarray(t, dtype=float))
    return np.concatenate([w, v], axis=-1)


def se3_compose(R1, t1, R2, t2) -> tuple[np.ndarray, np.ndarray]:
    """``T1 T2`` for stacks (either side may be a single pose, broadcast)."""
    return np.asarray(R1) @ np.asarray(R2), np.einsum("...ij,...j->...i", R1, t2) + t1


def se3_inverse(R, t) -> tuple[np.ndarray, np.ndarray]:
    """``T^-1`` for stacks."""
    Rt = np.swapaxes(np.asarray(R), -1, -2)
    return Rt, -np.einsum("...ij,...j->...i", Rt, t)


def _blocks(diagonal: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """The ``(N, 6, 6)`` matrices ``[[diagonal, 0], [lower, diagonal]]`` (adjoints and SE(3) Jacobians)."""
    out = np.zeros(diagonal.shape[:-2] + (6, 6))
    out[..., :3, :3] = diagonal
    out[..., 3:, 3:] = diagonal
    out[..., 3:, :3] = lower
    return out


def se3_adjoint(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``Ad(T) = [[R, 0], [t^ R, R]]`` (GTSAM's ``Pose3.AdjointMap``), ``(N, 6, 6)``."""
    R = np.asarray(R, dtype=float)
    return _blocks(R, skew(t) @ R)


def _q_matrix(xi: np.ndarray) -> np.ndarray:
    """Barfoot's ``Q(v, omega)``, the lower-left block of the SE(3) left Jacobian."""
    c, c2, c3 = _coefficients(norm(xi[..., :3]), "c c2 c3")
    return _q_from(skew(xi[..., :3]), skew(xi[..., 3:]), c, c2, c3)


def se3_left_jacobian(xi: np.ndarray) -> np.ndarray:
    """The SE(3) left Jacobian ``Jl(xi)``, ``(N, 6, 6)``."""
    xi = np.asarray(xi, dtype=float)
    return _blocks(so3_left_jacobian(xi[..., :3]), _q_matrix(xi))


def se3_right_jacobian(xi: np.ndarray) -> np.ndarray:
    """``Jr(xi) = Jl(-xi)``: GTSAM's ``Pose3.ExpmapDerivative``."""
    return se3_left_jacobian(-np.asarray(xi, dtype=float))


def se3_right_jacobian_inverse(xi: np.ndarray) -> np.ndarray:
    """``Jr(xi)^-1``: GTSAM's ``Pose3.LogmapDerivative`` (at the twist ``xi = Log(T)``)."""
    xi = np.asarray(xi, dtype=float)
    c, c2, c3, d = _coefficients(norm(xi[..., :3]), "c c2 c3 d")
    return _right_jacobian_inverse(skew(xi[..., :3]), skew(xi[..., 3:]), c, c2, c3, d)


def _right_jacobian_inverse(W, V, c, c2, c3, d) -> np.ndarray:
    """``Jr^-1 = Jl(-xi)^-1 = [[A, 0], [-A Q(-v, -omega) A, A]]`` with ``A = I + W / 2 + d W^2``."""
    A = _poly(W, np.full(d.shape, 0.5), d)
    return _blocks(A, -A @ _q_from(-W, -V, c, c2, c3) @ A)


def rotations_from_quaternions_xyzw(q: np.ndarray) -> np.ndarray:
    """``(N, 4)`` unit quaternions, scalar last, as ``(N, 3, 3)`` rotation matrices (renormalised first)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def _q_from(W, V, c, c2, c3):
    """Barfoot's Q from the skew matrices of omega and v and the coefficients of ``_coefficients``."""
    WV, VW = W @ V, V @ W
    WVW = WV @ W
    WW = W @ W
    e = lambda k: k[..., None, None]  # noqa: E731
    return 0.5 * V + e(c) * (WV + VW + WVW) + e(c2) * (WW @ V + V @ WW - 3.0 * WVW) + e(c3) * (WVW @ W + W @ WVW)


def se3_log_and_right_jacobian_inverse(R: np.ndarray, t: np.ndarray):
    """``(Log(R, t), Jr^-1)`` at that twist in one pass."""
    w = so3_log(R)
    c, c2, c3, d = _coefficients(norm(w), "c c2 c3 d")
    W = skew(w)
    v = np.einsum("...ij,...j->...i", _poly(W, np.full(d.shape, -0.5), d), np.asarray(t, dtype=float))
    return np.concatenate([w, v], axis=-1), _right_jacobian_inverse(W, skew(v), c, c2, c3, d)
