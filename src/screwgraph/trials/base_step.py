"""The mobile base's step of a trial: choose where to stand from the grasp and the guess, and stand there.

Usage (inside :func:`~screwgraph.trials.open_trial.run_trial`, with ``TrialConfig.base == 'mobile'``)::

    world, record = stand_where_it_reaches(world, T_world_handle, guess, config)

The hypotheses of the opening path come from the guess (the prior's path first; the generic fronts with
less weight, or alone without a prior: :func:`~screwgraph.control.base_placement.opening_hypotheses`), the
pose (and the lift's height, one of ``MOBILE_BASE.lift_heights_m``) from
:func:`~screwgraph.control.base_placement.choose_base_pose`. The world is then rebuilt with the
platform at that pose (the drive is not simulated), its clock carried on; the part has not been touched,
so it is where it was. When no pose reaches the grasp, the base stays and the record says why (the
approach then fails ``unreachable``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from screwgraph.control.base_placement import choose_base_pose, opening_hypotheses
from screwgraph.errors import InputError
from screwgraph.robots.mobile_base import MOBILE_BASE


def stand_where_it_reaches(world, T_world_handle: np.ndarray, guess, config) -> tuple:
    """The world with the platform at the chosen pose (or ``world`` itself), and the ``base`` record."""
    desc = world.desc
    hypotheses = opening_hypotheses(T_world_handle, guess.twist_world, guess.joint_type, config.target_rad,
                                    config.target_m, lead_m=config.controller.max_lead_m)
    start = np.array(desc.robot_base_position_world_m)
    record = {"mode": "mobile", "start_position_m": [float(v) for v in start],
              "start_yaw_deg": float(desc.robot_base_yaw_deg)}
    try:
        placement = choose_base_pose(T_world_handle, hypotheses, MOBILE_BASE.lift_heights_m, opening=config.controller,
                                     facing_hint=start - T_world_handle[:3, 3])
    except InputError as error:
        record.update(position_m=record["start_position_m"], yaw_deg=record["start_yaw_deg"], moved_m=0.0,
                      inside=[], outside=[h.label for h in hypotheses], joint_margin=None,
                      failure=error.reason, summary=f"base: stayed where it was: {error.reason}")
        return world, record
    record.update(position_m=list(placement.position_world_m), yaw_deg=float(placement.yaw_deg),
                  moved_m=float(np.linalg.norm(np.array(placement.position_world_m) - start)),
                  inside=list(placement.inside), outside=list(placement.outside),
                  joint_margin=float(placement.joint_margin), cpu_s=float(placement.cpu_s),
                  n_candidates=int(placement.n_candidates), failure=None, summary=placement.summary())
    moved = replace(desc, robot_base_position_world_m=placement.position_world_m,
                    robot_base_yaw_deg=placement.yaw_deg)
    return world.moved_to(moved), record
