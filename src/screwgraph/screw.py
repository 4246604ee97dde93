"""Screw maths: twists, their exponential and logarithm, and joint <-> screw parameters.

Conventions (used everywhere in screwgraph):

* A twist is a 6-vector ``xi = [omega, v]``, rotational part first: GTSAM's ``Pose3`` tangent order.
  This module is the only place that converts to another order (:func:`twist_to_v_omega`).
* A *spatial* twist ``xi_world`` moves poses expressed in the world frame by left multiplication,
  ``T_world_part(theta) = Exp(xi_world * theta) * T_world_part(0)``; a *body* twist ``xi_ref`` in a
  reference frame moves them by right multiplication, ``T_world_part(theta) = T_world_ref *
  Exp(xi_ref * theta)``. The two are related by the adjoint, ``xi_world = Ad(T_world_ref) xi_ref``
  (:func:`transform_twist`).
* Screw parameters follow pytransform3d: a point on the axis ``q``, a unit direction ``s`` and a pitch
  ``h`` (metres per radian; infinite for a prismatic joint, whose axis has no point).

Normalisation: revolute twists have ``|omega| = 1`` (so theta is in radians), prismatic twists have
``omega = 0, |v| = 1`` (theta in metres).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import gtsam
import numpy as np

from screwgraph import lie_batch

#: Below this ``|omega|`` (after normalising the whole twist to unit norm) the paper calls a joint
#: prismatic.
PAPER_PRISMATIC_OMEGA_THRESHOLD = 0.01


class JointType(str, enum.Enum):
    """The kind of joint that connects the moving part to the static one.

    ``SCREW`` is the general (helical) joint, the paper's unconstrained twist: the estimator fits it under the
    paper's type rule and then reports it as revolute or prismatic by the size of ``omega``.
    """

    REVOLUTE = "revolute"
    PRISMATIC = "prismatic"
    RIGID = "rigid"
    SCREW = "screw"


@dataclass(frozen=True)
class ScrewParameters:
    """A screw axis: direction, a point on it (None if prismatic) and the pitch (inf if prismatic)."""

    axis_direction: np.ndarray
    axis_point: np.ndarray | None
    pitch: float

    @property
    def joint_type(self) -> JointType:
        return JointType.PRISMATIC if np.isinf(self.pitch) else JointType.REVOLUTE


def skew(w) -> np.ndarray:
    """The 3x3 matrix ``[w]x`` with ``[w]x @ u == cross(w, u)``."""
    wx, wy, wz = np.asarray(w, dtype=float)
    return np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])


def hat(xi) -> np.ndarray:
    """The 4x4 Lie-algebra matrix of the twist ``xi = [omega, v]``."""
    xi = np.asarray(xi, dtype=float)
    out = np.zeros((4, 4))
    out[:3, :3] = skew(xi[:3])
    out[:3, 3] = xi[3:]
    return out


def vee(xi_hat) -> np.ndarray:
    """Inverse of :func:`hat`: the twist ``[omega, v]`` of a 4x4 Lie-algebra matrix."""
    m = np.asarray(xi_hat, dtype=float)
    return np.array([m[2, 1], m[0, 2], m[1, 0], m[0, 3], m[1, 3], m[2, 3]])


def exp_twist(xi, theta: float = 1.0) -> gtsam.Pose3:
    """``Exp(xi * theta)``, the pose reached by moving along the twist ``xi`` for ``theta``."""
    return gtsam.Pose3.Expmap(np.asarray(xi, dtype=float) * float(theta))


def log_pose(T: gtsam.Pose3) -> np.ndarray:
    """``Log(T)``, the twist ``[omega, v]`` with ``Exp(Log(T)) == T``; ``|omega| <= pi``.

    GTSAM's Log just past a half turn loses digits (``Exp(Log(T))`` off by up to 2.4e-7 in 20000 draws within
    0.03 rad past pi, with |v| up to 17): Newton steps on ``Exp(xi) = T``, ``xi += Jr^-1(xi) Log(Exp(xi)^-1 T)``,
    restore them (a step is taken only where the error is above 1e-14).
    """
    xi = np.asarray(gtsam.Pose3.Logmap(T), dtype=float)
    for _ in range(LOG_NEWTON_STEPS):
        error = np.asarray(gtsam.Pose3.Logmap(gtsam.Pose3.Expmap(xi).between(T)), dtype=float)
        if np.max(np.abs(error)) < 1e-14:
            break
        xi = xi + lie_batch.se3_right_jacobian_inverse(xi[None])[0] @ error
    return xi


#: Newton steps of ``log_pose`` at most (one suffices in every case measured; the second is a margin).
LOG_NEWTON_STEPS = 2


def transform_twist(T_a_b: gtsam.Pose3, xi_b) -> np.ndarray:
    """The twist ``xi_b`` (expressed in frame b) expressed in frame a: ``Ad(T_a_b) @ xi_b``."""
    return T_a_b.AdjointMap() @ np.asarray(xi_b, dtype=float)


def twist_to_v_omega(xi) -> np.ndarray:
    """Reorder ``[omega, v]`` (GTSAM) into ``[v, omega]`` (the paper's and many robotics texts')."""
    xi = np.asarray(xi, dtype=float)
    return np.concatenate([xi[3:], xi[:3]])


def point_velocity(xi, p) -> np.ndarray:
    """Linear velocity of the point ``p`` moving with the spatial twist ``xi``: ``v + omega x p``."""
    xi = np.asarray(xi, dtype=float)
    return xi[3:] + np.cross(xi[:3], np.asarray(p, dtype=float))


def screw_parameters_from_twist(xi, omega_zero_tol: float = 1e-12) -> ScrewParameters:
    """Axis direction, a point on the axis (the one closest to the origin) and pitch of ``xi``.

    ``|omega| <= omega_zero_tol * |v|`` is a pure translation (prismatic, infinite pitch).
    Raises ValueError for the zero twist, which has no axis.
    """
    xi = np.asarray(xi, dtype=float)
    omega, v = xi[:3], xi[3:]
    n_omega, n_v = np.linalg.norm(omega), np.linalg.norm(v)
    if n_omega == 0.0 and n_v == 0.0:
        raise ValueError("the zero twist has no screw axis")
    if n_omega <= omega_zero_tol * n_v:
        return ScrewParameters(v / n_v, None, float("inf"))
    s = omega / n_omega
    q = np.cross(omega, v) / n_omega**2
    h = float(omega @ v) / n_omega**2
    return ScrewParameters(s, q, h)


def twist_from_screw_parameters(params: ScrewParameters) -> np.ndarray:
    """The normalised twist of a screw axis: ``[s, -s x q + h s]``, or ``[0, s]`` if prismatic."""
    s = np.asarray(params.axis_direction, dtype=float)
    s = s / np.linalg.norm(s)
    if params.axis_point is None or np.isinf(params.pitch):
        return np.concatenate([np.zeros(3), s])
    q = np.asarray(params.axis_point, dtype=float)
    return np.concatenate([s, -np.cross(s, q) + params.pitch * s])


def twist_from_joint(joint_type: JointType | str, axis_direction, axis_point=None) -> np.ndarray:
    """The normalised twist of a revolute joint (axis through ``axis_point``) or a prismatic one."""
    joint_type = JointType(joint_type)
    if joint_type is JointType.REVOLUTE:
        if axis_point is None:
            raise ValueError("a revolute joint needs a point on its axis")
        return twist_from_screw_parameters(ScrewParameters(np.asarray(axis_direction), np.asarray(axis_point), 0.0))
    if joint_type is JointType.PRISMATIC:
        return twist_from_screw_parameters(ScrewParameters(np.asarray(axis_direction), None, float("inf")))
    raise ValueError("a rigid joint has no twist")


def normalize_twist(xi, joint_type: JointType | str | None = None) -> tuple[np.ndarray, float]:
    """Scale ``xi`` to the project's normal form; returns ``(xi_normalised, scale)``.

    ``xi == scale * xi_normalised``. Revolute: ``|omega| = 1``; prismatic: ``omega = 0`` and
    ``|v| = 1`` (the rotational part is dropped). Without ``joint_type`` the type is read off the
    twist: prismatic only when omega is exactly zero.
    """
    xi = np.asarray(xi, dtype=float)
    if joint_type is None:
        joint_type = JointType.PRISMATIC if not np.any(xi[:3]) else JointType.REVOLUTE
    joint_type = JointType(joint_type)
    if joint_type is JointType.REVOLUTE:
        scale = float(np.linalg.norm(xi[:3]))
        if scale == 0.0:
            raise ValueError("a revolute twist needs a non-zero omega")
        return xi / scale, scale
    if joint_type is JointType.PRISMATIC:
        scale = float(np.linalg.norm(xi[3:]))
        if scale == 0.0:
            raise ValueError("a prismatic twist needs a non-zero v")
        return np.concatenate([np.zeros(3), xi[3:] / scale]), scale
    raise ValueError("a rigid joint has no twist")


def paper_joint_type(xi) -> JointType:
    """The paper's rule: normalise ``xi`` to unit norm; ``|omega| < 0.01`` means prismatic."""
    xi = np.asarray(xi, dtype=float)
    norm = np.linalg.norm(xi)
    if norm == 0.0:
        return JointType.RIGID
    omega_norm = np.linalg.norm(xi[:3]) / norm
    return JointType.PRISMATIC if omega_norm < PAPER_PRISMATIC_OMEGA_THRESHOLD else JointType.REVOLUTE


def closest_point_on_axis(params: ScrewParameters, p) -> np.ndarray | None:
    """The point of the screw axis closest to ``p`` (None for a prismatic joint)."""
    if params.axis_point is None:
        return None
    s = params.axis_direction / np.linalg.norm(params.axis_direction)
    q = np.asarray(params.axis_point, dtype=float)
    return q + s * float(s @ (np.asarray(p, dtype=float) - q))
