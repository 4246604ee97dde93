"""Grasp planning and the smooth motions of the approach: helpers of the opening controller.

Grasp orientation: the TCP's z (approach) is ``-z`` of the handle (into the panel), its y (closing
direction) is perpendicular to the bar (``+-y`` of the handle); :func:`grasp_candidates` gives both signs,
the controller picks one; both may be turned against a flap's opening (:mod:`~screwgraph.control.grasp_tilt`).
:class:`CartesianMove` (a straight TCP line) and :class:`JointMove` (a joint-space motion) share the
smooth time law ``3 s^2 - 2 s^3``, whose peak speed is 1.5x its mean.
:func:`plan_grasp` picks the grasp orientation and the pre-grasp standoff before the approach.
"""

from __future__ import annotations

import gtsam
import numpy as np

from screwgraph.control.differential_ik import DifferentialIK, pose_error
from screwgraph.control.grasp_tilt import GraspTilt
from screwgraph.control.opening_config import OpeningConfig


def grasp_candidates(T_world_handle: np.ndarray, tilt: GraspTilt | None = None) -> list[np.ndarray]:
    """The two TCP poses that grasp the bar: z into the panel, y (closing) across the bar, x = y cross z;
    with ``tilt``, both turned about the handle's x (the bar) or y (:meth:`GraspTilt.rotation_world`)."""
    T_world_handle = np.asarray(T_world_handle, dtype=float)
    R_tilt = np.eye(3) if tilt is None else tilt.rotation_world(T_world_handle)
    z = -R_tilt @ T_world_handle[:3, 2]
    candidates = []
    for sign in (1.0, -1.0):
        y = sign * R_tilt @ T_world_handle[:3, 1]
        T = np.eye(4)
        T[:3, :3] = np.column_stack([np.cross(y, z), y, z])
        T[:3, 3] = T_world_handle[:3, 3]
        candidates.append(T)
    return candidates


def follow_measured_rotation(T_world_target: np.ndarray, T_world_grasp: np.ndarray,
                             planned_fraction: tuple[float, float, float]) -> np.ndarray:
    """A set point between the measured TCP rotation and the planned one, per TCP axis.

    With ``r = Log(R_grasp^T R_target)`` (the planned rotation seen from the measured TCP, in its frame),
    the set point's rotation is ``R_grasp Exp(f * r)`` for ``f = planned_fraction`` about (x, y, z): 0
    follows the measurement about that axis (a passive joint in software), 1 commands the plan. The
    position stays the target's. See ``OpeningConfig.free_rotation``.
    """
    R_meas = np.asarray(T_world_grasp, dtype=float)[:3, :3]
    r = np.asarray(gtsam.Rot3.Logmap(gtsam.Rot3(R_meas.T @ T_world_target[:3, :3])))
    T = np.array(T_world_target, dtype=float)
    T[:3, :3] = R_meas @ gtsam.Rot3.Expmap(np.asarray(planned_fraction, dtype=float) * r).matrix()
    return T


def offset_along_approach(T_world_grasp: np.ndarray, distance_m: float) -> np.ndarray:
    """``T_world_grasp`` moved back by ``distance_m`` along its own approach axis (-z)."""
    T = np.array(T_world_grasp, dtype=float)
    T[:3, 3] -= distance_m * T[:3, 2]
    return T


def smooth_fraction(t: float, t0: float, duration_s: float) -> float:
    """The smooth time law ``3 tau^2 - 2 tau^3`` of ``tau = (t - t0) / duration``, clamped to [0, 1]."""
    tau = min(max((t - t0) / duration_s, 0.0), 1.0)
    return tau * tau * (3.0 - 2.0 * tau)


class CartesianMove:
    """A straight TCP motion from ``T_start`` to ``T_goal`` with the smooth time law."""

    def __init__(self, T_start: np.ndarray, T_goal: np.ndarray, speed_m_s: float, speed_rad_s: float, t0: float):
        self.T_start, self.T_goal, self.t0 = T_start, T_goal, t0
        self._dp = T_goal[:3, 3] - T_start[:3, 3]
        self._rotvec = np.asarray(gtsam.Rot3.Logmap(gtsam.Rot3(T_start[:3, :3].T @ T_goal[:3, :3])))
        # The smooth law's peak speed is 1.5x its mean.
        self.duration_s = max(1.5 * np.linalg.norm(self._dp) / speed_m_s,
                              1.5 * np.linalg.norm(self._rotvec) / speed_rad_s, 0.2)

    def pose(self, t: float) -> np.ndarray:
        s = smooth_fraction(t, self.t0, self.duration_s)
        T = np.eye(4)
        T[:3, :3] = self.T_start[:3, :3] @ gtsam.Rot3.Expmap(s * self._rotvec).matrix()
        T[:3, 3] = self.T_start[:3, 3] + s * self._dp
        return T

    def finished(self, t: float) -> bool:
        return t >= self.t0 + self.duration_s


class JointMove:
    """A joint-space motion from ``q_start`` to ``q_goal`` with the smooth law, whose peak joint speeds
    stay within ``max_velocity_rad_s``."""

    def __init__(self, q_start: np.ndarray, q_goal: np.ndarray, max_velocity_rad_s: np.ndarray, t0: float):
        self.q_start, self.q_goal, self.t0 = np.asarray(q_start, float), np.asarray(q_goal, float), t0
        self.duration_s = max(float(np.max(1.5 * np.abs(self.q_goal - self.q_start) / max_velocity_rad_s)), 0.2)

    def q(self, t: float) -> np.ndarray:
        return self.q_start + smooth_fraction(t, self.t0, self.duration_s) * (self.q_goal - self.q_start)

    def finished(self, t: float) -> bool:
        return t >= self.t0 + self.duration_s


def _walk_back(ik: DifferentialIK, q_grasp: np.ndarray, T_grasp: np.ndarray,
               max_standoff_m: float, dt_s: float = 0.01) -> tuple[np.ndarray, float]:
    """The largest standoff (up to ``max_standoff_m``) IK reaches by backing out from the grasp."""
    q, reached = q_grasp, 0.0
    for standoff in np.arange(0.01, max_standoff_m + 1e-9, 0.01):
        q_next, ok = ik.solve(q, offset_along_approach(T_grasp, standoff), dt_s=dt_s, max_steps=200,
                              tolerance_m=2e-4, tolerance_rad=2e-3)
        if not ok:
            break
        q, reached = q_next, float(standoff)
    return q, reached


#: Points of the approach's joint motion at which :func:`approach_sweep_clearance_m` checks the arm.
APPROACH_SWEEP_SAMPLES = 20
#: How far in front of the handle's plane the approach keeps the arm: a neighbouring bar's front is 1 cm
#: in front of the plane through its axis, and the arm tracks its set point to about 1 cm.
APPROACH_CLEARANCE_M = 0.02


def approach_sweep_clearance_m(kinematics, q_start: np.ndarray, q_pre: np.ndarray,
                               T_world_handle: np.ndarray) -> float:
    """The arm's smallest distance in front of the plane through the handle's centre (normal: the handle's
    z, out of the part) along the joint motion from ``q_start`` to the pre-grasp ``q_pre``, the pre-grasp
    itself left out (its fingers reach towards the bar by design). Negative: the motion sweeps the arm
    through the plane where the part's face and its neighbours' handles are (campaign seed 5, #17: a pad
    tip, 5 mm in front of that plane, hit the bar of the front above, near the end of the motion)."""
    fractions = np.linspace(0.0, 1.0, APPROACH_SWEEP_SAMPLES + 1)[:-1]
    return min(kinematics.plane_clearance_m(q_start + f * (q_pre - q_start), T_world_handle[:3, 3],
                                            T_world_handle[:3, 2]) for f in fractions)


def plan_grasp(ik: DifferentialIK, T_world_tcp: np.ndarray, q_start: np.ndarray, T_world_handle: np.ndarray,
               config: OpeningConfig, dt_s: float = 0.01,
               tilt: GraspTilt | None = None) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The grasp pose, pre-grasp configuration and standoff to use, or None if no grasp is reachable.

    For each of the two grasp orientations, IK is solved for the grasp pose, then walked back along the
    approach axis in 1 cm steps up to ``pregrasp_distance_m``: low handles close to the base allow less
    than the full standoff before the elbow reaches its range end. Of the orientations with at least
    ``min_pregrasp_distance_m``, one whose joint motion from ``q_start`` to the pre-grasp keeps the arm
    :data:`APPROACH_CLEARANCE_M` in front of the handle's plane (:func:`approach_sweep_clearance_m`) wins
    over one that comes nearer; then the one whose two configurations keep the joints farthest from their limits (ties: the
    smaller rotation from the current TCP orientation ``T_world_tcp``). ``dt_s`` is the
    IK's step (:meth:`~screwgraph.control.differential_ik.DifferentialIK.solve`): larger is faster, coarser.
    ``tilt`` turns both orientations (:mod:`~screwgraph.control.grasp_tilt`).
    """
    lower, upper = config.ik.lower_rad, config.ik.upper_rad
    best = None
    for T_grasp in grasp_candidates(T_world_handle, tilt):
        q_grasp, ok = ik.solve(q_start, T_grasp, dt_s=dt_s, max_steps=800, tolerance_m=2e-4, tolerance_rad=2e-3)
        if not ok:
            continue
        q_pre, standoff = _walk_back(ik, q_grasp, T_grasp, config.pregrasp_distance_m, dt_s)
        if standoff < config.min_pregrasp_distance_m - 1e-9:
            continue
        qs = np.stack([q_grasp, q_pre])
        margin = float(np.min(np.minimum(qs - lower, upper - qs) / (upper - lower)))
        rotation = pose_error(T_world_tcp, T_grasp)[1]
        clear = approach_sweep_clearance_m(ik.kinematics, q_start, q_pre, T_world_handle) >= APPROACH_CLEARANCE_M
        score = (clear, round(margin, 3), -rotation)
        if best is None or score > best[0]:
            best = (score, T_grasp, q_pre, standoff)
    return None if best is None else best[1:]


class GraspSequence:
    """The controller's first three phases: ``approach``, ``insert``, ``close_gripper``.

    ``approach`` is a joint-space motion (:class:`JointMove`) to the pre-grasp configuration of
    :func:`plan_grasp`, ``insert`` a straight TCP line onto the bar (:class:`CartesianMove`, IK every
    cycle), ``close_gripper`` the squeeze (a gripper that closes on nothing or jams fails the grasp).
    :attr:`T_grasp` is None (and the sequence must not be stepped) when no grasp is reachable.
    ``tilt`` turns the grasp (:func:`plan_grasp`).
    """

    def __init__(self, robot, kinematics, ik: DifferentialIK, T_world_handle: np.ndarray, config: OpeningConfig,
                 q_start: np.ndarray, tilt: GraspTilt | None = None):
        self.robot, self.kinematics, self.ik, self.config = robot, kinematics, ik, config
        self.phase, self._phase_t0 = "approach", robot.time_s()
        self.T_grasp = self.T_pregrasp = None
        self.pregrasp_distance_m = 0.0
        plan = plan_grasp(ik, kinematics.T_world_grasp(q_start), q_start, T_world_handle, config, tilt=tilt)
        if plan is None:
            return
        self.T_grasp, q_pre, self.pregrasp_distance_m = plan
        self.T_pregrasp = offset_along_approach(self.T_grasp, self.pregrasp_distance_m)
        self._move = JointMove(q_start, q_pre, config.ik.max_velocity_rad_s, robot.time_s())

    def step(self, q_cmd: np.ndarray, q_meas: np.ndarray) -> tuple[np.ndarray, str | None]:
        """The next set point, and what comes next if that changes: ``insert``, ``close_gripper``, ``open``
        (grasped), or a failure cause (``unreachable``, ``grasp_failed``)."""
        t, c = self.robot.time_s(), self.config
        if self.phase == "close_gripper":
            if t - self._phase_t0 < c.gripper_close_time_s:
                return q_cmd, None
            low, high = c.grip_width_range_m
            return q_cmd, "open" if low <= self.robot.gripper_width_m() <= high else "grasp_failed"
        if self.phase == "approach":
            q_cmd = self._move.q(t + c.dt_s)
            T_goal = self.T_pregrasp
        else:
            q_cmd = self.ik.step(q_cmd, self._move.pose(t + c.dt_s), c.dt_s)
            T_goal = self.T_grasp
        if not self._move.finished(t):
            return q_cmd, None
        distance, angle = pose_error(self.kinematics.T_world_grasp(q_meas), T_goal)
        if distance <= c.reach_tolerance_m and angle <= c.reach_tolerance_rad:
            if self.phase == "approach":
                self._move = CartesianMove(self.kinematics.T_world_grasp(q_cmd), self.T_grasp, c.insert_speed_m_s,
                                           c.approach_speed_rad_s, t)
                self.phase = "insert"
            else:
                self.robot.set_gripper(True)
                self.phase = "close_gripper"
            self._phase_t0 = t
            return q_cmd, self.phase
        if t > self._move.t0 + self._move.duration_s + c.reach_timeout_s:
            return q_cmd, "unreachable"
        return q_cmd, None
