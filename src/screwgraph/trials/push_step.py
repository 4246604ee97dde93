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
"""

from __future__ import annotations

import math

from screwgraph.control.opening_controller import OpeningController
from screwgraph.control.push_finish import PushConfig, PushFinish, plan_push
from screwgraph.screw import JointType

__all__ = ["finish_record", "plan_flap_push"]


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
    return {"pushed": False, "reason": "; ".join(reasons)}, None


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
