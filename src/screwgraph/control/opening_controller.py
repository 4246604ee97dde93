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

This module is the phase machine; each phase's logic lives with its concept. Phases (:data:`PHASES`):
``approach`` (a joint-space motion with a smooth time law to the pre-grasp configuration,
``pregrasp_distance_m`` in front of the handle along its z, or less where the elbow's range does not
allow it), ``insert`` (a straight TCP line onto the bar, IK every cycle), ``close_gripper`` (squeeze; a
gripper that closes on nothing or jams fails the grasp): :class:`~screwgraph.control.grasp_motions.GraspSequence`;
``open`` (the closed loop above, compliant, exploring when the guess moves nothing):
:class:`~screwgraph.control.compliant_opening.CompliantOpening`; then ``done`` or ``failed`` (with a
:attr:`OpeningController.failure` cause, one of :data:`FAILURES`). The approach is planned before the
first cycle (:func:`~screwgraph.control.grasp_motions.plan_grasp`): IK is solved for the grasp and walked
back along the approach axis, so the pre-grasp configuration is known to lead straight onto the bar. A
phase's ``step`` returns the set point and, when it ends, what comes next; only this module changes the
phase, so :attr:`OpeningController.events` records every change once.

Compliance: the approach runs stiff (``approach_stiffness_nm_rad``, the robot's defaults) for accurate
positioning; the opening runs soft (see :mod:`screwgraph.control.compliant_opening` for why).
"""

from __future__ import annotations

import numpy as np

from screwgraph.control.compliant_opening import CompliantOpening
from screwgraph.control.differential_ik import DifferentialIK
from screwgraph.control.grasp_motions import GraspSequence
from screwgraph.control.grasp_tilt import GraspTilt
from screwgraph.control.opening_config import OpeningConfig
from screwgraph.control.prior_source import PriorGuess
from screwgraph.control.robot_kinematics import RobotKinematics
from screwgraph.control.twist_choice import TwistChoice
from screwgraph.errors import InputError
from screwgraph.estimation.online_estimator import OnlineArticulationEstimator
from screwgraph.robot_interface import RobotInterface

__all__ = ["FAILURES", "PHASES", "OpeningController"]

PHASES = ("approach", "insert", "close_gripper", "open", "done", "failed")
FAILURES = ("unreachable", "grasp_failed", "no_motion")


def _opening_state(name: str, doc: str) -> property:
    """A read-only view of the ``open`` phase's attribute ``name`` (its initial value before the opening)."""
    return property(lambda self: getattr(self._opening, name), doc=doc)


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
        grasp_tilt: the grasp turned against a flap's opening, with the gripper opened only so wide
            (:mod:`~screwgraph.control.grasp_tilt`; the base placement chooses it), or None: straight.

    Call :meth:`cycle` repeatedly (each call lets ``1 / control_rate_hz`` seconds pass on the robot) until
    :attr:`finished`; :attr:`phase`, :attr:`failure`, :attr:`events` and :attr:`history` tell what happened.
    :attr:`twist_source` is what the last opening cycle followed: ``estimate``, ``prior``, ``pull_back``,
    ``explored`` (a translation along the direction exploration found) or ``exploring`` (probing; then
    :attr:`exploring` is True and :attr:`xi_world` is the guess that stalled).
    """

    def __init__(self, robot: RobotInterface, T_world_handle: np.ndarray, kinematics: RobotKinematics,
                 estimator: OnlineArticulationEstimator | None = None, prior: PriorGuess | None = None,
                 config: OpeningConfig = OpeningConfig(), grasp_tilt: GraspTilt | None = None):
        T_world_handle = np.asarray(T_world_handle, dtype=float)
        if T_world_handle.shape != (4, 4) or not np.all(np.isfinite(T_world_handle)):
            raise InputError(f"T_world_handle must be a finite 4x4 matrix, got shape {T_world_handle.shape}")
        self.robot, self.kinematics, self.config = robot, kinematics, config
        self.T_world_handle = T_world_handle
        self.prior = prior
        self.estimator = OnlineArticulationEstimator(prior=None if prior is None else prior.prior) \
            if estimator is None else estimator
        self.ik = DifferentialIK(kinematics, config.ik)
        self.phase = "approach"
        self.failure: str | None = None
        self.events: list[tuple[float, str]] = []
        self.q_cmd = np.asarray(robot.joint_positions(), dtype=float)
        self.max_setpoint_speed_rad_s = 0.0
        #: (phase, set point) of every cycle from the insertion on: the path the grasp and the opening took,
        #: which :class:`~screwgraph.control.return_and_release.ReturnAndRelease` retraces.
        self.setpoints: list[tuple[str, np.ndarray]] = []
        self._opening = CompliantOpening(robot, kinematics, self.ik, self.estimator,
                                         TwistChoice.from_prior(prior, T_world_handle), config, self.events)
        self._phase_t0 = robot.time_s()
        robot.set_stiffness(np.asarray(config.approach_stiffness_nm_rad))
        self.grasp_tilt = grasp_tilt
        if grasp_tilt is None:
            robot.set_gripper(False)
        else:
            robot.set_gripper(False, open_width_m=grasp_tilt.open_width_m)
        self._grasp = GraspSequence(robot, kinematics, self.ik, T_world_handle, config, self.q_cmd,
                                    tilt=grasp_tilt)
        self.pregrasp_distance_m = self._grasp.pregrasp_distance_m
        if self._grasp.T_grasp is None:
            self._fail("unreachable")
        else:
            self._enter("approach")

    # --- state ------------------------------------------------------------------------------------

    T_world_grasp0 = _opening_state("T_world_grasp0", "The measured grasp pose at theta = 0 (None before the opening).")
    xi_world = _opening_state("xi_world", "The twist the last opening cycle followed (None before the opening).")
    twist_source = _opening_state("twist_source", "What the last opening cycle followed (see the class docstring).")
    theta_measured = _opening_state("theta_measured", "The measured progress along :attr:`xi_world`.")
    theta_target = _opening_state("theta_target", "The schedule's last set point theta.")
    exploring = _opening_state("exploring", "Whether the opening is probing for a free direction.")
    explorations = _opening_state("explorations", "Explorations started.")
    exploration_time_s = _opening_state("exploration_time_s", "The simulated seconds spent probing.")
    history = _opening_state("history", "The estimate every ``history_period_s`` of the opening, as plain dicts.")

    @property
    def fallback_twist(self) -> np.ndarray:
        """The guess the opening follows without an estimate: the prior's, the pull-back or the explored one."""
        return self._opening.twist.fallback_twist

    @property
    def estimator_cpu_s(self) -> float:
        """CPU seconds spent in the estimator's calls (add_pose, twist_world, re-solves, logging)."""
        return self._opening.estimator_cpu.total_s

    @property
    def forced_resolves(self) -> int:
        """Batch re-solves the estimate supervisor asked for."""
        return self._opening.supervisor.forced_resolves

    @property
    def finished(self) -> bool:
        return self.phase in ("done", "failed")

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
            phase = self._opening if self.phase == "open" else self._grasp
            stepped = self.phase
            self.q_cmd, next_phase = phase.step(self.q_cmd, q_meas)
            if stepped != "approach":
                self.setpoints.append((stepped, np.array(self.q_cmd, dtype=float)))
            if next_phase == "open":
                self._enter("open")
                self.q_cmd = self._opening.start(q_meas, self.q_cmd)
            elif next_phase in FAILURES:
                self._fail(next_phase)
            elif next_phase is not None:
                self._enter(next_phase)
            speed = float(np.max(np.abs(self.q_cmd - q_prev))) / dt
            self.max_setpoint_speed_rad_s = max(self.max_setpoint_speed_rad_s, speed)
            self.robot.command_joint_positions(self.q_cmd)
        self.robot.step(dt)
