"""Scoring one trial (:func:`~screwgraph.trials.open_trial.run_trial`) with the simulator.

:func:`trial_target` gives the opening to reach, :func:`estimated_opening` the opening along the final
estimate when the true joint is unknown, ``TrialScorer`` counts joint-range and speed violations and watches
the grasp (slip, loss) once per control cycle, and ``final_tangent_similarity`` is the final estimate's tangent
similarity against the true joint over ``[0, target]``.

Target: hinged fronts must open at least ``min(target_rad, target_travel_fraction x range)`` (60 deg,
or 80 % of a shorter range); drawers and sliders ``min(target_m, target_travel_fraction x travel)`` (25 cm
or 80 % of the travel). For an object whose joint is unknown (no ``object_joint``), the opening is the
estimated one: how far the measured grasp moved along the final estimate (the largest value reached), the
target then being set by the estimated type (``target_rad`` or ``target_m``).
"""

from __future__ import annotations

import numpy as np

from screwgraph.control.opening_controller import OpeningController
from screwgraph.control.opening_schedule import measured_progress
from screwgraph.metrics import tangent_similarity
from screwgraph.screw import JointType
from screwgraph.trials.joint_limit_watch import JointLimitWatch
from screwgraph.trials.trial_config import TrialConfig
from screwgraph.world.sim_world import SimWorld


def trial_target(world: SimWorld, front: str, config: TrialConfig,
                 estimated_type: JointType | None = None) -> tuple[float, str]:
    """(target opening, unit) of ``front``: see the module docstring.

    ``estimated_type`` sets the unit when the front's joint is unknown (rad unless prismatic).
    """
    joint_type = world.front_joint_type(front)
    if joint_type is None:
        return (config.target_m, "m") if estimated_type is JointType.PRISMATIC else (config.target_rad, "rad")
    travel = world.front_range(front)[1]
    if joint_type is JointType.REVOLUTE:
        return min(config.target_rad, config.target_travel_fraction * travel), "rad"
    return min(config.target_m, config.target_travel_fraction * travel), "m"


def estimated_opening(estimate, T_world_grasp0: np.ndarray | None, poses_world: list) -> tuple[float, float]:
    """(largest, last) progress of the measured grasp poses along the estimated joint, from ``T_world_grasp0``.

    Oriented so that the pose farthest from the start has positive progress; (0, 0) without a moving
    estimate or without poses.
    """
    if estimate is None or estimate.joint_type is JointType.RIGID or T_world_grasp0 is None or not poses_world:
        return 0.0, 0.0
    xi = np.asarray(estimate.twist_world, dtype=float)
    progress = np.array([measured_progress(xi, T_world_grasp0, T) for T in poses_world])
    farthest = int(np.argmax([np.linalg.norm(T[:3, 3] - T_world_grasp0[:3, 3]) for T in poses_world]))
    if progress[farthest] < 0.0:
        progress = -progress
    return max(0.0, float(progress.max())), float(progress[-1])


class TrialScorer:
    """Counts violations and watches the grasp, once per control cycle."""

    def __init__(self, world: SimWorld, front: str, config: TrialConfig):
        self.world, self.front, self.config = world, front, config
        self.truth_known = world.front_joint_type(front) is not None
        self.poses_world: list[np.ndarray] = []  # measured grasp poses while opening (for an unknown joint)
        self.joint_limits = JointLimitWatch()
        self.opened = 0.0
        self.slipped = self.grasp_lost = False
        self._distance0: float | None = None
        self._off_since: float | None = None

    def update(self, controller: OpeningController, q_cmd_prev: np.ndarray) -> None:
        q = self.watch_arm(controller.q_cmd, q_cmd_prev, controller.config.dt_s)
        if not self.truth_known and controller.phase == "open":
            self.poses_world.append(controller.kinematics.T_world_grasp(q))
        if controller.phase in ("open", "done"):
            self._watch_grasp(self.world.robot.time_s())

    def watch_arm(self, q_cmd: np.ndarray, q_cmd_prev: np.ndarray, dt: float) -> np.ndarray:
        """Count this cycle's joint-range and speed violations (of any motion of the arm); the joint angles."""
        robot = self.world.robot
        q, qdot = robot.joint_positions(), robot.joint_velocities()
        self.joint_limits.observe(q, qdot, q_cmd, q_cmd_prev, dt)
        if self.truth_known:
            self.opened = max(self.opened, self.world.front_opening(self.front))
        return q

    def rebind(self, world: SimWorld) -> None:
        """Go on scoring in ``world`` (the platform moved, the parts as they were) for a second stance: the
        violation counts carry on; the opening is scored afresh (the part was carried back closed: what
        counts is what the second stance opens), and the grasp is watched afresh from the next grasp."""
        self.world, self._distance0, self._off_since = world, None, None
        self.opened, self.poses_world = 0.0, []

    def _watch_grasp(self, t: float) -> None:
        check = self.world.grasp_check(self.front)
        if self._distance0 is None:
            self._distance0 = check.tcp_to_handle_m
        if check.tcp_to_handle_m - self._distance0 > self.config.slip_distance_m:
            self.slipped = True
        if check.both_pads_touching:
            self._off_since = None
        elif self._off_since is None:
            self._off_since = t
        elif t - self._off_since > self.config.grasp_lost_time_s:
            self.grasp_lost = True


def final_tangent_similarity(estimate, truth, target: float) -> float:
    if truth is None:
        return float("nan")
    if estimate is None or estimate.joint_type is JointType.RIGID:
        return float("nan") if estimate is None else 0.0
    return tangent_similarity(estimate.twist_world, truth.grasp_position, truth.grasp_velocity, target)
