"""Differential inverse kinematics: one QP step towards a TCP target, inside position and velocity bounds.

This is the paper's "Online Motion Generation" IK (there solved with Kineverse/CasADi), here with mink on
the robot-only kinematics model of :mod:`screwgraph.control.robot_kinematics`. One step solves

    min_dq  || W_f (J_f dq + g e_f) ||^2 + || W_p (dq + q - q_posture) ||^2 + mu ||dq||^2
    s.t.    gain_lim (q_min + m - q) <= dq <= gain_lim (q_max - m - q)      (mink.ConfigurationLimit)
            -s v_max dt <= dq <= s v_max dt                                  (mink.VelocityLimit)
            z_i(q) + dz_i/dq dq >= c   for the arm's geoms near the floor    (FloorLimit)

with daqp, where ``e_f = log(T_grasp_target)`` is the TCP's pose error as a body twist, ``J_f`` its
Jacobian, ``W_f`` the position/orientation costs, ``g`` the task gain, the posture task a small-weight
pull towards ``q_posture`` (it resolves the arm's redundancy), ``m`` a margin inside the datasheet ranges
and ``s`` a safety factor on the datasheet speeds, and ``c`` the floor clearance that every moving geom
of the arm keeps above the world's z = 0 (:mod:`screwgraph.control.floor_limit`). The result ``q + dq`` is therefore always inside the
joint ranges and at most ``s v_max dt`` from ``q``, whatever the target (also an unreachable one: the
step then moves as close as the bounds allow). The fingers are not in the kinematics model, so IK never
moves them.

Linearise about the previous *set point* (not the measured angles) when driving an impedance-controlled
arm: the set points then form a smooth, rate-limited trajectory, and the arm's deflection from it is the
compliance the estimator learns from.
"""

from __future__ import annotations

from dataclasses import dataclass

import mink
import numpy as np

from screwgraph.control.deflection_limit import DeflectionLimit
from screwgraph.control.floor_limit import FloorLimit
from screwgraph.control.robot_kinematics import RobotKinematics
from screwgraph.errors import InputError
from screwgraph.robots.iiwa14 import (
    ARM_JOINT_NAMES,
    GRASP_SITE,
    HOME_Q_RAD,
    JOINT_LIMITS,
)

QP_SOLVER = "daqp"


@dataclass(frozen=True)
class IKConfig:
    """Weights and bounds of the differential IK.

    Attributes:
        position_cost: weight of the TCP position error (per metre).
        orientation_cost: weight of the TCP orientation error (per radian).
        posture_cost: weight of the pull towards ``posture_q_rad`` (per radian); small, so that it only
            acts in the arm's null space.
        posture_q_rad: the preferred posture (default: the home posture).
        task_gain: fraction of the TCP error removed per step (1: all of it, if the bounds allow).
        velocity_scale: safety factor ``s`` on the datasheet joint speeds, in (0, 1].
        limit_margin_rad: margin ``m`` kept inside the datasheet joint ranges; it leaves room for the
            compliant arm to deflect beyond its set point without reaching a range end.
        measured_margin_rad: the margin the *measured* joints keep when the step is given the measurement
            (:class:`~screwgraph.control.deflection_limit.DeflectionLimit`: a set point's bound moves inwards
            by the arm's deflection under load); in [0, ``limit_margin_rad``].
        limit_gain: mink's ConfigurationLimit gain (fraction of the distance to a bound crossed per step).
        damping: Levenberg-Marquardt damping ``mu`` of the QP (keeps steps bounded near singularities).
        floor_clearance_m: the height above the world's z = 0 (the floor) that the arm's moving geoms keep
            (their surfaces, the links' capsules exactly); None: no floor. A step from a configuration already below it (a start
            the caller put there) runs without the floor.
    """

    position_cost: float = 1.0
    orientation_cost: float = 1.0
    posture_cost: float = 3e-3
    posture_q_rad: tuple[float, ...] = tuple(float(v) for v in HOME_Q_RAD)
    task_gain: float = 1.0
    velocity_scale: float = 0.5
    limit_margin_rad: float = float(np.deg2rad(3.0))
    measured_margin_rad: float = float(np.deg2rad(0.5))
    limit_gain: float = 0.95
    damping: float = 1e-4
    floor_clearance_m: float | None = 0.02

    def __post_init__(self):
        for name in ("position_cost", "orientation_cost", "posture_cost", "damping"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise InputError(f"IKConfig.{name} must be finite and >= 0, got {value!r}")
        for name in ("task_gain", "velocity_scale", "limit_gain"):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0.0 < value <= 1.0):
                raise InputError(f"IKConfig.{name} must be in (0, 1], got {value!r}")
        if not (np.isfinite(self.limit_margin_rad) and 0.0 <= self.limit_margin_rad < np.deg2rad(30.0)):
            raise InputError(f"IKConfig.limit_margin_rad must be in [0, 30 deg), got {self.limit_margin_rad!r}")
        if not (np.isfinite(self.measured_margin_rad) and 0.0 <= self.measured_margin_rad <= self.limit_margin_rad):
            raise InputError(f"IKConfig.measured_margin_rad must be in [0, limit_margin_rad = {self.limit_margin_rad!r}], "
                             f"got {self.measured_margin_rad!r}")
        if self.floor_clearance_m is not None and not (np.isfinite(self.floor_clearance_m)
                                                       and 0.0 <= self.floor_clearance_m < 1.0):
            raise InputError(f"IKConfig.floor_clearance_m must be None or in [0, 1) m, got {self.floor_clearance_m!r}")
        if len(self.posture_q_rad) != len(ARM_JOINT_NAMES):
            raise InputError(f"IKConfig.posture_q_rad needs {len(ARM_JOINT_NAMES)} angles")

    @property
    def max_velocity_rad_s(self) -> np.ndarray:
        """The speed bound the IK enforces: ``velocity_scale`` times the datasheet speeds."""
        return self.velocity_scale * JOINT_LIMITS.velocity_rad_s

    @property
    def lower_rad(self) -> np.ndarray:
        return JOINT_LIMITS.lower_rad + self.limit_margin_rad

    @property
    def upper_rad(self) -> np.ndarray:
        return JOINT_LIMITS.upper_rad - self.limit_margin_rad


def step_towards(q_from: np.ndarray, q_goal: np.ndarray, config: IKConfig, dt_s: float) -> np.ndarray:
    """One cycle's set point from ``q_from`` towards ``q_goal`` (taken inside the IK's ranges), each joint
    moving no more than the IK's speed bound allows in ``dt_s``: how a set point comes to the measured joints
    without a jump (the opening's start, the push's letting go)."""
    reach = config.max_velocity_rad_s * dt_s
    q_goal = np.clip(q_goal, config.lower_rad, config.upper_rad)
    return q_from + np.clip(q_goal - q_from, -reach, reach)


def pose_error(T_world_a: np.ndarray, T_world_b: np.ndarray) -> tuple[float, float]:
    """(distance m, rotation angle rad) between two poses."""
    distance = float(np.linalg.norm(T_world_a[:3, 3] - T_world_b[:3, 3]))
    R_a_b = T_world_a[:3, :3].T @ T_world_b[:3, :3]
    angle = float(np.arccos(np.clip((np.trace(R_a_b) - 1.0) / 2.0, -1.0, 1.0)))
    return distance, angle


class DifferentialIK:
    """Differential IK of the TCP (site ``grasp``) with mink and daqp.

    Args:
        kinematics: the robot's forward kinematics (it carries the model and ``T_world_base``).
        config: weights and bounds.

    Usage::

        ik = DifferentialIK(RobotKinematics(T_world_base))
        q_cmd = robot.joint_positions()
        for T_world_target in targets:                 # one per control cycle
            q_cmd = ik.step(q_cmd, T_world_target, 0.01)
            robot.command_joint_positions(q_cmd)
    """

    def __init__(self, kinematics: RobotKinematics | None = None, config: IKConfig = IKConfig()):
        self.kinematics = RobotKinematics() if kinematics is None else kinematics
        self.config = config
        model = self.kinematics.model
        self._configuration = mink.Configuration(model)
        self._frame_task = mink.FrameTask(GRASP_SITE, "site", position_cost=config.position_cost,
                                          orientation_cost=config.orientation_cost, gain=config.task_gain)
        self._posture_task = mink.PostureTask(model, cost=config.posture_cost)
        self._posture_task.set_target(np.asarray(config.posture_q_rad, dtype=float))
        velocity = mink.VelocityLimit(model, dict(zip(ARM_JOINT_NAMES, config.max_velocity_rad_s)))
        floor = [] if config.floor_clearance_m is None else \
            [FloorLimit(model, self.kinematics.T_world_base, config.floor_clearance_m)]
        self._deflection = DeflectionLimit(JOINT_LIMITS.lower_rad, JOINT_LIMITS.upper_rad, config.limit_margin_rad,
                                           config.measured_margin_rad, config.max_velocity_rad_s, config.limit_gain)
        self._limits = [mink.ConfigurationLimit(model, config.limit_gain, config.limit_margin_rad), velocity, *floor,
                        self._deflection]
        # Fallback when q lies inside the margin band and returning to the inner range would take more than
        # one velocity-limited step: bound by the datasheet ranges only (q itself is inside them); and
        # when q is below the floor's clearance already (the rows cannot all be met in one step).
        self._fallback_limits = [mink.ConfigurationLimit(model, config.limit_gain, 0.0), velocity]
        self._tasks = [self._frame_task, self._posture_task]
        self._frame_only = [self._frame_task]

    def set_posture(self, q_rad: np.ndarray) -> None:
        """Change the posture the null space is pulled towards."""
        self._posture_task.set_target(self._check_q(q_rad))

    def _check_q(self, q_rad: np.ndarray) -> np.ndarray:
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (len(ARM_JOINT_NAMES),) or not np.all(np.isfinite(q)):
            raise InputError(f"q_rad must be {len(ARM_JOINT_NAMES)} finite joint angles, got {q_rad!r}")
        outside = (q < JOINT_LIMITS.lower_rad) | (q > JOINT_LIMITS.upper_rad)
        if np.any(outside):
            raise InputError(f"q_rad is outside the joint ranges at joints {np.flatnonzero(outside) + 1}: {q}; "
                             "linearise about a set point (which IK keeps inside), not a deflected measurement")
        return q

    def step(self, q_rad: np.ndarray, T_world_target: np.ndarray, dt_s: float, posture: bool = True,
             q_measured: np.ndarray | None = None) -> np.ndarray:
        """One IK step from ``q_rad`` towards ``T_world_target`` (4x4); returns the next set point (7,).

        ``posture=False`` drops the posture task for this step (see :meth:`solve`). ``q_measured``: the
        compliant arm's measured joints, when the set point ``q_rad`` drives it; the set point's range then
        shrinks by the arm's deflection, so that the measured joints keep ``measured_margin_rad`` inside
        the datasheet ranges.
        """
        q = self._check_q(q_rad)
        if q_measured is None:
            self._deflection.set_deflection(None)
        else:
            q_measured = np.asarray(q_measured, dtype=float)
            if q_measured.shape != q.shape or not np.all(np.isfinite(q_measured)):
                raise InputError(f"q_measured must be {len(ARM_JOINT_NAMES)} finite joint angles, got {q_measured!r}")
            self._deflection.set_deflection(q_measured - q)
        if not (np.isfinite(dt_s) and dt_s > 0.0):
            raise InputError(f"dt_s must be a positive number of seconds, got {dt_s!r}")
        T_world_target = np.asarray(T_world_target, dtype=float)
        if T_world_target.shape != (4, 4) or not np.all(np.isfinite(T_world_target)):
            raise InputError(f"T_world_target must be a finite 4x4 matrix, got shape {T_world_target.shape}")
        T_base_target = self.kinematics.T_base_world @ T_world_target
        self._configuration.update(q)
        self._frame_task.set_target(mink.SE3.from_matrix(T_base_target))
        tasks = self._tasks if posture else self._frame_only
        try:
            velocity = mink.solve_ik(self._configuration, tasks, dt_s, QP_SOLVER,
                                     damping=self.config.damping, limits=self._limits)
        except mink.NoSolutionFound:
            velocity = mink.solve_ik(self._configuration, tasks, dt_s, QP_SOLVER,
                                     damping=self.config.damping, limits=self._fallback_limits)
        # The QP meets its bounds up to the solver's tolerance (about 1e-9 rad); clipping removes that last
        # round-off so that a caller's strict bound check (the iiwa's own) never trips on it.
        step = np.clip(velocity * dt_s, -self.config.max_velocity_rad_s * dt_s, self.config.max_velocity_rad_s * dt_s)
        return np.clip(q + step, JOINT_LIMITS.lower_rad, JOINT_LIMITS.upper_rad)

    def solve(self, q_rad: np.ndarray, T_world_target: np.ndarray, dt_s: float = 0.01, max_steps: int = 500,
              tolerance_m: float = 1e-4, tolerance_rad: float = 1e-3) -> tuple[np.ndarray, bool]:
        """Iterate :meth:`step` until the TCP is within tolerance of the target; returns (q, converged).

        The posture task trades a little TCP error for a preferred posture: at a posture far from the
        preferred one the iteration settles a few tenths of a millimetre short of the target (measured:
        0.3 mm for handles 0.75 m from the base). The last quarter of the steps therefore run without it,
        from the posture the first three quarters chose.
        """
        q = self._check_q(q_rad)
        with_posture = max_steps - max_steps // 4
        for i in range(max_steps):
            distance, angle = pose_error(self.kinematics.T_world_grasp(q), T_world_target)
            if distance <= tolerance_m and angle <= tolerance_rad:
                return q, True
            q = self.step(q, T_world_target, dt_s, posture=i < with_posture)
        distance, angle = pose_error(self.kinematics.T_world_grasp(q), T_world_target)
        return q, bool(distance <= tolerance_m and angle <= tolerance_rad)
