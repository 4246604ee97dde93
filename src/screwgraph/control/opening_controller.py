"""The opening controller: approach, pre-grasp, grasp, close the gripper, then open with the latest estimate.

Paper ("Online Motion Generation", "Full System Experiments"): the robot moves to the clicked grasp point,
closes the gripper and then follows ``T_world_grasp(theta) = Exp(xi theta) @ T_world_grasp0`` with the
latest estimate ``xi``, in compliant (joint impedance) mode, adding each measured end-effector pose to the
factor graph. One opening cycle here, at ``control_rate_hz`` (100 Hz):

    q = robot.joint_positions()                  encoders
    T_world_grasp = kinematics.T_world_grasp(q)  forward kinematics (never the simulator's object state)
    estimator.add_pose(T_world_grasp)            selected every 2 mm / 0.5 deg
    xi = estimator.twist_world()                 fallback: the prior, the pull-back or the explored guess
    theta = schedule.step(progress(xi, T), dt)   anchored so the set point cannot wind up
    q_cmd = ik.step(q_cmd, Exp(xi theta) T0, dt) inside position and velocity bounds
    robot.command_joint_positions(q_cmd); robot.step(dt)

Phases (:data:`PHASES`): ``approach`` (a joint-space motion with a smooth time law to the pre-grasp
configuration, ``pregrasp_distance_m`` in front of the handle along its z, or less where the elbow's
range does not allow it), ``insert`` (a straight TCP line onto the bar, IK every cycle), ``close_gripper``
(squeeze; a gripper that closes on nothing or jams fails the grasp), ``open`` (the closed loop above),
then ``done`` or ``failed`` (with a :attr:`OpeningController.failure` cause: ``unreachable``,
``grasp_failed``, ``no_motion``). The approach is planned before the first cycle
(:func:`~screwgraph.control.grasp_motions.plan_grasp`): IK is solved for the grasp and walked back along
the approach axis, so the pre-grasp configuration is known to lead straight onto the bar.

Compliance: the approach runs stiff (``approach_stiffness_nm_rad``, the robot's defaults) for accurate
positioning; the opening runs soft (``opening_stiffness_nm_rad``, about a third). When the estimate is
wrong, the set point pulls the grasp off the object's true path; a soft arm gives way to the articulation
instead of fighting it, so the grasp point moves along the true path (the motion the estimator learns
from), and the internal force that would make the fingers slip stays small. The anchored schedule keeps
the set point at most ``max_lead_m`` ahead along the estimated path, which bounds the opening force to
about (Cartesian stiffness, a few hundred N/m) x (lead, 3 cm): 10-20 N, enough for the default fronts
(friction, damping and a flap's weight) and well inside the gripper's 140 N grip.

Exploration (the paper's future work; :mod:`screwgraph.control.exploration`): compliance only helps
when the guess has a component along the true motion. A guess orthogonal to it (a sliding door pulled
along its normal, as a drawer or a hinge would be) moves nothing, and the estimator gets no data. When
the grasp stalls while the set point leads (see ``OpeningConfig.explore``), the controller, still in
the ``open`` phase, releases the pull and probes: small out-and-back set-point strokes in the front
plane (least aligned with the stalled guess first), the arm's impedance letting the part's constraint
pick the free direction.
The measured grasp goes to the estimator all along; the first direction the grasp follows becomes the
fallback guess, and the opening resumes with the latest estimate. Each step is an event (``explore: ...``).
"""

from __future__ import annotations

import math
import time

import gtsam
import numpy as np

from screwgraph.control.differential_ik import DifferentialIK, pose_error
from screwgraph.control.estimate_supervisor import EstimateSupervisor
from screwgraph.control.exploration import Exploration
from screwgraph.control.grasp_motions import (
    GraspSequence,
    follow_measured_rotation,
    grasp_candidates,
    offset_along_approach,
)
from screwgraph.control.opening_config import (
    APPROACH_STIFFNESS_NM_RAD,
    OPENING_STIFFNESS_NM_RAD,
    OpeningConfig,
)
from screwgraph.control.opening_schedule import (
    OpeningSchedule,
    hinge_lever_m,
    measured_progress,
    target_pose,
    twist_joint_type,
)
from screwgraph.control.prior_source import PriorGuess, pull_back_twist_world
from screwgraph.control.robot_kinematics import RobotKinematics
from screwgraph.errors import InputError
from screwgraph.estimation.online_estimator import OnlineArticulationEstimator
from screwgraph.robot_interface import RobotInterface
from screwgraph.screw import JointType, point_velocity

__all__ = ["APPROACH_STIFFNESS_NM_RAD", "FAILURES", "OPENING_STIFFNESS_NM_RAD", "PHASES", "OpeningConfig",
           "OpeningController", "follow_measured_rotation", "grasp_candidates", "offset_along_approach"]

PHASES = ("approach", "insert", "close_gripper", "open", "done", "failed")
FAILURES = ("unreachable", "grasp_failed", "no_motion")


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
    :attr:`twist_source` is what the last opening cycle followed: ``estimate``, ``prior``, ``pull_back``,
    ``explored`` (a translation along the direction exploration found) or ``exploring`` (probing; then
    :attr:`exploring` is True and :attr:`xi_world` is the guess that stalled).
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
        self._fallback_source = "prior" if prior is not None and prior.prior is not None else "pull_back"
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
        #: Explorations started, and the simulated seconds spent probing.
        self.explorations = 0
        self.exploration_time_s = 0.0
        self._supervisor = EstimateSupervisor(config)
        self._schedule: OpeningSchedule | None = None
        self._exploration: Exploration | None = None
        self._phase_t0 = robot.time_s()
        robot.set_stiffness(np.asarray(config.approach_stiffness_nm_rad))
        robot.set_gripper(False)
        self._grasp = GraspSequence(robot, kinematics, self.ik, T_world_handle, config, self.q_cmd)
        self.pregrasp_distance_m = self._grasp.pregrasp_distance_m
        if self._grasp.T_grasp is None:
            self._fail("unreachable")
        else:
            self._enter("approach")

    # --- state ------------------------------------------------------------------------------------

    @property
    def finished(self) -> bool:
        return self.phase in ("done", "failed")

    @property
    def exploring(self) -> bool:
        return self._exploration is not None

    @property
    def forced_resolves(self) -> int:
        """Batch re-solves the estimate supervisor asked for."""
        return self._supervisor.forced_resolves

    @property
    def T_world_grasp_target(self) -> np.ndarray | None:
        """The chosen grasp pose (None if no grasp pose is reachable)."""
        return self._grasp.T_grasp

    def _enter(self, phase: str) -> None:
        self.phase, self._phase_t0 = phase, self.robot.time_s()
        self.events.append((self._phase_t0, phase))

    def _fail(self, cause: str) -> None:
        self.failure = cause
        self._enter("failed")
        self.events[-1] = (self._phase_t0, f"failed: {cause}")

    # --- the loop ---------------------------------------------------------------------------------

    def cycle(self) -> None:
        """One control cycle: read, decide, command, and let ``dt`` pass on the robot."""
        dt = self.config.dt_s
        if not self.finished:
            q_prev = self.q_cmd
            q_meas = np.asarray(self.robot.joint_positions(), dtype=float)
            if self.phase == "open":
                self._cycle_open(q_meas)
            else:
                self.q_cmd, next_phase = self._grasp.step(self.q_cmd, q_meas)
                if next_phase == "open":
                    self._start_opening(q_meas)
                elif next_phase in FAILURES:
                    self._fail(next_phase)
                elif next_phase is not None:
                    self._enter(next_phase)
            speed = float(np.max(np.abs(self.q_cmd - q_prev))) / dt
            self.max_setpoint_speed_rad_s = max(self.max_setpoint_speed_rad_s, speed)
            self.robot.command_joint_positions(self.q_cmd)
        self.robot.step(dt)

    # --- opening ----------------------------------------------------------------------------------

    def _start_opening(self, q_meas: np.ndarray) -> None:
        """Soften the arm, take the measured grasp as theta = 0 and start the schedule."""
        self.robot.set_stiffness(np.asarray(self.config.opening_stiffness_nm_rad))
        self.q_cmd = np.clip(q_meas, self.config.ik.lower_rad, self.config.ik.upper_rad)
        self.ik.set_posture(self.q_cmd)
        self.T_world_grasp0 = self.kinematics.T_world_grasp(q_meas)
        self._enter("open")
        self._last_history_t = -math.inf
        self._best_displacement, self._best_t = 0.0, self._phase_t0
        self._resume_displacement = 0.0  # the displacement and grasp pose when the opening (re)started
        self._T_resume = self.T_world_grasp0
        self._tracking_bad_since: float | None = None
        self._offer(self.T_world_grasp0)

    def _offer(self, T_world_grasp: np.ndarray) -> bool:
        if self.estimator.position_only:
            return self.estimator.add_position(T_world_grasp[:3, 3], self.robot.time_s())
        return self.estimator.add_pose(gtsam.Pose3(T_world_grasp), self.robot.time_s())

    def _current_twist(self, T_world_grasp: np.ndarray) -> tuple[np.ndarray, str]:
        """The estimator's twist, oriented to open; the fallback before an estimate or when it says rigid."""
        xi = self.estimator.twist_world()
        if xi is None or twist_joint_type(xi) is JointType.RIGID:
            return self.fallback_twist, self._fallback_source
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
            event = self._supervisor.check(self.estimator)
            if event is not None:
                self.events.append((t, event))
        self.estimator_cpu_s += time.process_time() - start
        if self._exploration is not None and self._cycle_probe(t, T_world_grasp):
            if selected and not self.finished and t - self._last_history_t >= self.config.history_period_s:
                self._log(t)
            return
        start = time.process_time()
        xi, source = self._current_twist(T_world_grasp)
        self.estimator_cpu_s += time.process_time() - start
        theta_measured = measured_progress(xi, self.T_world_grasp0, T_world_grasp)
        rate, limit, lead = self._schedule_units(xi, T_world_grasp[:3, 3])
        if self._schedule is None:
            # After an exploration, restart from the progress the probe made along the new guess.
            theta0 = max(theta_measured, 0.0) if self.explorations else 0.0
            self._schedule = OpeningSchedule(rate, limit, lead, reverse=self.config.close_after_opening, theta=theta0)
        else:
            changed_unit = twist_joint_type(xi) is not twist_joint_type(self.xi_world)
            self._schedule.reconfigure(rate, limit, lead)
            if changed_unit:
                self._schedule.rebase(theta_measured)
        self.xi_world, self.twist_source, self.theta_measured = xi, source, theta_measured
        self._check_stall(t, T_world_grasp, lead)
        if self._exploration is not None or self.finished:
            return
        if self._schedule.finished:
            if not self._type_changes_on_resolve(t):
                self._enter("done")
            return
        self.theta_target = self._schedule.step(theta_measured, dt)
        T_target = target_pose(xi, self.theta_target, self.T_world_grasp0)
        self._track(t, T_target, T_world_grasp)
        if selected and t - self._last_history_t >= self.config.history_period_s:
            self._log(t)

    def _track(self, t: float, T_target: np.ndarray, T_world_grasp: np.ndarray) -> None:
        """One IK step towards ``T_target`` (its rotation partly following the measurement: ``free_rotation``)."""
        fraction = self.config.planned_rotation_fraction
        if fraction != (1.0, 1.0, 1.0):
            T_target = follow_measured_rotation(T_target, T_world_grasp, fraction)
        self.q_cmd = self.ik.step(self.q_cmd, T_target, self.config.dt_s)
        self._check_tracking(t, T_target)

    def _check_stall(self, t: float, T_world_grasp: np.ndarray, lead: float) -> None:
        """Explore when nothing moves (see ``OpeningConfig.explore``); else turn back at an end stop, or
        give up (``no_motion``) if the object never moved."""
        c = self.config
        displacement = float(np.linalg.norm(T_world_grasp[:3, 3] - self.T_world_grasp0[:3, 3]))
        direction = self._schedule.direction
        gained = displacement - self._best_displacement if direction >= 0 else self._best_displacement - displacement
        if gained > c.stall_progress_m:
            self._best_displacement, self._best_t = displacement, t
            return
        stalled_s = t - self._best_t
        no_motion = self._best_displacement - self._resume_displacement < c.no_motion_m
        leading = self._schedule.theta - self.theta_measured >= 0.5 * lead
        if c.explore and direction == 1 and leading and stalled_s >= c.explore_after_s \
                and self.explorations < c.max_explorations and (no_motion or self.twist_source != "estimate"):
            self._start_exploring(t, T_world_grasp, stalled_s)
            return
        if stalled_s < c.stall_time_s or direction == 0:
            return
        if direction == 1 and self._best_displacement < c.no_motion_m:
            self._fail("no_motion")
        elif direction == 1:
            self.events.append((t, "end stop: turning back" if c.close_after_opening else "end stop"))
            self._schedule.turn_back()
            self._best_t = t
        else:
            self._schedule.direction = 0

    # --- exploration ------------------------------------------------------------------------------

    def _type_changes_on_resolve(self, t: float) -> bool:
        """Whether the supervisor's check before stopping re-solved to another joint type (then open on)."""
        start = time.process_time()
        event = self._supervisor.check_before_stop(self.estimator, self.xi_world)
        self.estimator_cpu_s += time.process_time() - start
        if event is None:
            return False
        self.events.append((t, event))
        self._schedule.direction = 1
        return True

    def _start_exploring(self, t: float, T_world_grasp: np.ndarray, stalled_s: float) -> None:
        """Release the pull and start probing (see the module docstring and ``probe_directions``)."""
        guess_velocity = point_velocity(self.xi_world, T_world_grasp[:3, 3])
        # Little or nothing moved since the opening (re)started: the part's axes are the grasp's then.
        self._exploration = Exploration(T_world_grasp, self.kinematics.T_world_grasp(self.q_cmd), guess_velocity,
                                        self.config, t, R_world_part_tcp=self._T_resume[:3, :3])
        self.explorations += 1
        self.events.append((t, f"explore: no progress along the {self.twist_source} guess for {stalled_s:.1f} s; "
                               f"probing {len(self._exploration.directions)} directions by "
                               f"{100 * self.config.probe_distance_m:.1f} cm"))

    def _cycle_probe(self, t: float, T_world_grasp: np.ndarray) -> bool:
        """One probing cycle; False when the probe found a free direction and the opening resumes now."""
        state = self._exploration.update(t, T_world_grasp[:3, 3])
        self.twist_source = "exploring"
        if state == "probing":
            self._track(t, self._exploration.target(t + self.config.dt_s), T_world_grasp)
            return True
        exploration, self._exploration = self._exploration, None
        probe = exploration.probe
        self.exploration_time_s += t - exploration.t0
        if state == "exhausted":
            best = 1000 * max(probe.best_progress_m)
            self.events.append((t, f"explore: no direction moved the part (best {best:.1f} mm)"))
            self._fail("no_motion")
            return True
        k, u = probe.found_index, probe.found
        self.events.append((t, f"explore: the grasp followed direction {k + 1}/{len(probe.directions)} "
                               f"({', '.join(f'{v:+.2f}' for v in u)}) by {1000 * probe.best_progress_m[k]:.0f} mm "
                               f"in {t - exploration.t0:.1f} s; opening with the latest estimate"))
        # Until the estimator (which saw the motion) has an estimate, translate along what moved.
        self.fallback_twist, self._fallback_source = np.concatenate([np.zeros(3), u]), "explored"
        displacement = float(np.linalg.norm(T_world_grasp[:3, 3] - self.T_world_grasp0[:3, 3]))
        self._best_displacement = self._resume_displacement = displacement
        self._T_resume = np.array(T_world_grasp, dtype=float)
        self._best_t = t
        self._schedule = None
        return False

    # --- supervision ------------------------------------------------------------------------------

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
