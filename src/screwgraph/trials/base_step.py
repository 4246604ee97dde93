"""The mobile base's step of a trial: choose where to stand from the grasp and the guess, and stand there.

Usage (inside :func:`~screwgraph.trials.open_trial.run_trial`, with ``TrialConfig.base == 'mobile'``)::

    seen = view_obstacles(frame, part_mask, T_world_handle, world.desc)   # what to keep the arm clear of
    world, record, tilt = stand_where_it_reaches(world, T_world_handle, guess, config, bar=grasp, seen=seen)
    moved_desc, record, tilt = choose_stance(world.desc, T_world_handle, guess, config)   # where, without moving

The hypotheses of the opening path come from the guess (the prior's path first; the generic fronts with
less weight, or alone without a prior: :func:`~screwgraph.control.base_placement.opening_hypotheses`), the
pose (and the lift's height, one of ``MOBILE_BASE.lift_heights_m``) from
:func:`~screwgraph.control.base_placement.choose_base_pose`. The world is then rebuilt with the
platform at that pose (the drive is not simulated), its clock carried on; the part has not been touched,
so it is where it was. When no pose reaches the grasp, the base stays and the record says why (the
approach then fails ``unreachable``). With the bar seen (``bar``: the view's
:class:`~screwgraph.perception.handle_grasp.HandleGrasp`; the trial passes it with ``tilt_flaps``), grasps
turned from above against the prior's opening (:func:`~screwgraph.control.grasp_tilt.grasp_tilts`) are
checked beside the straight one, and the one chosen is returned for the controller. With ``seen`` (what the
camera saw: :func:`view_obstacles`, the trial's ``clear_of_view``), the arm keeps clear of the scene's
points and of the part's face as each path moves it (:class:`~screwgraph.control.base_placement.SceneClearance`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from screwgraph.control.base_placement import choose_base_pose, opening_hypotheses
from screwgraph.control.grasp_tilt import grasp_tilts
from screwgraph.control.robot_kinematics import base_pose_world
from screwgraph.errors import InputError
from screwgraph.perception.seen_scene import SeenScene, seen_scene
from screwgraph.robots.mobile_base import MOBILE_BASE

#: Points this close to the platform's box (where it stood when the camera looked) are the robot itself.
SELF_MARGIN_M = 0.05


def view_obstacles(frame, part_mask: np.ndarray, T_world_handle: np.ndarray, desc) -> SeenScene:
    """What the camera saw (:func:`~screwgraph.perception.seen_scene.seen_scene`) without the robot's own
    platform, where ``desc`` has it (it stood there when the camera looked; the arm had turned out of view)."""
    seen = seen_scene(frame, part_mask, T_world_handle)
    return SeenScene(obstacles_world=without_platform(seen.obstacles_world, desc), part_world=seen.part_world)


def without_platform(points_world: np.ndarray, desc) -> np.ndarray:
    """``points_world`` (n, 3) but those within :data:`SELF_MARGIN_M` of the platform's box (from the floor to
    the arm's base) where ``desc`` has it."""
    points = np.asarray(points_world, dtype=float).reshape(-1, 3)
    T = base_pose_world(desc.robot_base_position_world_m, np.radians(desc.robot_base_yaw_deg))
    local = (points - T[:3, 3]) @ T[:3, :3]
    m = SELF_MARGIN_M
    platform = (local[:, 0] > -MOBILE_BASE.back_m - m) & (local[:, 0] < MOBILE_BASE.front_m + m) \
        & (np.abs(local[:, 1]) < MOBILE_BASE.half_width_m + m) & (local[:, 2] < m)
    return points[~platform]


def stand_where_it_reaches(world, T_world_handle: np.ndarray, guess, config, bar=None, seen=None) -> tuple:
    """The world with the platform at the chosen pose (or ``world`` itself), the ``base`` record, and the
    grasp's tilt (a :class:`~screwgraph.control.grasp_tilt.GraspTilt`, or None: straight)."""
    moved, record, tilt = choose_stance(world.desc, T_world_handle, guess, config, bar, seen=seen)
    return (world if moved is None else world.moved_to(moved)), record, tilt


def choose_stance(desc, T_world_handle: np.ndarray, guess, config, bar=None, seen: SeenScene | None = None) -> tuple:
    """Where to stand, before moving: the scene description with the platform at the chosen pose (None when
    no pose reaches the grasp), the ``base`` record and the grasp's tilt (see :func:`stand_where_it_reaches`)."""
    hypotheses = opening_hypotheses(T_world_handle, guess.twist_world, guess.joint_type, config.target_rad,
                                    config.target_m, lead_m=config.controller.max_lead_m)
    prior = hypotheses[0] if guess.joint_type is not None and hypotheses[0].label.startswith("prior") else None
    tilts = () if prior is None or bar is None else grasp_tilts(
        T_world_handle, prior.twist_world, prior.joint_type, config.target_rad, bar.width_m,
        bar.standoff_m - bar.width_m / 2)
    start = np.array(desc.robot_base_position_world_m)
    record = {"mode": "mobile", "start_position_m": [float(v) for v in start],
              "start_yaw_deg": float(desc.robot_base_yaw_deg),
              "tilts_checked_deg": [float(np.degrees(t.angle_rad)) for t in tilts]}
    try:
        placement = choose_base_pose(T_world_handle, hypotheses, MOBILE_BASE.lift_heights_m, opening=config.controller,
                                     facing_hint=start - T_world_handle[:3, 3], tilts=tilts,
                                     obstacles_world=None if seen is None else seen.obstacles_world,
                                     part_world=None if seen is None else seen.part_world)
    except InputError as error:
        record.update(position_m=record["start_position_m"], yaw_deg=record["start_yaw_deg"], moved_m=0.0,
                      inside=[], outside=[h.label for h in hypotheses], joint_margin=None,
                      failure=error.reason, summary=f"base: stayed where it was: {error.reason}",
                      grasp_tilt_deg=0.0, grasp_tilt_about=None, open_width_m=None)
        return None, record, None
    record.update(position_m=list(placement.position_world_m), yaw_deg=float(placement.yaw_deg),
                  moved_m=float(np.linalg.norm(np.array(placement.position_world_m) - start)),
                  inside=list(placement.inside), outside=list(placement.outside),
                  joint_margin=float(placement.joint_margin), cpu_s=float(placement.cpu_s),
                  n_candidates=int(placement.n_candidates), seen_points=int(placement.seen_points),
                  dropped_by_view=int(placement.dropped_by_view), crossing=list(placement.crossing),
                  failure=None, summary=placement.summary(),
                  grasp_tilt_deg=0.0 if placement.grasp_tilt is None else float(np.degrees(placement.grasp_tilt.angle_rad)),
                  grasp_tilt_about=None if placement.grasp_tilt is None else placement.grasp_tilt.about,
                  open_width_m=None if placement.grasp_tilt is None else float(placement.grasp_tilt.open_width_m))
    moved = replace(desc, robot_base_position_world_m=placement.position_world_m,
                    robot_base_yaw_deg=placement.yaw_deg)
    return moved, record, placement.grasp_tilt
