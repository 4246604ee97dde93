"""The ``network`` prior source of a trial: clear the camera's view, capture, click, and run the vision prior.

Usage (inside :func:`~screwgraph.trials.open_trial.run_trial`, before the controller starts)::

    observed = observe_and_estimate(world, front, T_world_handle, truth, config, on_frame)
    guess, record = observed.guess, observed.record      # a PriorGuess and the trial's ``vision`` entry

The paper's protocol: the user looks at the robot's camera feed and clicks where to grasp; the mask of
the clicked part goes to the flow network, whose flow gives the starting guess of the joint
(:func:`~screwgraph.perception.vision_prior.vision_prior`). Here the simulated user clicks the pixel onto
which the target's handle site (the middle of the bar) projects, or the pixel given in
``TrialConfig.click_uv``.

**The arm is in the way at home.** In its home posture the iiwa's gripper points at the cabinet, so the
arm hides part of some fronts from the camera, and a half-hidden door is a different shape for the network
(how much, and what it did to the prior, is in docs/design-measurements.md). Capturing "before the arm
moves in" does not help, since the arm starts at home. So the robot first turns out of the view, as a real
robot does before a snapshot: joint 1 turns to -90 deg (:data:`LOOK_AWAY_Q_RAD`, the arm swings to its
right, away from the camera, which stands behind it on the left), the camera captures, and the arm turns
back home, so that the approach starts from where it starts with every other prior. Turned away, only the
base and the shoulder remain in the image's lower right corner. The motion uses the approach's joint-space
law and speeds (half the datasheet's); its simulated time, there and back, is reported as ``observe_sim_s`` and is part of the trial's
``sim_time_s``, not of its ``time_limit_s`` (which starts with the approach). With
``TrialConfig.clear_view = False`` the camera captures at home instead, for comparison.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from screwgraph.control.grasp_motions import JointMove
from screwgraph.control.prior_source import PriorGuess
from screwgraph.metrics import axis_angle_error
from screwgraph.perception.click_segmentation import segment_click
from screwgraph.perception.handle_grasp import HandleGrasp, handle_grasp
from screwgraph.perception.point_cloud import project_points_world
from screwgraph.perception.vision_prior import VisionPrior, vision_prior
from screwgraph.robot_interface import RGBDFrame
from screwgraph.robots.iiwa14 import HOME_Q_RAD
from screwgraph.screw import (
    JointType,
    closest_point_on_axis,
    screw_parameters_from_twist,
)
from screwgraph.trials.joint_limit_watch import JointLimitWatch
from screwgraph.trials.trial_pictures import axis_error_deg

#: The posture the arm turns to before the camera captures: home with joint 1 at -90 deg.
LOOK_AWAY_Q_RAD = HOME_Q_RAD.copy()
LOOK_AWAY_Q_RAD[0] = -np.pi / 2
#: After each motion, wait until every joint is this close to its goal and this slow (or ``SETTLE_MAX_S``).
SETTLE_TOLERANCE_RAD, SETTLE_SPEED_RAD_S, SETTLE_MAX_S = 2e-3, 2e-2, 1.0


@dataclass(frozen=True)
class CameraStep:
    """The robot's look at the scene before it moves in: the frame, the click, the motion's events and counts."""

    frame: RGBDFrame
    click_uv: tuple[float, float]
    events: list  # (t, what), simulated seconds
    joint_limits: JointLimitWatch  # of the look-away motion and back
    observe_sim_s: float  # simulated seconds of the whole step


@dataclass(frozen=True)
class Observation:
    """The network prior's camera step: the look (frame, click), the vision prior, the guess and the JSON record."""

    camera: CameraStep
    vision: VisionPrior
    guess: PriorGuess
    record: dict


def clicked_part(model, frame: RGBDFrame, click_uv) -> str | None:
    """The name of the simulator body seen at the clicked pixel (a front is its own body), for reports only;
    None off the image, on the background, or without a segmentation image."""
    from screwgraph.perception.point_cloud import pixel_of

    pixel = pixel_of(frame, *click_uv)
    if pixel is None or frame.segmentation is None:
        return None
    body = int(frame.segmentation[pixel[1], pixel[0]])
    return None if body < 0 else model.body(body).name


def handle_click(frame: RGBDFrame, T_world_handle: np.ndarray) -> tuple[float, float]:
    """The simulated user's click: the sub-pixel ``(u, v)`` of the handle site (NaN if behind the camera)."""
    uv, depth = project_points_world(frame, np.asarray(T_world_handle, dtype=float)[:3, 3][None])
    return (float(uv[0, 0]), float(uv[0, 1])) if depth[0] > 0 else (float("nan"), float("nan"))


class _Motion:
    """Joint-space motions of the robot outside the controller, watched for limits and speeds."""

    def __init__(self, world, config, on_frame: Callable | None, t0: float):
        self.world, self.robot, self.dt = world, world.robot, config.controller.dt_s
        self.max_velocity = config.controller.ik.max_velocity_rad_s
        self.frame_every = config.frame_every
        self.on_frame, self.t0, self.cycles = on_frame, t0, 0
        self.joint_limits = JointLimitWatch()

    def move_to(self, q_goal: np.ndarray) -> None:
        move = JointMove(self.robot.joint_positions(), q_goal, self.max_velocity, self.robot.time_s())
        settle_until = move.t0 + move.duration_s + SETTLE_MAX_S
        q_prev = move.q_start
        while True:
            t = self.robot.time_s()
            q_cmd = move.q(t + self.dt)
            self.robot.command_joint_positions(q_cmd)
            self.robot.step(self.dt)
            self._watch(q_cmd, q_prev)
            q_prev = q_cmd
            q, qdot = self.robot.joint_positions(), self.robot.joint_velocities()
            settled = np.max(np.abs(q - q_goal)) < SETTLE_TOLERANCE_RAD and np.max(np.abs(qdot)) < SETTLE_SPEED_RAD_S
            if move.finished(t) and (settled or t >= settle_until):
                return

    def _watch(self, q_cmd: np.ndarray, q_prev: np.ndarray) -> None:
        q, qdot = self.robot.joint_positions(), self.robot.joint_velocities()
        self.joint_limits.observe(q, qdot, q_cmd, q_prev, self.dt)
        self.cycles += 1
        if self.on_frame is not None and self.cycles % self.frame_every == 0:
            self.on_frame(self.world, self.robot.time_s() - self.t0)


def compare_with_truth(twist_world: np.ndarray, truth_twist_world: np.ndarray | None,
                       p_world: np.ndarray) -> dict:
    """How a prior twist differs from the true one: ``type_right``, ``axis_error_deg`` (between hinge axes
    or slide directions, sign-free; None when the types differ) and ``axis_offset_m`` (hinges: the distance
    between the two axes' points closest to ``p_world``, the handle). All None without a truth."""
    if truth_twist_world is None:
        return {"type_right": None, "axis_error_deg": None, "axis_offset_m": None}
    xi, xi_true = np.asarray(twist_world, float), np.asarray(truth_twist_world, float)
    est, true = screw_parameters_from_twist(xi), screw_parameters_from_twist(xi_true)
    type_right = est.joint_type is true.joint_type
    error = axis_error_deg(xi, xi_true) if type_right else float("nan")
    offset = None
    if type_right and est.joint_type is JointType.REVOLUTE:
        offset = float(np.linalg.norm(closest_point_on_axis(est, p_world) - closest_point_on_axis(true, p_world)))
    return {"type_right": bool(type_right), "axis_error_deg": float(error) if np.isfinite(error) else None,
            "axis_offset_m": offset}


def capture_view(world, T_world_handle: np.ndarray, config, on_frame: Callable | None = None) -> CameraStep:
    """Turn away (``config.clear_view``), capture, click (``config.click_uv``, else where the handle
    projects: the simulated user), turn back home."""
    robot = world.robot
    t0 = robot.time_s()
    motion = _Motion(world, config, on_frame, t0)
    q_home = np.asarray(robot.joint_positions(), dtype=float)
    events = []
    if config.clear_view:
        events.append((robot.time_s(), "vision: turn out of the camera's view"))
        motion.move_to(LOOK_AWAY_Q_RAD)
    events.append((robot.time_s(), "vision: capture"))
    frame = world.camera.capture()
    click = tuple(config.click_uv) if config.click_uv is not None else handle_click(frame, T_world_handle)
    if config.clear_view:
        events.append((robot.time_s(), "vision: turn back home"))
        motion.move_to(q_home)
    return CameraStep(frame, click, events, motion.joint_limits, robot.time_s() - t0)


def observe_and_estimate(world, front: str, T_world_handle: np.ndarray, truth, config,
                         on_frame: Callable | None = None, seed: int = 0) -> Observation:
    """The camera step (:func:`capture_view`), then the vision prior on its frame at its click.

    ``truth`` (anything with ``joint_type`` and ``twist_world``, or None) is used only to score the prior
    (``wrong_type`` and the record's errors), never to make it. The vision prior is a function of the frame
    alone, so running it after the arm has turned back changes nothing in the simulation.
    """
    step = capture_view(world, T_world_handle, config, on_frame)
    frame, click = step.frame, step.click_uv
    vision = vision_prior(frame, click, seed=seed)
    truth_twist = None if truth is None else np.asarray(truth.twist_world, dtype=float)
    if vision.prior is None:
        guess = PriorGuess("none", None, f"no prior: the vision prior failed ({vision.failure})")
        scores = {"type_right": None, "axis_error_deg": None, "axis_offset_m": None}
    else:
        scores = compare_with_truth(vision.prior.twist_world, truth_twist, T_world_handle[:3, 3])
        guess = PriorGuess("network", vision.prior,
                           f"network prior: {vision.joint_type.value} fitted ({vision.fit.method}) to the flow of "
                           f"{len(vision.points_cam)} points of the clicked part",
                           wrong_type=scores["type_right"] is False)
    record = {
        "click_uv": [float(c) for c in click],
        "click_source": "given" if config.click_uv is not None else "handle",
        "clicked_part": clicked_part(world.model, frame, click),
        "clear_view": bool(config.clear_view),
        "backend": vision.backend,
        "method": None if vision.fit is None else vision.fit.method,
        "mask_pixels": int(vision.n_mask_pixels),
        "n_points": 0 if vision.points_cam is None else int(len(vision.points_cam)),
        "n_context_points": 0 if vision.context_points_cam is None else int(len(vision.context_points_cam)),
        "prior_type": None if vision.joint_type is None else vision.joint_type.value,
        **scores,
        "timings_s": {k: float(v) for k, v in vision.timings_s.items()},
        "observe_sim_s": float(step.observe_sim_s),
        "failure": vision.failure,
    }
    return Observation(step, vision, guess, record)


def grasp_from_view(frame: RGBDFrame, click, T_world_site: np.ndarray) -> tuple[HandleGrasp, dict, np.ndarray]:
    """The grasp from the view's geometry at ``click``, its record with its errors from the handle site, and
    the clicked part's mask (h, w).

    The site is used only to score the grasp, never to make it. Raises PerceptionError when the click gives
    no grasp (no part under it, or no handle near it): a trial cannot go on without one.
    """
    part = segment_click(frame, *click)
    grasp = handle_grasp(frame, part)
    T = grasp.T_world_handle
    record = {
        "source": "view",
        "shape": grasp.shape,
        "length_m": grasp.length_m,
        "width_m": grasp.width_m,
        "standoff_m": grasp.standoff_m,
        "normal_error_deg": float(np.degrees(np.arccos(np.clip(T[:3, 2] @ T_world_site[:3, 2], -1.0, 1.0)))),
        "axis_error_deg": float(np.degrees(axis_angle_error(T[:3, 0], T_world_site[:3, 0]))),  # either sign
        "centre_error_m": float(np.linalg.norm(T[:3, 3] - T_world_site[:3, 3])),
    }
    return grasp, record, part.mask


def vision_summary(record: dict) -> str:
    """One line for people about a trial's ``vision`` record."""
    u, v = record["click_uv"]
    where = f"click ({u:.0f}, {v:.0f})" if np.isfinite(u) and np.isfinite(v) else "click (off the image)"
    if record["failure"] is not None:
        return f"vision: {where}: {record['failure']}; ran without a prior"
    error = record["axis_error_deg"]
    truth = ("" if record["type_right"] is None else
             "; WRONG type" if not record["type_right"] else
             f"; axis {error:.1f} deg from the truth" if error is not None else "")
    offset = record.get("axis_offset_m")
    truth += f", {100 * offset:.1f} cm off at the handle" if offset is not None else ""
    total = record["timings_s"].get("total", float("nan"))
    return (f"vision: {where}, mask {record['mask_pixels']} px, prior {record['prior_type']}{truth} "
            f"({1000 * total:.0f} ms)")
