"""The mobile base's last resort for a bottom flap: let go and push it on from above.

Usage (inside :func:`~screwgraph.trials.open_trial.run_trial`, with ``TrialConfig.push_flaps``, after an
opening that failed ``unreachable`` and no second stance)::

    record, push = plan_flap_push(estimator.estimate(), controller, seen, config)
    if push is not None:
        while not push.finished:
            push.cycle()

Why and how: :mod:`screwgraph.control.push_finish`. This step decides whether a push applies (a revolute
estimate of a flap that falls towards the robot, its points seen, the target not reached by the robot's own
measure, IK reaching every pose of the push before the grasp lets go, where the opening stopped or else after
carrying the flap back ``PushConfig.carry_backs_deg``) and keeps a record of what happened:
``{'pushed': bool, 'reason' or 'summary', 'carry_back_deg', 'pushed_deg', 'failure'}``. The trial is then
scored as before, from the part's opening (the simulator's), over both the grasp's and the push's motion.

With the mobile base, when no push is reachable from where the opening stopped, :func:`plan_push_elsewhere`
plans one from another stance (:mod:`~screwgraph.control.push_stance`): the grasp lets go where it can (after
a carry-back if need be: ``PushFinish(part="let_go")``), the platform moves, and the arm presses the flap on
from there (``part="press"``). Its record adds ``stance``: where the platform stood for the press.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from screwgraph.control.opening_config import OpeningConfig
from screwgraph.control.opening_controller import OpeningController
from screwgraph.control.opening_schedule import measured_progress
from screwgraph.control.push_finish import PushConfig, PushFinish, PushPlan, plan_push
from screwgraph.control.push_stance import choose_push_stance
from screwgraph.robots.mobile_base import MOBILE_BASE
from screwgraph.screw import JointType

__all__ = ["PushElsewhere", "finish_record", "part_seen_moving", "plan_flap_push", "plan_press_elsewhere",
           "plan_push_elsewhere"]


#: The part is cut to the points a new view sees past (:func:`part_seen_moving`) when the estimate says it
#: opened at least this much (less, and its points near its neighbour's have not moved far enough to tell) ...
LOOK_AGAIN_MIN_DEG = 15.0
#: ... and at least this many points moved.
LOOK_AGAIN_MIN_POINTS = 30


def part_seen_moving(seen, capture, estimate, T_world_grasp0, T_world_grasp_now) -> tuple[object, dict]:
    """``seen`` with its part cut to the points the frame ``capture()`` takes now sees past
    (:func:`~screwgraph.perception.moved_part.view_change`: they have moved), the rest moved to its obstacles,
    and a record ``{'points_before', 'points_moved', 'points_in_place', 'used'}``; ``seen`` itself when too few
    points moved, or the estimate says the part opened too little to tell. The click's mask can run over a
    coplanar neighbour and its handle (see ``view_change``): the push's free edge was then the neighbour's, and
    its handle no obstacle (campaign seed 16 #9 and #273). Points the view cannot see now (behind the arm)
    are kept clear of but not taken for the part."""
    from screwgraph.perception.moved_part import SEEN_PAST, view_change

    points = np.asarray(seen.part_world, dtype=float).reshape(-1, 3)
    record = {"points_before": int(len(points)), "points_moved": 0, "points_in_place": 0, "used": False}
    if estimate is None or estimate.joint_type is not JointType.REVOLUTE or not len(points):
        return seen, record
    theta = measured_progress(np.asarray(estimate.twist_world, dtype=float), T_world_grasp0, T_world_grasp_now)
    if abs(math.degrees(theta)) < LOOK_AGAIN_MIN_DEG:
        return seen, record
    change = view_change(points, capture())  # captured only when it can tell
    moved = change == SEEN_PAST
    record.update(points_moved=int(moved.sum()), points_in_place=int((change == 0).sum()))
    if moved.sum() < LOOK_AGAIN_MIN_POINTS:
        return seen, record
    record["used"] = True
    obstacles = np.concatenate([np.asarray(seen.obstacles_world, dtype=float).reshape(-1, 3), points[~moved]])
    return replace(seen, part_world=points[moved], obstacles_world=obstacles), record


def plan_flap_push(estimate, controller: OpeningController, seen, target_rad: float,
                   config: PushConfig = PushConfig()) -> tuple[dict, PushFinish | None]:
    """(record, the push to run or None) after ``controller`` failed: see the module docstring."""
    if estimate is None or estimate.joint_type is not JointType.REVOLUTE:
        return {"pushed": False, "reason": "no hinge estimated"}, None
    q_meas = controller.robot.joint_positions()
    T_now = controller.kinematics.T_world_grasp(q_meas)
    points = None if seen is None else seen.part_world
    reasons = []
    for carry_deg in (0.0, *config.carry_backs_deg):
        plan = plan_push(estimate.twist_world, controller.T_world_grasp0, T_now, points, target_rad, config,
                         carry_back_rad=math.radians(carry_deg))
        if plan.contact is None:
            if carry_deg == 0.0:
                return {"pushed": False, "reason": plan.reason}, None
            reasons.append(f"carried back {carry_deg:.0f} deg: {plan.reason}")
            break
        push = PushFinish(controller.robot, controller.kinematics, plan, controller.q_cmd, controller.config, config)
        if push.feasible:
            return {"pushed": True, "summary": plan.reason, "carry_back_deg": carry_deg}, push
        reasons.append(push.infeasible_reason if carry_deg == 0.0
                       else f"carried back {carry_deg:.0f} deg: {push.infeasible_reason}")
    return {"pushed": False, "reason": "; ".join(reasons), "out_of_reach": True}, None


@dataclass
class PushElsewhere:
    """A push from another stance (:func:`plan_push_elsewhere`): let go here (``let_go``), move the platform
    to ``moved_desc``, then press (``PushFinish(..., plan, part="press")`` at the new stance)."""

    let_go: PushFinish | None  # None: the grasp has let go already
    plan: PushPlan
    moved_desc: object
    push_config: PushConfig  # with the one tilt the stance's check chose (its clearances held for that one)


def plan_push_elsewhere(estimate, controller: OpeningController, seen, target_rad: float, desc,
                        config: PushConfig = PushConfig()) -> tuple[dict, PushElsewhere | None]:
    """(record, the push from another stance or None) after :func:`plan_flap_push` found none from here: for
    each carry-back (none first), a let-go reachable from here and a stance from which the press is
    (:func:`plan_press_elsewhere`); ``desc``: the scene as it stands now."""
    if estimate is None or estimate.joint_type is not JointType.REVOLUTE:
        return {"pushed": False, "reason": "no hinge estimated"}, None
    if seen is None or seen.part_world is None:
        return {"pushed": False, "reason": "the part's points were not seen"}, None
    T_now = controller.kinematics.T_world_grasp(controller.robot.joint_positions())
    reasons = []
    for carry_deg in (0.0, *config.carry_backs_deg):
        plan = plan_push(estimate.twist_world, controller.T_world_grasp0, T_now, seen.part_world, target_rad, config,
                         carry_back_rad=math.radians(carry_deg))
        carried = "" if carry_deg == 0.0 else f"carried back {carry_deg:.0f} deg: "
        if plan.contact is None:
            reasons.append(carried + plan.reason)
            break
        let_go = PushFinish(controller.robot, controller.kinematics, plan, controller.q_cmd, controller.config,
                            config, part="let_go")
        if not let_go.feasible:
            reasons.append(carried + let_go.infeasible_reason)
            continue
        record, press = plan_press_elsewhere(estimate, controller.T_world_grasp0, plan.T_world_grasp_now, seen,
                                             target_rad, desc, controller.config, config)
        if press is None:
            reasons.append(carried + record["reason"])
            continue
        record["carry_back_deg"] = carry_deg
        if carry_deg:
            record["summary"] = f"carry it back {carry_deg:.0f} deg, then {record['summary']}"
        return record, replace(press, let_go=let_go)
    return {"pushed": False, "reason": "from another stance: " + "; ".join(reasons)}, None


def plan_press_elsewhere(estimate, T_world_grasp0, T_world_let_go, seen, target_rad: float, desc,
                         opening: OpeningConfig, config: PushConfig = PushConfig()) -> tuple[dict, PushElsewhere | None]:
    """(record, the press from another stance, its ``let_go`` None, or None and the record's ``reason``) for the
    flap let go with the grasp at ``T_world_let_go``: its contact placed on the flap a little less open than
    estimated (``PushConfig.press_lag_rad``), the stance from
    :func:`~screwgraph.control.push_stance.choose_push_stance`. Also after a push from here that let go and
    then failed before pressing (its round-edge motion not followed: seed 16 #9)."""
    lagged = plan_push(estimate.twist_world, T_world_grasp0, T_world_let_go, seen.part_world, target_rad, config,
                       contact_lag_rad=config.press_lag_rad)
    if lagged.contact is None:
        return {"pushed": False, "reason": lagged.reason}, None
    stance = choose_push_stance(lagged, T_world_grasp0, MOBILE_BASE.lift_heights_m, seen.part_world,
                                seen.obstacles_world, opening, config)
    if stance.T_world_base is None:
        return {"pushed": False, "reason": stance.reason}, None
    x, y, z = stance.position_world_m
    moved = replace(desc, robot_base_position_world_m=stance.position_world_m, robot_base_yaw_deg=stance.yaw_deg)
    record = {"pushed": True, "carry_back_deg": 0.0,
              "summary": f"{lagged.reason}, from another stance (x {x:.2f}, y {y:.2f} m, yaw {stance.yaw_deg:.0f} "
                         f"deg, arm {z:.2f} m up; {stance.n_checked} of {stance.n_candidates} poses checked by IK, "
                         f"{stance.cpu_s:.1f} s)",
              "stance": {"position_m": list(stance.position_world_m), "yaw_deg": float(stance.yaw_deg),
                         "tilt_deg": stance.tilt_deg, "n_candidates": stance.n_candidates,
                         "n_checked": stance.n_checked, "cpu_s": round(stance.cpu_s, 3)}}
    return record, PushElsewhere(None, lagged, moved, replace(config, tilts_deg=(stance.tilt_deg,)))


def finish_record(record: dict, push: PushFinish) -> dict:
    """``record`` with how the push ended."""
    record = dict(record)
    record["pushed_deg"] = round(math.degrees(push.pushed_rad), 1)
    pressed = push.pressed_fraction
    record["pressed_fraction"] = None if pressed is None else round(pressed, 3)
    record["failure"] = push.failure
    record["summary"] = (f"{record['summary']}: pushed {record['pushed_deg']:.0f} deg"
                         + ("" if pressed is None else f", pressing on it {100 * pressed:.0f} % of the way")
                         + ("" if push.failure is None else f", then {push.failure}"))
    return record
