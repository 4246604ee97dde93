"""The mobile base's step of a trial: choose where to stand from the grasp and the guess, and stand there.

Usage (inside :func:`~screwgraph.trials.open_trial.run_trial`, with ``TrialConfig.base == 'mobile'``)::

    world, record, tilt = stand_where_it_reaches(world, T_world_handle, guess, config, bar=grasp)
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
checked beside the straight one, and the one chosen is returned for the controller.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from screwgraph.control.base_placement import choose_base_pose, opening_hypotheses
from screwgraph.control.grasp_tilt import grasp_tilts
from screwgraph.errors import InputError
from screwgraph.robots.mobile_base import MOBILE_BASE


def stand_where_it_reaches(world, T_world_handle: np.ndarray, guess, config, bar=None) -> tuple:
    """The world with the platform at the chosen pose (or ``world`` itself), the ``base`` record, and the
    grasp's tilt (a :class:`~screwgraph.control.grasp_tilt.GraspTilt`, or None: straight)."""
    moved, record, tilt = choose_stance(world.desc, T_world_handle, guess, config, bar)
    return (world if moved is None else world.moved_to(moved)), record, tilt


def choose_stance(desc, T_world_handle: np.ndarray, guess, config, bar=None) -> tuple:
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
                                     facing_hint=start - T_world_handle[:3, 3], tilts=tilts)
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
                  n_candidates=int(placement.n_candidates), failure=None, summary=placement.summary(),
                  grasp_tilt_deg=0.0 if placement.grasp_tilt is None else float(np.degrees(placement.grasp_tilt.angle_rad)),
                  grasp_tilt_about=None if placement.grasp_tilt is None else placement.grasp_tilt.about,
                  open_width_m=None if placement.grasp_tilt is None else float(placement.grasp_tilt.open_width_m))
    moved = replace(desc, robot_base_position_world_m=placement.position_world_m,
                    robot_base_yaw_deg=placement.yaw_deg)
    return moved, record, placement.grasp_tilt
