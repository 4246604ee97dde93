"""The opening controller: approach, pre-grasp, grasp, close the gripper, then open with the latest estimate.

Paper ("Online Motion Generation", "Full System Experiments"): the robot moves to the clicked grasp point,
closes the gripper and then follows ``T_world_grasp(theta) = Exp(xi theta) @ T_world_grasp0`` with the
latest estimate ``xi``, in compliant (joint impedance) mode, adding each measured end-effector pose to the
factor graph. One opening cycle here, at ``control_rate_hz`` (100 Hz):

    q = robot.joint_positions()                  encoders
    T_world_grasp = kinematics.T_world_grasp(q)  forward kinematics (never the simulator's object state)
    estimator.add_pose(T_world_grasp)            selected every 2 mm / 0.5 deg
    xi = estimator.twist_world()                 fallback: the prior, or the pull-back guess
    theta = schedule.step(progress(xi, T), dt)   anchored so the set point cannot wind up
    q_cmd = ik.step(q_cmd, Exp(xi theta) T0, dt) inside position and velocity bounds
    robot.command_joint_positions(q_cmd); robot.step(dt)

Phases (:data:`PHASES`): ``approach`` (a joint-space motion with a smooth time law to the pre-grasp
configuration, ``pregrasp_distance_m`` in front of the handle along its z, or less where the elbow's
range does not allow it), ``insert`` (a straight TCP line onto the bar, IK every cycle), ``close_gripper``
(squeeze; a gripper that closes on nothing or jams fails the grasp), ``open`` (the closed loop above),
then ``done`` or ``failed`` (with a :attr:`OpeningController.failure` cause: ``unreachable``,
``grasp_failed``, ``no_motion``). The approach is planned before the first cycle: IK is solved for the
grasp and walked back along the approach axis, so the pre-grasp configuration is known to lead straight
onto the bar (a differential IK run from home towards a pre-grasp pose can instead get stuck at the
elbow's range end, for the default scene's low doors).

Grasp orientation: the TCP's z (approach) is ``-z`` of the handle (into the panel), its y (closing
direction) is perpendicular to the bar (``+-y`` of the handle); of the two signs, the one whose IK
solution stays farther from the joint limits (the wrist's comfort), ties broken by the smaller rotation
from the current TCP orientation.

Compliance: the approach runs stiff (``approach_stiffness_nm_rad``, the robot's defaults) for accurate
positioning; the opening runs soft (``opening_stiffness_nm_rad``, about a third). When the estimate is
wrong, the set point pulls the grasp off the object's true path; a soft arm gives way to the articulation
instead of fighting it, so the grasp point moves along the true path (the motion the estimator learns
from), and the internal force that would make the fingers slip stays small. The anchored schedule keeps
the set point at most ``max_lead_m`` ahead along the estimated path, which bounds the opening force to
about (Cartesian stiffness, a few hundred N/m) x (lead, 3 cm): 10-20 N, enough for the default fronts
(friction, damping and a flap's weight) and well inside the gripper's 140 N grip.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from screwgraph.control.differential_ik import DifferentialIK, IKConfig, pose_error
from screwgraph.control.opening_schedule import (
    OpeningSchedule,
    hinge_lever_m,
    measured_progress,
    path_residuals_m,
    target_pose,
    twist_joint_type,
)
from screwgraph.control.prior_source import PriorGuess, pull_back_twist_world
from screwgraph.control.robot_kinematics import RobotKinematics
from screwgraph.errors import InputError
from screwgraph.online_estimator import OnlineArticulationEstimator
from screwgraph.robot_interface import RobotInterface
from screwgraph.screw import JointType

PHASES = ("approach", "insert", "close_gripper", "open", "done", "failed")
FAILURES = ("unreachable", "grasp_failed", "no_motion")

#: The robot's default joint impedance (KUKA examples: a few hundred to a thousand N m/rad).
APPROACH_STIFFNESS_NM_RAD = (1000.0, 1000.0, 800.0, 800.0, 500.0, 300.0, 200.0)
#: Softer for the opening: see the module docstring.
OPENING_STIFFNESS_NM_RAD = (400.0, 400.0, 300.0, 300.0, 150.0, 100.0, 60.0)


@dataclass(frozen=True)
class OpeningConfig:
    """Settings of the opening controller (SI units; angles in radians).

    Attributes:
        control_rate_hz: rate of the control loop (the paper's iiwa loop: 100 Hz here).
        pregrasp_distance_m: pre-grasp standoff in front of the handle, along its z (the largest IK
            reaches up to this; at least ``min_pregrasp_distance_m``, or the handle is unreachable).
        min_pregrasp_distance_m: see above; the open fingers' tips clear the bar from 4 cm.
        approach_speed_rad_s: peak TCP rotation speed moving onto the bar.
        insert_speed_m_s: peak TCP speed moving onto the bar.
        reach_tolerance_m, reach_tolerance_rad: how close the measured TCP must get to a pose.
        reach_timeout_s: extra time after a motion to get within tolerance before ``unreachable``.
        gripper_close_time_s: time given to the gripper to close.
        grip_width_range_m: plausible gripper widths around the bar after closing; outside: grasp failed.
        approach_stiffness_nm_rad, opening_stiffness_nm_rad: joint impedance of the two stages.
        tcp_speed_m_s: speed of the grasp point along the estimated path, sets ``g_v``.
        max_rate_rad_s: cap on ``g_v`` for hinges whose axis passes close to the grasp.
        max_lead_m: the most the set point may lead the measured progress, along the path.
        open_limit_rad, open_limit_m: where the schedule turns back (hinges, slides).
        close_after_opening: close the object again after reaching the limit (the paper's reversal).
        free_bar_rotation: while opening, let the set point follow the measured rotation about the bar
            axis (TCP x), a passive revolute joint in software. Parallel pads hold a round bar against
            turning about its axis only by friction (at most 2 mu F r = 4 N m here, about 2 N m measured
            while the pads also pull); with a hinge parallel to the bar (side-hinged doors, flaps) and a
            wrong estimate, the arm's impedance resists the door's turn of the gripper with more than
            that, so the bar turns between the pads and the measured orientation lags the door. Following
            removes the spring part of that resistance (the impedance's damping and the coupling of the
            joint springs at the TCP remain: measured on the default left door with the wrong prior, the
            gripper still turned only 2 deg while the door turned 12 deg), which is why the trials also
            model the rotation measurement as noisy (5 deg).
        stall_time_s, stall_progress_m: an opening that gains less than ``stall_progress_m`` of TCP
            displacement in ``stall_time_s`` has reached an end stop (turn back) or, below
            ``no_motion_m`` in total, does not move at all (``no_motion``).
        no_motion_m: see above.
        tracking_limit_m: IK set point farther than this from its target for ``tracking_timeout_s``
            means the path leaves the arm's workspace (``unreachable``).
        tracking_timeout_s: see above.
        history_period_s: how often the estimate is logged to :attr:`OpeningController.history`.
        resolve_on_mismatch: a supervisor on the estimator. Every ``mismatch_check_every`` selected
            measurements, the RMS distance of the measured grasp positions from the path the current
            estimate predicts is computed; above ``mismatch_rms_m`` at two checks in a row, the estimate
            no longer explains the motion, and the controller asks the estimator for a batch re-solve
            (``solve_batch``), at most each time the number of measurements has grown by half and not
            beyond ``max_forced_resolve_measurements`` (a re-solve costs about 0.1 s of CPU per
            measurement with a prior). (The online estimator's last
            scheduled re-solve is early, at 20 measurements in the trials; after it, a model chosen on a
            short arc can stay chosen while the other model's iSAM2 sits in a poor minimum: a
            prismatic estimate then follows the chord of a door's arc.)
        mismatch_rms_m, mismatch_check_every, max_forced_resolve_measurements: see above.
        ik: the differential IK's settings.
    """

    control_rate_hz: float = 100.0
    pregrasp_distance_m: float = 0.11
    min_pregrasp_distance_m: float = 0.05
    approach_speed_rad_s: float = 1.2
    insert_speed_m_s: float = 0.08
    reach_tolerance_m: float = 0.005
    reach_tolerance_rad: float = float(np.deg2rad(3.0))
    reach_timeout_s: float = 2.0
    gripper_close_time_s: float = 0.6
    grip_width_range_m: tuple[float, float] = (0.008, 0.05)
    approach_stiffness_nm_rad: tuple[float, ...] = APPROACH_STIFFNESS_NM_RAD
    opening_stiffness_nm_rad: tuple[float, ...] = OPENING_STIFFNESS_NM_RAD
    tcp_speed_m_s: float = 0.06
    max_rate_rad_s: float = 0.4
    max_lead_m: float = 0.03
    open_limit_rad: float = float(np.deg2rad(70.0))
    open_limit_m: float = 0.30
    close_after_opening: bool = False
    free_bar_rotation: bool = True
    stall_time_s: float = 2.0
    stall_progress_m: float = 0.003
    no_motion_m: float = 0.01
    tracking_limit_m: float = 0.02
    tracking_timeout_s: float = 1.0
    history_period_s: float = 0.1
    resolve_on_mismatch: bool = True
    mismatch_rms_m: float = 0.002
    mismatch_check_every: int = 10
    max_forced_resolve_measurements: int = 100
    ik: IKConfig = field(default_factory=IKConfig)

    def __post_init__(self):
        positive = ("control_rate_hz", "pregrasp_distance_m", "min_pregrasp_distance_m", "approach_speed_rad_s",
                    "insert_speed_m_s", "reach_tolerance_m", "reach_tolerance_rad", "reach_timeout_s",
                    "gripper_close_time_s", "tcp_speed_m_s", "max_rate_rad_s", "max_lead_m", "open_limit_rad",
                    "open_limit_m", "stall_time_s", "stall_progress_m", "no_motion_m", "tracking_limit_m",
                    "tracking_timeout_s", "history_period_s", "mismatch_rms_m", "mismatch_check_every",
                    "max_forced_resolve_measurements")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise InputError(f"OpeningConfig.{name} must be a positive number, got {value!r}")
        for name in ("approach_stiffness_nm_rad", "opening_stiffness_nm_rad"):
            k = np.asarray(getattr(self, name), dtype=float)
            if k.shape != (7,) or not np.all(np.isfinite(k)) or np.any(k < 0):
                raise InputError(f"OpeningConfig.{name} must be 7 non-negative stiffnesses in N m/rad, got {k}")
        low, high = self.grip_width_range_m
        if not 0.0 <= low < high:
            raise InputError(f"OpeningConfig.grip_width_range_m must be (low, high) with 0 <= low < high")

    @property
    def dt_s(self) -> float:
        return 1.0 / self.control_rate_hz


def grasp_candidates(T_world_handle: np.ndarray) -> list[np.ndarray]:
    """The two TCP poses that grasp the bar: z into the panel, y (closing) across the bar, x = y cross z."""
    T_world_handle = np.asarray(T_world_handle, dtype=float)
    z = -T_world_handle[:3, 2]
    candidates = []
    for sign in (1.0, -1.0):
        y = sign * T_world_handle[:3, 1]
        T = np.eye(4)
        T[:3, :3] = np.column_stack([np.cross(y, z), y, z])
        T[:3, 3] = T_world_handle[:3, 3]
        candidates.append(T)
    return candidates


def follow_about_bar(T_world_target: np.ndarray, T_world_grasp: np.ndarray) -> np.ndarray:
    """``T_world_target`` turned about its own x axis (the bar) to the measured TCP's rotation about it.

    The other two rotations and the position stay the target's; see ``OpeningConfig.free_bar_rotation``.
    """
    R_target_meas = T_world_target[:3, :3].T @ T_world_grasp[:3, :3]
    phi = float(np.asarray(gtsam.Rot3.Logmap(gtsam.Rot3(R_target_meas)))[0])
    T = np.array(T_world_target, dtype=float)
    T[:3, :3] = T_world_target[:3, :3] @ gtsam.Rot3.Rx(phi).matrix()
    return T


def offset_along_approach(T_world_grasp: np.ndarray, distance_m: float) -> np.ndarray:
    """``T_world_grasp`` moved back by ``distance_m`` along its own approach axis (-z)."""
    T = np.array(T_world_grasp, dtype=float)
    T[:3, 3] -= distance_m * T[:3, 2]
    return T


class _CartesianMove:
    """A straight TCP motion from ``T_start`` to ``T_goal`` with the smooth time law 3s^2 - 2s^3."""

    def __init__(self, T_start: np.ndarray, T_goal: np.ndarray, speed_m_s: float, speed_rad_s: float, t0: float):
        self.T_start, self.T_goal, self.t0 = T_start, T_goal, t0
        self._dp = T_goal[:3, 3] - T_start[:3, 3]
        self._rotvec = np.asarray(gtsam.Rot3.Logmap(gtsam.Rot3(T_start[:3, :3].T @ T_goal[:3, :3])))
        # The smooth law's peak speed is 1.5x its mean.
        self.duration_s = max(1.5 * np.linalg.norm(self._dp) / speed_m_s,
                              1.5 * np.linalg.norm(self._rotvec) / speed_rad_s, 0.2)

    def pose(self, t: float) -> np.ndarray:
        tau = min(max((t - self.t0) / self.duration_s, 0.0), 1.0)
        s = tau * tau * (3.0 - 2.0 * tau)
        T = np.eye(4)
        T[:3, :3] = self.T_start[:3, :3] @ gtsam.Rot3.Expmap(s * self._rotvec).matrix()
        T[:3, 3] = self.T_start[:3, 3] + s * self._dp
        return T

    def finished(self, t: float) -> bool:
        return t >= self.t0 + self.duration_s


class _JointMove:
    """A joint-space motion from ``q_start`` to ``q_goal`` with the smooth law 3s^2 - 2s^3, whose peak
    joint speeds stay within ``max_velocity_rad_s`` (the law's peak is 1.5x its mean)."""

    def __init__(self, q_start: np.ndarray, q_goal: np.ndarray, max_velocity_rad_s: np.ndarray, t0: float):
        self.q_start, self.q_goal, self.t0 = np.asarray(q_start, float), np.asarray(q_goal, float), t0
        self.duration_s = max(float(np.max(1.5 * np.abs(self.q_goal - self.q_start) / max_velocity_rad_s)), 0.2)

    def q(self, t: float) -> np.ndarray:
        tau = min(max((t - self.t0) / self.duration_s, 0.0), 1.0)
        return self.q_start + tau * tau * (3.0 - 2.0 * tau) * (self.q_goal - self.q_start)

    def finished(self, t: float) -> bool:
        return t >= self.t0 + self.duration_s


class OpeningController:
    """Opens the front whose handle is at ``T_world_handle`` with a robot behind ``RobotInterface``.

    Args:
        robot: the arm (joint impedance set points in, encoders out; ``step`` lets time pass).
        T_world_handle: the handle frame (z out of the panel, x along the bar): from the user's click and a
            predetermined grasp orientation in the paper, from the scene here.
        kinematics: the robot's forward kinematics with its base pose.
        estimator: the online estimator that receives every measured grasp pose (a fresh one without prior
            if None).
        prior: the starting guess; its twist drives the opening until the estimator has an estimate.
        config: gains, speeds and limits.

    Call :meth:`cycle` repeatedly (each call lets ``1 / control_rate_hz`` seconds pass on the robot) until
    :attr:`finished`; :attr:`phase`, :attr:`failure`, :attr:`events` and :attr:`history` tell what happened.
    """

    def __init__(self, robot: RobotInterface, T_world_handle: np.ndarray, kinematics: RobotKinematics,
                 estimator: OnlineArticulationEstimator | None = None, prior: PriorGuess | None = None,
                 config: OpeningConfig = OpeningConfig()):
        T_world_handle = np.asarray(T_world_handle, dtype=float)
        if T_world_handle.shape != (4, 4) or not np.all(np.isfinite(T_world_handle)):
            raise InputError(f"T_world_handle must be a finite 4x4 matrix, got shape {T_world_handle.shape}")
        self.robot, self.kinematics, self.config = robot, kinematics, config
        self.T_world_handle = T_world_handle
        self.prior = prior
        prior_twist = None if prior is None else prior.twist_world
        self.estimator = OnlineArticulationEstimator(prior=None if prior is None else prior.prior) \
            if estimator is None else estimator
        self.fallback_twist = pull_back_twist_world(T_world_handle) if prior_twist is None else prior_twist
        self.ik = DifferentialIK(kinematics, config.ik)
        self.phase = "approach"
        self.failure: str | None = None
        self.events: list[tuple[float, str]] = []
        self.history: list[dict] = []
        self.q_cmd = np.asarray(robot.joint_positions(), dtype=float)
        self.T_world_grasp0: np.ndarray | None = None
        self.xi_world: np.ndarray | None = None  # the twist the last opening cycle followed
        self.twist_source = "none"
        self.theta_measured = 0.0
        self.theta_target = 0.0
        self.max_setpoint_speed_rad_s = 0.0
        #: CPU seconds spent in the estimator's calls (add_pose, twist_world, re-solves, logging).
        self.estimator_cpu_s = 0.0
        self.forced_resolves = 0
        self._schedule: OpeningSchedule | None = None
        self._move: _CartesianMove | None = None
        self._phase_t0 = robot.time_s()
        self._T_grasp = self._T_pregrasp = None
        self.pregrasp_distance_m = 0.0
        robot.set_stiffness(np.asarray(config.approach_stiffness_nm_rad))
        robot.set_gripper(False)
        self._plan_grasp()

    # --- state ------------------------------------------------------------------------------------

    @property
    def finished(self) -> bool:
        return self.phase in ("done", "failed")

    @property
    def T_world_grasp_target(self) -> np.ndarray | None:
        """The chosen grasp pose (None if no grasp pose is reachable)."""
        return self._T_grasp

    def _enter(self, phase: str) -> None:
        self.phase, self._phase_t0 = phase, self.robot.time_s()
        self.events.append((self._phase_t0, phase))

    def _fail(self, cause: str) -> None:
        self.failure = cause
        self._enter("failed")
        self.events[-1] = (self._phase_t0, f"failed: {cause}")

    # --- planning ---------------------------------------------------------------------------------

    def _plan_grasp(self) -> None:
        """Pick the grasp orientation and pre-grasp standoff, and start the approach.

        For each of the two grasp orientations, IK is solved for the grasp pose, then walked back along
        the approach axis in 1 cm steps up to ``pregrasp_distance_m``: low handles close to the base
        allow less than the full standoff before the elbow reaches its range end. Of the orientations
        with at least ``min_pregrasp_distance_m``, the one whose two configurations keep the joints
        farthest from their limits wins (ties: the smaller rotation from the current TCP orientation).
        """
        c = self.config
        T_world_tcp = self.kinematics.T_world_grasp(self.q_cmd)
        lower, upper = c.ik.lower_rad, c.ik.upper_rad
        best = None
        for T_grasp in grasp_candidates(self.T_world_handle):
            q_grasp, ok = self.ik.solve(self.q_cmd, T_grasp, max_steps=800, tolerance_m=2e-4, tolerance_rad=2e-3)
            if not ok:
                continue
            q_pre, standoff = self._walk_back(q_grasp, T_grasp)
            if standoff < c.min_pregrasp_distance_m - 1e-9:
                continue
            qs = np.stack([q_grasp, q_pre])
            margin = float(np.min(np.minimum(qs - lower, upper - qs) / (upper - lower)))
            rotation = pose_error(T_world_tcp, T_grasp)[1]
            score = (round(margin, 3), -rotation)
            if best is None or score > best[0]:
                best = (score, T_grasp, q_pre, standoff)
        if best is None:
            self._fail("unreachable")
            return
        _, self._T_grasp, q_pre, self.pregrasp_distance_m = best
        self._T_pregrasp = offset_along_approach(self._T_grasp, self.pregrasp_distance_m)
        self._enter("approach")
        self._move = _JointMove(self.q_cmd, q_pre, c.ik.max_velocity_rad_s, self.robot.time_s())

    def _walk_back(self, q_grasp: np.ndarray, T_grasp: np.ndarray) -> tuple[np.ndarray, float]:
        """The largest standoff (up to ``pregrasp_distance_m``) IK reaches by backing out from the grasp."""
        q, reached = q_grasp, 0.0
        for standoff in np.arange(0.01, self.config.pregrasp_distance_m + 1e-9, 0.01):
            q_next, ok = self.ik.solve(q, offset_along_approach(T_grasp, standoff), max_steps=200,
                                       tolerance_m=2e-4, tolerance_rad=2e-3)
            if not ok:
                break
            q, reached = q_next, float(standoff)
        return q, reached

    # --- the loop ---------------------------------------------------------------------------------

    def cycle(self) -> None:
        """One control cycle: read, decide, command, and let ``dt`` pass on the robot."""
        dt = self.config.dt_s
        if not self.finished:
            q_prev = self.q_cmd
            q_meas = np.asarray(self.robot.joint_positions(), dtype=float)
            if self.phase in ("approach", "insert"):
                self._cycle_move(q_meas)
            elif self.phase == "close_gripper":
                self._cycle_close(q_meas)
            elif self.phase == "open":
                self._cycle_open(q_meas)
            speed = float(np.max(np.abs(self.q_cmd - q_prev))) / dt
            self.max_setpoint_speed_rad_s = max(self.max_setpoint_speed_rad_s, speed)
            self.robot.command_joint_positions(self.q_cmd)
        self.robot.step(dt)

    def _cycle_move(self, q_meas: np.ndarray) -> None:
        t, dt = self.robot.time_s(), self.config.dt_s
        if self.phase == "approach":
            self.q_cmd = self._move.q(t + dt)
            T_goal = self._T_pregrasp
        else:
            self.q_cmd = self.ik.step(self.q_cmd, self._move.pose(t + dt), dt)
            T_goal = self._T_grasp
        if not self._move.finished(t):
            return
        distance, angle = pose_error(self.kinematics.T_world_grasp(q_meas), T_goal)
        if distance <= self.config.reach_tolerance_m and angle <= self.config.reach_tolerance_rad:
            if self.phase == "approach":
                self._enter("insert")
                self._move = _CartesianMove(self.kinematics.T_world_grasp(self.q_cmd), self._T_grasp,
                                            self.config.insert_speed_m_s, self.config.approach_speed_rad_s, t)
            else:
                self._enter("close_gripper")
                self.robot.set_gripper(True)
        elif t > self._move.t0 + self._move.duration_s + self.config.reach_timeout_s:
            self._fail("unreachable")

    def _cycle_close(self, q_meas: np.ndarray) -> None:
        if self.robot.time_s() - self._phase_t0 < self.config.gripper_close_time_s:
            return
        low, high = self.config.grip_width_range_m
        if not low <= self.robot.gripper_width_m() <= high:
            self._fail("grasp_failed")
            return
        self._start_opening(q_meas)

    def _start_opening(self, q_meas: np.ndarray) -> None:
        """Soften the arm, take the measured grasp as theta = 0 and start the schedule."""
        self.robot.set_stiffness(np.asarray(self.config.opening_stiffness_nm_rad))
        self.q_cmd = np.clip(q_meas, self.config.ik.lower_rad, self.config.ik.upper_rad)
        self.ik.set_posture(self.q_cmd)
        self.T_world_grasp0 = self.kinematics.T_world_grasp(q_meas)
        self._enter("open")
        self._last_history_t = -math.inf
        self._best_displacement, self._best_t = 0.0, self._phase_t0
        self._tracking_bad_since: float | None = None
        self._n_checked, self._n_resolved, self._mismatches = 0, 0, 0
        self._offer(self.T_world_grasp0)

    def _offer(self, T_world_grasp: np.ndarray) -> bool:
        if self.estimator.position_only:
            return self.estimator.add_position(T_world_grasp[:3, 3], self.robot.time_s())
        return self.estimator.add_pose(gtsam.Pose3(T_world_grasp), self.robot.time_s())

    def _current_twist(self, T_world_grasp: np.ndarray) -> tuple[np.ndarray, str]:
        """The estimator's twist, oriented to open; the fallback before an estimate or when it says rigid."""
        xi = self.estimator.twist_world()
        if xi is None or twist_joint_type(xi) is JointType.RIGID:
            return self.fallback_twist, "prior" if self.prior is not None and self.prior.prior is not None else "pull_back"
        # The estimator orients theta from the first measurement towards the farthest one, i.e. opening;
        # check against the measured motion in case that orientation flips on a short arc.
        if np.linalg.norm(T_world_grasp[:3, 3] - self.T_world_grasp0[:3, 3]) > 0.01 and \
                measured_progress(xi, self.T_world_grasp0, T_world_grasp) < 0.0:
            xi = -xi
        return xi, "estimate"

    def _schedule_units(self, xi: np.ndarray, p_world: np.ndarray) -> tuple[float, float, float]:
        """(g_v, limit, max_lead) of the schedule for twist ``xi`` in its own unit (rad or m)."""
        c = self.config
        if twist_joint_type(xi) is JointType.PRISMATIC:
            return c.tcp_speed_m_s, c.open_limit_m, c.max_lead_m
        lever = max(hinge_lever_m(xi, p_world), c.tcp_speed_m_s / c.max_rate_rad_s)
        return c.tcp_speed_m_s / lever, c.open_limit_rad, c.max_lead_m / lever

    def _cycle_open(self, q_meas: np.ndarray) -> None:
        t, dt = self.robot.time_s(), self.config.dt_s
        T_world_grasp = self.kinematics.T_world_grasp(q_meas)
        start = time.process_time()
        selected = self._offer(T_world_grasp)
        if selected and self.config.resolve_on_mismatch:
            self._supervise_estimate(t)
        xi, source = self._current_twist(T_world_grasp)
        self.estimator_cpu_s += time.process_time() - start
        theta_measured = measured_progress(xi, self.T_world_grasp0, T_world_grasp)
        rate, limit, lead = self._schedule_units(xi, T_world_grasp[:3, 3])
        if self._schedule is None:
            self._schedule = OpeningSchedule(rate, limit, lead, reverse=self.config.close_after_opening)
        else:
            changed_unit = twist_joint_type(xi) is not twist_joint_type(self.xi_world)
            self._schedule.reconfigure(rate, limit, lead)
            if changed_unit:
                self._schedule.rebase(theta_measured)
        self.xi_world, self.twist_source, self.theta_measured = xi, source, theta_measured
        self._check_stall(t, T_world_grasp)
        if self._schedule.finished:
            self._enter("done")
            return
        self.theta_target = self._schedule.step(theta_measured, dt)
        T_target = target_pose(xi, self.theta_target, self.T_world_grasp0)
        if self.config.free_bar_rotation:
            T_target = follow_about_bar(T_target, T_world_grasp)
        self.q_cmd = self.ik.step(self.q_cmd, T_target, dt)
        self._check_tracking(t, T_target)
        if selected and t - self._last_history_t >= self.config.history_period_s:
            self._log(t)

    def _supervise_estimate(self, t: float) -> None:
        """Ask for a batch re-solve when the estimate keeps missing the measured path (see the config)."""
        c = self.config
        n = self.estimator.n_measurements
        if n - self._n_checked < c.mismatch_check_every or n < 1.5 * self._n_resolved \
                or n > c.max_forced_resolve_measurements:
            return
        self._n_checked = n
        xi = self.estimator.twist_world()
        if xi is None:
            return
        positions = self.estimator.trajectory().positions_world
        rms = float(np.sqrt(np.mean(path_residuals_m(xi, positions[0], positions) ** 2)))
        # The estimator re-selects the type every few measurements and sometimes corrects itself; only
        # a mismatch that survives one more check is worth a re-solve.
        self._mismatches = self._mismatches + 1 if rms > c.mismatch_rms_m else 0
        if self._mismatches >= 2:
            self.events.append((t, f"re-solve: the estimate misses the path by {1000 * rms:.1f} mm RMS"))
            self.estimator.solve_batch()
            self._n_resolved, self._mismatches = n, 0
            self.forced_resolves += 1

    def _check_stall(self, t: float, T_world_grasp: np.ndarray) -> None:
        """Turn back at an end stop; give up (``no_motion``) if the object never moved."""
        displacement = float(np.linalg.norm(T_world_grasp[:3, 3] - self.T_world_grasp0[:3, 3]))
        direction = self._schedule.direction
        gained = displacement - self._best_displacement if direction >= 0 else self._best_displacement - displacement
        if gained > self.config.stall_progress_m:
            self._best_displacement, self._best_t = displacement, t
            return
        if t - self._best_t < self.config.stall_time_s or direction == 0:
            return
        if direction == 1 and self._best_displacement < self.config.no_motion_m:
            self._fail("no_motion")
        elif direction == 1:
            self.events.append((t, "end stop: turning back" if self.config.close_after_opening else "end stop"))
            self._schedule.turn_back()
            self._best_t = t
        else:
            self._schedule.direction = 0

    def _check_tracking(self, t: float, T_target: np.ndarray) -> None:
        distance, _ = pose_error(self.kinematics.T_world_grasp(self.q_cmd), T_target)
        if distance <= self.config.tracking_limit_m:
            self._tracking_bad_since = None
        elif self._tracking_bad_since is None:
            self._tracking_bad_since = t
        elif t - self._tracking_bad_since > self.config.tracking_timeout_s:
            self._fail("unreachable")

    def _log(self, t: float) -> None:
        self._last_history_t = t
        start = time.process_time()
        estimate = self.estimator.estimate(covariance=False)
        self.estimator_cpu_s += time.process_time() - start
        self.history.append({
            "t": float(t),
            "joint_type": estimate.joint_type.value if estimate is not None else None,
            "twist_source": self.twist_source,
            "twist": [float(v) for v in self.xi_world],
            "theta": float(self.theta_measured),
            "theta_target": float(self.theta_target),
            "type_probabilities": None if estimate is None or estimate.type_probabilities is None
            else {k: float(v) for k, v in estimate.type_probabilities.items()},
            "n_measurements": int(self.estimator.n_measurements),
        })
