"""The opening schedule: the joint value the controller asks for next, and the TCP pose it implies.

Paper ("Online Motion Generation"): once the handle is grasped, ``theta_0 = 0`` and

    theta_{t+1} = theta_t + g_v dt,      T_world_grasp(theta) = Exp(xi_world theta) @ T_world_grasp0,

up to the articulation limit, after which the sign of ``g_v`` is inverted (the object is closed again).
The paper does not give ``g_v``; the controller picks it per estimate so that the grasp point moves at a
constant speed (``OpeningConfig.tcp_speed_m_s``, default 0.06 m/s: ``g_v = 0.06 m/s`` for a prismatic
estimate and ``0.06 / r`` rad/s for a hinge at distance ``r``, i.e. 0.18 rad/s = 10 deg/s for the default
scene's 34 cm doors).

Anchoring (not in the paper): ``theta_t`` is kept within ``max_lead`` of the *measured* progress, the
measured TCP projected onto the current estimate (:func:`measured_progress`). A compliant arm whose object
resists (friction, an end stop, a wrong estimate) lags its set point; without the anchor the schedule would
run away from the arm (wind-up), and the spring force would grow without bound. With it, the set point
leads the arm by at most ``max_lead`` along the estimated path, which bounds the opening force at about
(Cartesian stiffness) x (max lead). Reversal happens when the *measured* progress reaches the limit, so a
lagging arm really gets there before it turns back.
"""

from __future__ import annotations

import math

import numpy as np

from screwgraph.errors import InputError
from screwgraph.screw import JointType

#: Below this distance from a hinge axis, the TCP's position says little about the angle; the progress
#: is then read from its orientation instead.
MIN_PROGRESS_LEVER_M = 0.05


def twist_joint_type(xi_world: np.ndarray) -> JointType:
    """REVOLUTE for a twist with a rotational part, PRISMATIC for a pure translation; RIGID for zeros."""
    xi = np.asarray(xi_world, dtype=float)
    if np.linalg.norm(xi[:3]) > 1e-9:
        return JointType.REVOLUTE
    return JointType.PRISMATIC if np.linalg.norm(xi[3:]) > 1e-12 else JointType.RIGID


def _rotation_exp(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def exp_twist_matrix(xi_world: np.ndarray, theta: float) -> np.ndarray:
    """``Exp(xi theta)`` as a 4x4 matrix, for a normalised revolute (|omega| = 1, any pitch) or prismatic twist."""
    xi = np.asarray(xi_world, dtype=float)
    omega, v = xi[:3], xi[3:]
    T = np.eye(4)
    n = float(np.linalg.norm(omega))
    if n < 1e-12:
        T[:3, 3] = v * theta
        return T
    angle = n * theta
    R = _rotation_exp(omega, angle)
    w, vn = omega / n, v / n
    # Exp([w, vn] * angle) = (R, (I - R) (w x vn) + w w^T vn angle) for a unit w.
    T[:3, :3] = R
    T[:3, 3] = (np.eye(3) - R) @ np.cross(w, vn) + w * (w @ vn) * angle
    return T


def target_pose(xi_world: np.ndarray, theta: float, T_world_grasp0: np.ndarray) -> np.ndarray:
    """``T_world_grasp(theta) = Exp(xi_world theta) @ T_world_grasp0`` (4x4)."""
    return exp_twist_matrix(xi_world, theta) @ T_world_grasp0


def hinge_lever_m(xi_world: np.ndarray, p_world: np.ndarray) -> float:
    """Distance of the point ``p_world`` from the axis of a revolute twist (inf for a prismatic one)."""
    xi = np.asarray(xi_world, dtype=float)
    n = float(np.linalg.norm(xi[:3]))
    if n < 1e-9:
        return math.inf
    w = xi[:3] / n
    q = np.cross(xi[:3], xi[3:]) / n**2
    r = np.asarray(p_world, dtype=float) - q
    return float(np.linalg.norm(r - (r @ w) * w))


def path_residuals_m(xi_world: np.ndarray, p0_world: np.ndarray, positions_world: np.ndarray) -> np.ndarray:
    """Distance of each position (N, 3) from the path ``p0_world`` travels under ``xi_world``.

    Prismatic: the line through ``p0_world`` along the twist; revolute: the circle about the axis through
    ``p0_world`` (the pitch, zero for a hinge, is ignored).
    """
    xi = np.asarray(xi_world, dtype=float)
    d = np.asarray(positions_world, dtype=float) - np.asarray(p0_world, dtype=float)
    kind = twist_joint_type(xi)
    if kind is JointType.RIGID:
        return np.linalg.norm(d, axis=1)
    if kind is JointType.PRISMATIC:
        v = xi[3:] / np.linalg.norm(xi[3:])
        return np.linalg.norm(d - np.outer(d @ v, v), axis=1)
    n = float(np.linalg.norm(xi[:3]))
    w = xi[:3] / n
    q = np.cross(xi[:3], xi[3:]) / n**2
    r0 = np.asarray(p0_world, dtype=float) - q
    rho0 = float(np.linalg.norm(r0 - (r0 @ w) * w))
    r = np.asarray(positions_world, dtype=float) - q
    along = d @ w
    rho = np.linalg.norm(r - np.outer(r @ w, w), axis=1)
    return np.hypot(rho - rho0, along)


def measured_progress(xi_world: np.ndarray, T_world_grasp0: np.ndarray, T_world_grasp: np.ndarray) -> float:
    """The joint value under ``xi_world`` that best explains the measured TCP pose ``T_world_grasp``.

    Prismatic: the displacement from ``T_world_grasp0`` along the unit direction (m). Revolute: the angle
    about the axis between the two TCP positions, seen from the axis (rad); near the axis (closer than
    ``MIN_PROGRESS_LEVER_M``), the rotation of the TCP about the axis direction instead.
    """
    xi = np.asarray(xi_world, dtype=float)
    kind = twist_joint_type(xi)
    if kind is JointType.RIGID:
        raise InputError("measured_progress needs a non-zero twist; a rigid estimate has no progress")
    p0, p = T_world_grasp0[:3, 3], T_world_grasp[:3, 3]
    if kind is JointType.PRISMATIC:
        v = xi[3:] / np.linalg.norm(xi[3:])
        return float((p - p0) @ v)
    n = float(np.linalg.norm(xi[:3]))
    w = xi[:3] / n
    q = np.cross(xi[:3], xi[3:]) / n**2
    r0, r = p0 - q, p - q
    r0, r = r0 - (r0 @ w) * w, r - (r @ w) * w
    if min(np.linalg.norm(r0), np.linalg.norm(r)) >= MIN_PROGRESS_LEVER_M:
        return float(math.atan2(np.cross(r0, r) @ w, r0 @ r)) / n
    R = T_world_grasp[:3, :3] @ T_world_grasp0[:3, :3].T
    # The rotation angle about w of R (exact for rotations about w, a projection otherwise).
    sin_part = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) @ w
    cos_part = 0.5 * (np.trace(R) - 1.0 - (w @ R @ w - 1.0))
    return float(math.atan2(sin_part, cos_part)) / n


class OpeningSchedule:
    """``theta_{t+1} = theta_t + direction g_v dt``, anchored to the measured progress, reversed at the limit.

    Args:
        rate: ``g_v`` (rad/s or m/s, > 0).
        limit: the joint value to open to (> 0), in the same unit.
        max_lead: the most ``theta`` may lead (or, when closing, trail) the measured progress (> 0).
        reverse: close again after reaching the limit (the paper's behaviour); otherwise stop there.
        tolerance: how close the measured progress must come to the limit (or to 0) to count as there.

    ``direction`` is +1 while opening, -1 while closing and 0 when finished.
    """

    def __init__(self, rate: float, limit: float, max_lead: float, reverse: bool = True,
                 tolerance: float | None = None, theta: float = 0.0):
        self.direction = 1
        self.reverse_at_limit = bool(reverse)
        self.reconfigure(rate, limit, max_lead, tolerance)
        self.theta = float(theta)

    def reconfigure(self, rate: float, limit: float, max_lead: float, tolerance: float | None = None) -> None:
        """Change rate, limit and lead (for instance when the estimate changes type, and so its unit)."""
        for name, value in (("rate", rate), ("limit", limit), ("max_lead", max_lead)):
            if not (np.isfinite(value) and value > 0.0):
                raise InputError(f"OpeningSchedule {name} must be a positive number, got {value!r}")
        self.rate, self.limit, self.max_lead = float(rate), float(limit), float(max_lead)
        self.tolerance = 0.05 * self.max_lead if tolerance is None else float(tolerance)

    def rebase(self, theta_measured: float) -> None:
        """Restart from the measured progress (after a change of unit, the old theta means nothing)."""
        self.theta = float(theta_measured)

    @property
    def finished(self) -> bool:
        return self.direction == 0

    def turn_back(self) -> None:
        """Reverse now (an end stop was reached before the limit), or finish if not reversing."""
        self.direction = -1 if self.reverse_at_limit and self.direction == 1 else 0

    def step(self, theta_measured: float, dt_s: float) -> float:
        """Advance by ``dt_s`` given the measured progress; returns the next set point theta."""
        if not np.isfinite(theta_measured):
            raise InputError(f"theta_measured must be finite, got {theta_measured!r}")
        if self.direction == 1 and theta_measured >= self.limit - self.tolerance:
            self.turn_back()
        elif self.direction == -1 and theta_measured <= self.tolerance:
            self.direction = 0
        theta = self.theta + self.direction * self.rate * dt_s
        theta = min(max(theta, theta_measured - self.max_lead), theta_measured + self.max_lead)
        self.theta = min(max(theta, 0.0), self.limit)
        return self.theta
