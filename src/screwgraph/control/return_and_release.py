"""Carry the part back along the way it came, let go and back off the bar: before the robot stands again.

Usage (after an :class:`~screwgraph.control.opening_controller.OpeningController` failed ``unreachable``
while opening)::

    back = ReturnAndRelease(robot, kinematics, controller.setpoints, controller.config)
    while not back.finished:
        back.cycle()
    T_world_grasp_released = back.T_world_grasp_released   # where the grasp let go (encoders, FK)

An opening that leaves the arm's workspace half-way has still taught the estimator the joint. To use that,
the robot lets go and stands where the rest of the path is reachable (:mod:`~screwgraph.trials.restand_step`).
Letting go half-way would leave a part that gravity moves (a flap falls open or shut), so the part is first
carried back: the opening's joint set points (:attr:`OpeningController.setpoints`), replayed in reverse
order one per control cycle, in the opening's compliance, retrace the path in joint space to where the
gripper closed. Phases (:data:`PHASES`): ``return`` (the reversed set points), ``hold`` (``hold_s`` at the
first one, so the compliant arm catches up), ``release`` (the gripper opens, ``config.gripper_close_time_s``),
``back_off`` (the insertion's set points in reverse: the straight line back off the bar), then ``done``.
The replay is as fast as the way out was (the set points kept the datasheet's speeds then); the
insertion's is at the approach's stiffness, as it was.

The pose where the grasp let go (:attr:`ReturnAndRelease.T_world_grasp_released`) is measured from the
encoders: with the estimate, it says where the handle is now without looking.
"""

from __future__ import annotations

import numpy as np

from screwgraph.control.opening_config import OpeningConfig
from screwgraph.control.robot_kinematics import RobotKinematics
from screwgraph.errors import InputError
from screwgraph.robot_interface import RobotInterface

__all__ = ["PHASES", "ReturnAndRelease"]

PHASES = ("return", "hold", "release", "back_off", "done")


class ReturnAndRelease:
    """Retrace the opening's set points, let go, retrace the insertion's: see the module docstring.

    Args:
        robot: the arm, holding the part.
        kinematics: its forward kinematics (for the pose where it lets go).
        setpoints: ``(phase, q)`` of every cycle since the insertion began, in order
            (:attr:`~screwgraph.control.opening_controller.OpeningController.setpoints`); those of
            ``open`` are the way back, those of ``insert`` the way off the bar.
        config: the opening's settings (control rate, stiffnesses, gripper time).
        hold_s: the pause at the start of the opening, before the gripper opens.
        open_width_m: how wide the gripper opens to let go (None: its full stroke); a tilted grasp's width,
            at which its pads clear the face (:mod:`~screwgraph.control.grasp_tilt`).
    """

    def __init__(self, robot: RobotInterface, kinematics: RobotKinematics, setpoints, config: OpeningConfig,
                 hold_s: float = 0.5, open_width_m: float | None = None):
        setpoints = list(setpoints)
        self._way_back = [np.asarray(q, dtype=float) for phase, q in reversed(setpoints) if phase == "open"]
        self._way_off = [np.asarray(q, dtype=float) for phase, q in reversed(setpoints) if phase == "insert"]
        if not self._way_back:
            raise InputError("nothing to retrace: the set points hold no cycle of the opening")
        if not np.isfinite(hold_s) or hold_s < 0.0:
            raise InputError(f"hold_s must be a finite number of seconds of at least 0, got {hold_s!r}")
        self.robot, self.kinematics, self.config = robot, kinematics, config
        self.hold_s, self.open_width_m = float(hold_s), open_width_m
        self.phase = "return"
        self.q_cmd = self._way_back[0]
        self.T_world_grasp_released: np.ndarray | None = None
        self._index, self._phase_t0 = 0, robot.time_s()
        self.events: list[tuple[float, str]] = [(self._phase_t0, "return")]

    @property
    def finished(self) -> bool:
        return self.phase == "done"

    def _enter(self, phase: str) -> None:
        self.phase, self._phase_t0, self._index = phase, self.robot.time_s(), 0
        self.events.append((self._phase_t0, phase))

    def _replay(self, path: list[np.ndarray], then: str) -> None:
        """The phase's next set point of ``path``, or, past its last, phase ``then``."""
        if self._index < len(path):
            self.q_cmd = path[self._index]
            self._index += 1
        else:
            self._enter(then)

    def cycle(self) -> None:
        """One control cycle: the next set point, then ``1 / control_rate_hz`` s on the robot."""
        t, c = self.robot.time_s(), self.config
        if self.phase == "return":
            self._replay(self._way_back, "hold")
        elif self.phase == "hold" and t - self._phase_t0 >= self.hold_s:
            self.T_world_grasp_released = self.kinematics.T_world_grasp(np.asarray(self.robot.joint_positions()))
            self.robot.set_gripper(False, open_width_m=self.open_width_m)
            self._enter("release")
        elif self.phase == "release" and t - self._phase_t0 >= c.gripper_close_time_s:
            self.robot.set_stiffness(np.asarray(c.approach_stiffness_nm_rad))
            self._enter("back_off" if self._way_off else "done")
        elif self.phase == "back_off":
            self._replay(self._way_off, "done")
        if not self.finished:
            self.robot.command_joint_positions(self.q_cmd)
        self.robot.step(c.dt_s)
