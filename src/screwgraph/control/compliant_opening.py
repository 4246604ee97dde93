"""The controller's ``open`` phase: follow the latest estimate in compliant mode, feeding the estimator.

One cycle (:meth:`CompliantOpening.step`): the measured grasp pose (forward kinematics of the encoders,
never the simulator's object state) goes to the estimator; the twist to follow is the estimate or a
fallback guess (:mod:`screwgraph.control.twist_choice`); the anchored schedule
(:mod:`screwgraph.control.opening_schedule`) gives the next ``theta`` and the set point
``Exp(xi theta) @ T_world_grasp0``, which one IK step tracks.

Compliance: the opening runs soft (``opening_stiffness_nm_rad``, about a third of the approach's). When
the estimate is wrong, the set point pulls the grasp off the object's true path; a soft arm gives way to
the articulation instead of fighting it, so the grasp point moves along the true path (the motion the
estimator learns from), and the internal force that would make the fingers slip stays small. The
anchored schedule keeps the set point at most ``max_lead_m`` ahead along the estimated path, which bounds
the opening force to about (Cartesian stiffness, a few hundred N/m) x (lead, 3 cm): 10-20 N, enough for
the default fronts (friction, damping and a flap's weight) and well inside the gripper's 140 N grip.

Exploration (the paper's future work; :mod:`screwgraph.control.exploration`): compliance only helps when
the guess has a component along the true motion. A guess orthogonal to it (a sliding door pulled along
its normal, as a drawer or a hinge would be) moves nothing, and the estimator gets no data. When the grasp
stalls while the set point leads (:mod:`screwgraph.control.stall_watch`), the phase releases the pull and
probes: small out-and-back set-point strokes in the front plane (least aligned with the stalled guess
first), the arm's impedance letting the part's constraint pick the free direction. The measured grasp goes
to the estimator all along; the first direction the grasp follows becomes the fallback guess, and the
opening resumes with the latest estimate. Each step is an event (``explore: ...``).

The phase ends ``done`` (the schedule finished), ``no_motion`` (nothing moved, even when probing) or
``unreachable`` (the IK set point stays off its target, or the grasp stalls while it lags the target
by more than ``end_stop_tracking_m``: the arm, not the part, has stopped).
"""

from __future__ import annotations

import math

import gtsam
import numpy as np

from screwgraph.control.cpu_stopwatch import CpuStopwatch
from screwgraph.control.differential_ik import DifferentialIK, pose_error, step_towards
from screwgraph.control.estimate_supervisor import EstimateSupervisor
from screwgraph.control.exploration import Exploration
from screwgraph.control.grasp_motions import follow_measured_rotation
from screwgraph.control.opening_config import OpeningConfig
from screwgraph.control.opening_schedule import OpeningSchedule, measured_progress, target_pose, twist_joint_type
from screwgraph.control.robot_kinematics import RobotKinematics
from screwgraph.control.stall_watch import StallWatch
from screwgraph.control.twist_choice import TwistChoice, schedule_units, twist_directions_differ
from screwgraph.estimation.online_estimator import OnlineArticulationEstimator
from screwgraph.robot_interface import RobotInterface
from screwgraph.robots.iiwa14 import JOINT_LIMITS
from screwgraph.screw import JointType, point_velocity


def stiffness_near_range_ends(q_meas: np.ndarray, config: OpeningConfig, soft=None) -> np.ndarray:
    """Per-joint stiffness for measured joints ``q_meas`` (N m/rad): the opening's (or ``soft``), rising
    linearly to the approach's from ``stiffen_within_rad`` to the IK's margin from a range's end."""
    q = np.asarray(q_meas, dtype=float)
    room = np.minimum(q - JOINT_LIMITS.lower_rad, JOINT_LIMITS.upper_rad - q)
    start, full = config.stiffen_within_rad, config.ik.limit_margin_rad
    weight = np.clip((start - room) / (start - full), 0.0, 1.0)
    soft = np.asarray(config.opening_stiffness_nm_rad if soft is None else soft, dtype=float)
    stiff = np.maximum(np.asarray(config.approach_stiffness_nm_rad, dtype=float), soft)
    return soft + weight * (stiff - soft)


#: ``OpeningConfig.stiffen_before_end_stop`` applies below this fraction of the turn-back (56 of 70 deg):
#: the top, bottom and left-door trials of campaign seed 13 that met an end stop past their target met it
#: at 61-73 deg (the part's opening), and pressing an end stop harder only risks the grasp.
STIFFEN_BELOW_FRACTION = 0.8


class CompliantOpening:
    """The ``open`` phase. :meth:`start` it on the grasp, then :meth:`step` it once per control cycle.

    Args:
        robot, kinematics, ik, config: the controller's.
        estimator: receives every measured grasp pose.
        twist: the fallback guess (and the choice between it and the estimate).
        events: the controller's event list, appended to as ``(t, text)``.

    :attr:`estimator_cpu` sums the CPU time of the estimator's calls (except the grasp pose offered at
    :meth:`start`), :attr:`history` the estimate every ``history_period_s``.
    """

    def __init__(self, robot: RobotInterface, kinematics: RobotKinematics, ik: DifferentialIK,
                 estimator: OnlineArticulationEstimator, twist: TwistChoice, config: OpeningConfig,
                 events: list[tuple[float, str]]):
        self.robot, self.kinematics, self.ik, self.config = robot, kinematics, ik, config
        self.estimator, self.twist, self.events = estimator, twist, events
        self.history: list[dict] = []
        self.estimator_cpu = CpuStopwatch()
        self.supervisor = EstimateSupervisor(config)
        self.T_world_grasp0: np.ndarray | None = None
        self.xi_world: np.ndarray | None = None  # the twist the last cycle followed
        self.twist_source = "none"
        self.theta_measured = 0.0
        self.theta_target = 0.0
        #: Explorations started, and the simulated seconds spent probing.
        self.explorations = 0
        self.exploration_time_s = 0.0
        #: Whether an exhausted exploration has re-solved the estimate (once per opening).
        self.resolved_after_probing = False
        self.q_cmd: np.ndarray | None = None
        #: How far the IK's own pose was from the last set point (m).
        self.tracking_error_m = 0.0
        self._outcome: str | None = None
        self._schedule: OpeningSchedule | None = None
        self._exploration: Exploration | None = None
        self._stall: StallWatch | None = None
        #: The opening's stiffness away from the joints' range ends: the approach's after a first stall
        #: (``OpeningConfig.stiffen_before_end_stop``).
        self._base_stiffness = np.asarray(config.opening_stiffness_nm_rad, dtype=float)
        self.stiffened_for_stall = False

    @property
    def exploring(self) -> bool:
        return self._exploration is not None

    def start(self, q_meas: np.ndarray, q_cmd: np.ndarray | None = None) -> np.ndarray:
        """Soften the arm and take the measured grasp as theta = 0; returns the set point to hold.

        The set point moves to the measured joints, which the squeeze has deflected, so that the soft arm
        does not pull the grasp back; from the last set point ``q_cmd`` (when given) it moves there no
        faster than the IK's joint speeds, the rest of the way in the cycles that follow (the IK's target
        is the measured grasp). A jump there in one cycle ran joint 6 at 1.10 times its datasheet speed
        (campaign seed 14 #110, a grasp turned 60 deg about its bar).
        """
        self._stiffness = np.asarray(self.config.opening_stiffness_nm_rad, dtype=float)
        self.robot.set_stiffness(self._stiffness)
        q_rest = np.clip(q_meas, self.config.ik.lower_rad, self.config.ik.upper_rad)
        self.ik.set_posture(q_rest)
        self.q_cmd = q_rest if q_cmd is None else step_towards(q_cmd, q_rest, self.config.ik, self.config.dt_s)
        self.T_world_grasp0 = self.kinematics.T_world_grasp(q_meas)
        self._last_history_t = -math.inf
        self._stall = StallWatch(self.T_world_grasp0, self.robot.time_s(), self.config)
        self._tracking_bad_since: float | None = None
        self._offer(self.T_world_grasp0)
        return self.q_cmd

    def step(self, q_cmd: np.ndarray, q_meas: np.ndarray) -> tuple[np.ndarray, str | None]:
        """The next set point, and how the phase ended if it did: ``done``, ``no_motion`` or ``unreachable``."""
        self.q_cmd = q_cmd
        self._cycle(q_meas)
        return self.q_cmd, self._outcome

    def _offer(self, T_world_grasp: np.ndarray) -> bool:
        if self.estimator.position_only:
            return self.estimator.add_position(T_world_grasp[:3, 3], self.robot.time_s())
        return self.estimator.add_pose(gtsam.Pose3(T_world_grasp), self.robot.time_s())

    def _stiffen_near_range_ends(self, q_meas: np.ndarray) -> None:
        """The soft end stop (``OpeningConfig.stiffen_within_rad``): stiffer joints near their ranges' ends."""
        stiffness = stiffness_near_range_ends(q_meas, self.config, soft=self._base_stiffness)
        if not np.array_equal(stiffness, self._stiffness):
            self._stiffness = stiffness
            self.robot.set_stiffness(stiffness)

    def _cycle(self, q_meas: np.ndarray) -> None:
        t, dt = self.robot.time_s(), self.config.dt_s
        self._stiffen_near_range_ends(q_meas)
        T_world_grasp = self.kinematics.T_world_grasp(q_meas)
        with self.estimator_cpu:
            selected = self._offer(T_world_grasp)
            if selected and self.config.resolve_on_mismatch:
                event = self.supervisor.check(self.estimator)
                if event is not None:
                    self.events.append((t, event))
        if self._exploration is not None and self._cycle_probe(t, T_world_grasp, q_meas):
            if selected and self._outcome is None and t - self._last_history_t >= self.config.history_period_s:
                self._log(t)
            return
        with self.estimator_cpu:
            xi, source = self.twist.choose(self.estimator, self.T_world_grasp0, T_world_grasp)
        theta_measured = measured_progress(xi, self.T_world_grasp0, T_world_grasp)
        rate, limit, lead = schedule_units(xi, T_world_grasp[:3, 3], self.config)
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
        if self._exploration is not None or self._outcome is not None:
            return
        if self._schedule.finished:
            if not self._type_changes_on_resolve(t):
                self._outcome = "done"
            return
        self.theta_target = self._schedule.step(theta_measured, dt)
        T_target = target_pose(xi, self.theta_target, self.T_world_grasp0)
        self._track(t, T_target, T_world_grasp, q_meas)
        if selected and t - self._last_history_t >= self.config.history_period_s:
            self._log(t)

    def _track(self, t: float, T_target: np.ndarray, T_world_grasp: np.ndarray, q_meas: np.ndarray) -> None:
        """One IK step towards ``T_target`` (its rotation partly following the measurement: ``free_rotation``)."""
        fraction = self.config.planned_rotation_fraction
        if fraction != (1.0, 1.0, 1.0):
            T_target = follow_measured_rotation(T_target, T_world_grasp, fraction)
        # Given the measurement, the IK keeps the deflected joints inside their ranges, not only the set point.
        self.q_cmd = self.ik.step(self.q_cmd, T_target, self.config.dt_s, q_measured=q_meas)
        self._check_tracking(t, T_target)

    def _check_tracking(self, t: float, T_target: np.ndarray) -> None:
        """``unreachable`` once the IK set point has stayed off its target for ``tracking_timeout_s``."""
        distance, _ = pose_error(self.kinematics.T_world_grasp(self.q_cmd), T_target)
        self.tracking_error_m = distance
        if distance <= self.config.tracking_limit_m:
            self._tracking_bad_since = None
        elif self._tracking_bad_since is None:
            self._tracking_bad_since = t
        elif t - self._tracking_bad_since > self.config.tracking_timeout_s:
            self._end_unreachable(t)

    def _check_stall(self, t: float, T_world_grasp: np.ndarray, lead: float) -> None:
        """Act on the stall watch's verdict (see :mod:`screwgraph.control.stall_watch`)."""
        c = self.config
        verdict = self._stall.check(t, T_world_grasp, self._schedule.direction,
                                    leading=self._schedule.theta - self.theta_measured >= 0.5 * lead,
                                    can_explore=c.explore and self.explorations < c.max_explorations,
                                    on_estimate=self.twist_source == "estimate")
        if verdict == "explore":
            self._start_exploring(t, T_world_grasp)
        elif verdict == "no_motion":
            self._outcome = "no_motion"
        elif verdict == "end_stop" and self.tracking_error_m > c.end_stop_tracking_m:
            # At an end stop the part holds the grasp back, not the arm: the set point itself stays
            # reachable. Here the IK's own pose lags its set point, so the arm is at the edge of its
            # workspace (a straight elbow or a joint at its limit): measured on campaign flaps, 1-2 cm.
            self.events.append((t, f"stalled with the arm {100 * self.tracking_error_m:.1f} cm short of its set "
                                   "point: the path leaves the workspace"))
            self._end_unreachable(t)
        elif verdict == "end_stop" and c.stiffen_before_end_stop and not self.stiffened_for_stall \
                and self._schedule.direction == 1 and twist_joint_type(self.xi_world) is JointType.REVOLUTE \
                and self.theta_measured < STIFFEN_BELOW_FRACTION * c.open_limit_rad:
            self.stiffened_for_stall = True
            self._base_stiffness = np.maximum(np.asarray(c.approach_stiffness_nm_rad, dtype=float),
                                              self._base_stiffness)
            self.events.append((t, f"stalled after {100 * self._stall.best_m:.0f} cm: pushing at the approach's "
                                   "stiffness before taking it for the end stop"))
        elif verdict == "end_stop":
            self.events.append((t, "end stop: turning back" if c.close_after_opening else "end stop"))
            self._schedule.turn_back()
        elif verdict == "closed":
            self._schedule.direction = 0

    def _end_unreachable(self, t: float) -> None:
        """End ``unreachable``, with the estimate re-solved in batch for what comes next (the supervisor's)."""
        self._outcome = "unreachable"
        with self.estimator_cpu:
            event = self.supervisor.resolve_at_workspace_edge(self.estimator)
        if event is not None:
            self.events.append((t, event))

    def _type_changes_on_resolve(self, t: float) -> bool:
        """Whether the supervisor's check before stopping re-solved to another joint type (then open on)."""
        with self.estimator_cpu:
            event = self.supervisor.check_before_stop(self.estimator, self.xi_world)
        if event is None:
            return False
        self.events.append((t, event))
        self._schedule.direction = 1
        return True

    # --- exploration ------------------------------------------------------------------------------

    def _start_exploring(self, t: float, T_world_grasp: np.ndarray) -> None:
        """Release the pull and start probing (see the module docstring and ``probe_directions``)."""
        guess_velocity = point_velocity(self.xi_world, T_world_grasp[:3, 3])
        # Little or nothing moved since the opening (re)started: the part's axes are the grasp's then.
        self._exploration = Exploration(T_world_grasp, self.kinematics.T_world_grasp(self.q_cmd), guess_velocity,
                                        self.config, t, R_world_part_tcp=self._stall.T_resume[:3, :3],
                                        moved_world=T_world_grasp[:3, 3] - self.T_world_grasp0[:3, 3])
        self.explorations += 1
        self.events.append((t, f"explore: no progress along the {self.twist_source} guess for "
                               f"{self._stall.stalled_s:.1f} s; probing {len(self._exploration.directions)} "
                               f"directions by {100 * self.config.probe_distance_m:.1f} cm"))

    def _cycle_probe(self, t: float, T_world_grasp: np.ndarray, q_meas: np.ndarray) -> bool:
        """One probing cycle; False when the probe found a free direction and the opening resumes now."""
        state = self._exploration.update(t, T_world_grasp[:3, 3])
        self.twist_source = "exploring"
        if state == "probing":
            self._track(t, self._exploration.target(t + self.config.dt_s), T_world_grasp, q_meas)
            return True
        exploration, self._exploration = self._exploration, None
        probe = exploration.probe
        self.exploration_time_s += t - exploration.t0
        if state == "exhausted":
            best = 1000 * max(probe.best_progress_m)
            self.events.append((t, f"explore: no direction moved the part (best {best:.1f} mm)"))
            if self._resolve_after_probing(t, T_world_grasp):
                return False
            self._outcome = "no_motion"
            return True
        k, u = probe.found_index, probe.found
        self.events.append((t, f"explore: the grasp moved ({', '.join(f'{v:+.2f}' for v in u)}) by "
                               f"{1000 * probe.best_progress_m[k]:.0f} mm during stroke {k + 1}/{len(probe.directions)} "
                               f"in {t - exploration.t0:.1f} s; opening with the latest estimate"))
        # Until the estimator (which saw the motion) has an estimate, translate along what moved.
        self.twist.follow_explored(u, T_world_grasp[:3, 3])
        self._stall.resume(t, T_world_grasp)
        self._schedule = None
        return False

    def _resolve_after_probing(self, t: float, T_world_grasp: np.ndarray) -> bool:
        """After real motion, nothing the probes tried moved the part: re-solve the estimate in batch once,
        and open on if it now says something else (``OpeningConfig.resolve_after_probing_m``).

        Why: on campaign seed 13, #32 (a top flap, the handle 12 cm from the hinge), the online estimate
        turned prismatic after 4 cm of the arc; the pull along the chord stalled, the probes could not lift
        the flap, and the trial ended ``no_motion`` although the batch estimate of the same measurements
        was the hinge (tangent similarity 0.998)."""
        c = self.config
        if self.resolved_after_probing or self._stall.best_m < c.resolve_after_probing_m:
            return False
        self.resolved_after_probing = True
        before = self.xi_world
        with self.estimator_cpu:
            self.estimator.solve_batch()
            xi, _ = self.twist.choose(self.estimator, self.T_world_grasp0, T_world_grasp)
        if not twist_directions_differ(before, xi, T_world_grasp[:3, 3]):
            return False
        self.events.append((t, f"explore: re-solved the {self.estimator.n_measurements} measurements: "
                               f"{twist_joint_type(xi).value} (was {twist_joint_type(before).value}); opening on"))
        self._stall.resume(t, T_world_grasp)
        self._schedule = None
        return True

    # --- the record -------------------------------------------------------------------------------

    def _log(self, t: float) -> None:
        self._last_history_t = t
        with self.estimator_cpu:
            estimate = self.estimator.estimate(covariance=False)
        self.history.append({
            "t": float(t),
            "joint_type": estimate.joint_type.value if estimate is not None else None,
            "twist_source": self.twist_source,
            "twist": [float(v) for v in self.xi_world],
            "theta": float(self.theta_measured),
            "theta_target": float(self.theta_target),
            "type_probabilities": None if estimate is None or estimate.type_probabilities is None
            else {joint_type.value: float(p) for joint_type, p in estimate.type_probabilities.items()},
            "n_measurements": int(self.estimator.n_measurements),
        })
