"""Finish a bottom flap's opening by pushing it down from above, once the grasp has left the workspace.

Usage (after an :class:`~screwgraph.control.opening_controller.OpeningController` failed ``unreachable``
with a revolute estimate)::

    plan = plan_push(xi_world, T_world_grasp0, T_world_grasp_now, part_points_world, target_rad)
    if plan.contact is not None:             # else plan.reason says why not
        push = PushFinish(robot, kinematics, plan, q_cmd, config)
        if push.feasible:                    # IK reaches every waypoint and the push's arc (checked first)
            while not push.finished:
                push.cycle()

Why: a bottom flap (hinged at its lower edge) turns its face towards the floor as it opens. A handle low
on it ends under the flap, near the floor, and the gripper holding it ends under the handle pointing up:
campaign seeds 10-13 lost 60 of 152 bottom flaps that way (``unreachable`` at 27-56 deg of a 56-60 deg
target; of the low ones with a vertical bar, 5 of 46 opened), and no base pose or grasp turned about the
bar or the closing axis keeps the rest of the path inside the workspace (docs/campaign.md). A person
opens such a flap the same way the robot starts (pulling the handle) and finishes it by pressing the
top of the flap down. By then the estimator knows the hinge. So the robot lets go, backs off, moves
round the flap's free edge (from the view: the part's farthest points from the estimated hinge, near
the handle) and presses the flap's inner face near that edge, the gripper closed and pointing down (or
tilted away from the arm, ``tilts_deg``), along the estimated arc until the estimate says the flap is
``overshoot_rad`` past the target. Every pose is checked by IK before the grasp lets go. Where the opening
stopped, the arm may be at the floor or at a joint's range, with no way off the bar (campaign seed 15: 4
of 48 bottom flaps); :func:`plan_push` can then plan to carry the flap back along the estimated arc first
(``carry_back_rad``: the arm came that way, so it can go back), to where the gripper leaves the bar higher
and less upturned, and push the flap on from there.

Phases (:data:`PHASES`): ``carry_back`` (with a carry-back only: the grasp carries the flap back along the
estimated arc at the push's speed), ``release`` (the set point comes to the measured joints for ``relax_s``, then
the gripper opens), ``back_off`` (back along the approach, and along a bar that runs towards the edge:
``back_offs_m``), ``round_edge`` (beyond the free edge, outer side, the gripper turned halfway),
``over_edge`` (beyond it, inner side, in the press's
orientation: a joint-space move, :data:`JOINT_PHASES`), ``descend`` (above the contact), ``push`` (the
arc, the set point ``press_m`` into the face, never more than ``max_lead_rad`` ahead of the measured
contact), ``lift``, then ``done``; or ``failed`` (the set point stayed ``tracking_limit_m`` off its target
for ``tracking_timeout_s``, a pose was not reached, or the push stalled for ``stall_time_s``). The moves
round the edge run at the approach's stiffness, the push at the opening's.

What is measured while pushing is the contact's progress: the angle about the estimated axis of the
pads' tips, from where the push began. It is the robot's own measure, assuming contact; the estimator
gets no more poses (the pads are not holding anything).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np

from screwgraph.control.differential_ik import DifferentialIK, pose_error, step_towards
from screwgraph.control.grasp_motions import CartesianMove, JointMove, offset_along_approach
from screwgraph.control.opening_config import OpeningConfig
from screwgraph.control.opening_schedule import exp_twist_matrix, hinge_lever_m, measured_progress
from screwgraph.control.robot_kinematics import RobotKinematics
from screwgraph.errors import InputError
from screwgraph.robots.iiwa14 import PAD_HALF_SIZE_M
from screwgraph.screw import normalize_twist

__all__ = ["PARTS", "PHASES", "PushConfig", "PushFinish", "PushPlan", "plan_push", "pressing_rotation"]

PHASES = ("carry_back", "release", "back_off", "round_edge", "over_edge", "descend", "push", "lift", "done", "failed")

#: What a :class:`PushFinish` does (``part``): the whole push from the grasp (``"all"``); only letting go
#: (``"let_go"``: carry back if planned, release and back off, then ``done``), before the platform moves
#: elsewhere for the press; or only the press from where the arm is, its gripper open (``"press"``:
#: ``over_edge`` straight from there, ``descend``, ``push``, ``lift``), at a stance chosen for it
#: (:func:`~screwgraph.control.push_stance.choose_push_stance`).
PARTS = ("all", "let_go", "press")

#: The phases that move in joint space to the configuration the check solved for: going over the free edge
#: turns the gripper from the grasp's orientation to the press's (100-150 deg), which a straight TCP line
#: tracks only with the wrist lagging 16 cm behind (seed 13 #9, replayed).
JOINT_PHASES = ("over_edge",)

#: From the TCP (the pads' centre) to the closed pads' tips, along the approach axis (m).
TIP_OFFSET_M = PAD_HALF_SIZE_M[2]


@dataclass(frozen=True)
class PushConfig:
    """When and how the opening is finished by pushing. Lengths in metres, angles in radians."""

    max_axis_tilt_rad: float = math.radians(30.0)
    """the estimated hinge must be within this of horizontal (a flap)"""
    min_down_fraction: float = 0.3
    """pressing down must move the contact along the opening at least this much per unit (a bottom flap)"""
    edge_inset_m: float = 0.04
    """the contact lies this far in from the free edge (the pads' half-width and a margin)"""
    edge_band_m: float = 0.06
    """the free edge is sought among the part's points within this of the handle, along the hinge"""
    min_lever_m: float = 0.10
    """the contact must lie at least this far from the estimated hinge (a short lever needs a large force)"""
    face_tolerance_m: float = 0.01
    """the part's points within this of the fitted face plane are the face (the handle's are not)"""
    panel_thickness_m: float = 0.02
    """assumed thickness of the flap: the inner face lies this far behind the seen outer face"""
    back_offs_m: tuple[tuple[float, float], ...] = ((0.06, 0.0), (0.04, 0.0), (0.04, 0.05))
    """how the open gripper leaves the bar, tried in turn: (back along its approach, along the bar towards the
    free edge). The pads' tips clear the bar from 4 cm back; sliding along a bar that runs towards the free
    edge (a vertical bar on a flap) also lifts the gripper off the floor, and 5 cm stays short of the leg of
    a bar 15 cm or longer (the pads are 2.2 cm wide)"""
    press_lag_rad: float = math.radians(8.0)
    """a press from another stance (:func:`~screwgraph.trials.push_step.plan_push_elsewhere`) places its contact
    on the flap this much less open than estimated (``plan_push``'s ``contact_lag_rad``): the estimate overshoots
    the opening (by 0.7-7.5 deg on campaign seed 10's flaps), and a contact on a flap turned too far lies in
    front of the true one: seed 16 #273's press, its flap 0.64 m tall and its estimate 4 deg over, went down
    1 cm in front of the free edge and pushed nothing"""
    carry_backs_deg: tuple[float, ...] = (10.0, 20.0)
    """how far the grasp may carry the flap back along the estimated arc before letting go, tried in turn when
    no back-off is reachable where the opening stopped (:func:`~screwgraph.trials.push_step.plan_flap_push`)"""
    tilts_deg: tuple[float, ...] = (0.0, 20.0, 40.0, 60.0)
    """the pressing gripper's tilts from pointing down, away from the arm, tried in turn"""
    clearance_m: float = 0.10
    """how far round the free edge the gripper passes, and how far above the contact it starts down"""
    press_m: float = 0.015
    """the push's set point lies this far into the face: the impedance's press"""
    overshoot_rad: float = math.radians(6.0)
    """the push ends this far past the target (by the robot's measure)"""
    relax_s: float = 0.3
    """before letting go, the set point walks this long to the measured joints (the arm stops pulling)"""
    contact_press_m: float = 0.005
    """a push cycle with the set point's tips this far or more beyond the measured ones, into the face, counts
    as pressing on the flap (:attr:`PushFinish.pressed_fraction`)"""
    push_speed_m_s: float = 0.05
    move_speed_m_s: float = 0.12
    move_speed_rad_s: float = 0.8
    max_lead_rad: float = math.radians(8.0)
    contact_reach_m: float = 0.025
    """the push's set point stays at its first pose (the contact, pressed) until the tips, coming down from
    ``descend``, are this near it: advancing at once, they cut the corner from 10 cm above and, on a flap less
    open than the contact was placed, passed over its free edge and down its outer side (seed 16 #273)"""
    stall_time_s: float = 3.0
    stall_progress_rad: float = math.radians(1.0)

    def __post_init__(self):
        for name, value in vars(self).items():
            if name in ("back_offs_m", "tilts_deg", "carry_backs_deg"):
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise InputError(f"PushConfig.{name} must be a positive number, got {value!r}")
        def distance(v):
            return isinstance(v, (int, float)) and 0.0 <= v < 0.5

        if not self.back_offs_m or not all(isinstance(b, tuple) and len(b) == 2 and distance(b[0]) and distance(b[1])
                                           and b[0] + b[1] > 0.0 for b in self.back_offs_m):
            raise InputError("PushConfig.back_offs_m must be pairs (back, along the bar) of distances from 0 to "
                             f"0.5 m, not both 0, got {self.back_offs_m!r}")
        if not self.tilts_deg or not all(isinstance(v, (int, float)) and 0.0 <= v <= 80.0 for v in self.tilts_deg):
            raise InputError(f"PushConfig.tilts_deg must be angles from 0 to 80 deg, got {self.tilts_deg!r}")
        if not all(isinstance(v, (int, float)) and 0.0 < v <= 45.0 for v in self.carry_backs_deg):
            raise InputError(f"PushConfig.carry_backs_deg must be angles above 0 and up to 45 deg, got "
                             f"{self.carry_backs_deg!r}")
        if self.min_down_fraction >= 1.0:
            raise InputError(f"PushConfig.min_down_fraction must be below 1, got {self.min_down_fraction!r}")


@dataclass(frozen=True)
class PushPlan:
    """Where to push (:func:`plan_push`): all None but ``reason`` when the push does not apply."""

    reason: str
    xi_world: np.ndarray | None = None  # the estimate, normalised, signed so that the opening is positive
    theta_now_rad: float = 0.0  # the estimated opening when the grasp lets go (after any carry-back)
    push_rad: float = 0.0  # how much farther the contact must turn
    contact: np.ndarray | None = None  # on the inner face, near the free edge, now (world, m)
    edge: np.ndarray | None = None  # the free edge beside it, now
    radial: np.ndarray | None = None  # unit, from the hinge towards the edge, now
    normal: np.ndarray | None = None  # unit, the outer face's normal, now
    T_world_grasp_now: np.ndarray | None = None  # where the grasp lets go (after any carry-back)
    carry_back_rad: float = 0.0  # how far the grasp carries the flap back along the estimate before letting go
    #: The estimated opening at which the contact (and the edge, radial, normal) were placed: ``theta_now_rad``,
    #: or less by ``contact_lag_rad`` (:func:`plan_push`); ``push_rad`` is counted from there.
    theta_contact_rad: float = 0.0


def plan_push(xi_world, T_world_grasp0: np.ndarray, T_world_grasp_now: np.ndarray, part_points_world,
              target_rad: float, config: PushConfig = PushConfig(), carry_back_rad: float = 0.0,
              contact_lag_rad: float = 0.0) -> PushPlan:
    """Where a push finishes the opening, from the estimate and the part's points as the camera saw them
    before the opening (closed; None if not seen); see the module docstring. ``reason`` says why not, or
    what was planned (the estimate is judged first: a flap, not yet at the target). With ``carry_back_rad``,
    the grasp first carries the flap that far back along the estimated arc and lets go there. With
    ``contact_lag_rad``, the contact is placed on the flap as it would be that much less open (the press then
    starts on the inner side of a flap whose opening the estimate overshot; the push counts from there)."""
    xi = np.asarray(xi_world, dtype=float)
    if xi.shape != (6,) or not np.all(np.isfinite(xi)):
        raise InputError(f"xi_world must be 6 finite numbers, got {xi_world!r}")
    if not (math.isfinite(target_rad) and target_rad > 0.0):
        raise InputError(f"target_rad must be a positive angle, got {target_rad!r}")
    if not (math.isfinite(carry_back_rad) and carry_back_rad >= 0.0):
        raise InputError(f"carry_back_rad must be an angle of 0 or more, got {carry_back_rad!r}")
    if not (math.isfinite(contact_lag_rad) and contact_lag_rad >= 0.0):
        raise InputError(f"contact_lag_rad must be an angle of 0 or more, got {contact_lag_rad!r}")
    if np.linalg.norm(xi[:3]) < 1e-6:
        return PushPlan("the estimate is not a hinge")
    xi, _ = normalize_twist(xi)
    w = xi[:3]
    if abs(w[2]) > math.sin(config.max_axis_tilt_rad):
        return PushPlan(f"the estimated hinge is {math.degrees(math.asin(min(1.0, abs(w[2])))):.0f} deg from "
                        "horizontal: not a flap")
    theta = measured_progress(xi, T_world_grasp0, T_world_grasp_now)
    if theta < 0.0:
        xi, w, theta = -xi, -w, -theta
    if carry_back_rad > 0.0:
        if carry_back_rad >= theta:
            return PushPlan(f"the estimate says it opened {math.degrees(theta):.0f} deg: too little to carry it "
                            f"back {math.degrees(carry_back_rad):.0f} deg")
        T_world_grasp_now = exp_twist_matrix(xi, -carry_back_rad) @ np.asarray(T_world_grasp_now, dtype=float)
        theta -= carry_back_rad
    push = target_rad + config.overshoot_rad - theta
    if push <= config.overshoot_rad:
        return PushPlan(f"the estimate says it opened {math.degrees(theta):.0f} deg, the target reached")
    if part_points_world is None:
        return PushPlan("the part's points were not seen (no view, or clear_of_view off)")
    points = np.asarray(part_points_world, dtype=float).reshape(-1, 3)
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) < 10:
        return PushPlan("too few points of the part were seen to find its free edge")
    q = np.cross(w, xi[3:])  # the axis point nearest the origin (|w| = 1)
    p_h = T_world_grasp0[:3, 3]
    s_h = (p_h - q) @ w
    rel = points - q
    band = np.abs(rel @ w - s_h) < config.edge_band_m
    if band.sum() < 10:
        return PushPlan("the part's points beside the handle were not seen")
    # The face's normal (the plane through the points, fitted again without those off it: the handle),
    # out towards the handle and square to the hinge.
    face_points = points[band]
    for _ in range(2):
        centre = np.median(face_points, axis=0)
        normal0 = np.linalg.svd(face_points - face_points.mean(axis=0), full_matrices=False)[2][-1]
        on_face = np.abs((points[band] - centre) @ normal0) < config.face_tolerance_m
        if on_face.sum() >= 10:
            face_points = points[band][on_face]
    normal0 = normal0 - (normal0 @ w) * w
    normal0 /= np.linalg.norm(normal0)
    if normal0 @ (p_h - centre) < 0.0:
        normal0 = -normal0
    band = band & (np.abs(rel @ normal0 - np.median(face_points - q, axis=0) @ normal0) < config.face_tolerance_m)
    radial0 = np.cross(normal0, w)
    if radial0 @ (p_h - q) < 0.0:
        radial0 = -radial0
    r_edge = float(np.max(rel[band] @ radial0))
    face = float(np.median(rel[band] @ normal0))
    if r_edge - config.edge_inset_m < config.min_lever_m:
        return PushPlan(f"the free edge ({r_edge:.2f} m from the hinge) is too near the hinge to push")
    base = q + s_h * w
    edge0 = base + r_edge * radial0 + face * normal0
    contact0 = base + (r_edge - config.edge_inset_m) * radial0 + (face - config.panel_thickness_m) * normal0
    T = exp_twist_matrix(xi, theta)
    R = T[:3, :3]
    tangent = np.cross(w, R @ contact0 + T[:3, 3] - q)  # the contact's velocity per radian: its distance from the hinge long
    down = -float(tangent[2]) / max(float(np.linalg.norm(tangent)), 1e-9)
    if down < config.min_down_fraction:
        return PushPlan("pressing down would not open it (not a bottom flap, or not open far enough)")
    theta_contact = max(theta - contact_lag_rad, 0.0)
    T = exp_twist_matrix(xi, theta_contact)
    R = T[:3, :3]
    contact, edge = R @ contact0 + T[:3, 3], R @ edge0 + T[:3, 3]
    radial, normal = R @ radial0, R @ normal0
    carried = f"carry it back {math.degrees(carry_back_rad):.0f} deg, then " if carry_back_rad > 0.0 else ""
    lagged = "" if theta_contact == theta else f", pressing from {math.degrees(theta_contact):.0f}"
    return PushPlan(f"{carried}push the flap {math.degrees(push):.0f} deg on from the estimated "
                    f"{math.degrees(theta):.0f}{lagged}",
                    xi_world=xi, theta_now_rad=float(theta), push_rad=float(push + theta - theta_contact),
                    contact=contact, edge=edge, radial=radial, normal=normal,
                    T_world_grasp_now=np.array(T_world_grasp_now, dtype=float), carry_back_rad=float(carry_back_rad),
                    theta_contact_rad=float(theta_contact))


def pressing_rotation(axis_world: np.ndarray, away_world: np.ndarray, tilt_rad: float) -> np.ndarray:
    """A TCP rotation with z pointing at the floor turned by ``tilt_rad`` towards the horizontal direction
    ``away_world`` (away from the arm: the wrist then stays nearer its base), x square to it and as near
    ``axis_world`` (the hinge) as that allows."""
    away = np.array([away_world[0], away_world[1], 0.0])
    away /= np.linalg.norm(away)
    z = math.cos(tilt_rad) * np.array([0.0, 0.0, -1.0]) + math.sin(tilt_rad) * away
    x = np.asarray(axis_world, dtype=float) - (np.asarray(axis_world, dtype=float) @ z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


class PushFinish:
    """Let go, go round the free edge and press the flap on along the estimated arc: see the module docstring.

    Args:
        robot: the arm, holding the handle (with ``part="press"``: its gripper open, anywhere); None for a
            check of :attr:`feasible` alone from ``q_start``.
        kinematics: its forward kinematics.
        plan: from :func:`plan_push`, with a contact.
        q_cmd: the last set point of the opening (of the arm, for ``part="press"``).
        opening: the opening's settings (rate, stiffness, IK, tracking limits, gripper time).
        config: the push's settings.
        part: which of the push's phases to run (:data:`PARTS`).
        q_start: where the check starts (default: the robot's measured joints).
        clear_of: with ``part="press"``, ``(obstacles (n, 3), part (m, 3), clearance_m)``: at every IK solution
            the arm keeps that far from the obstacles (what the camera saw besides the part: the gripper
            too) and its links from the part's points (the open flap), and the whole arm from both on the way
            from ``q_start`` to ``over_edge`` (checked at 4 points of the joint motion).

    :attr:`feasible` says whether IK reached every pose of the push for one of the back-offs
    (``back_off_m``) and the gripper's tilts from pointing down (``tilts_deg``), tried in that order
    before the grasp lets go; :attr:`tilt_deg` is the one chosen, :attr:`infeasible_reason` why none.
    """

    def __init__(self, robot, kinematics: RobotKinematics, plan: PushPlan, q_cmd: np.ndarray,
                 opening: OpeningConfig = OpeningConfig(), config: PushConfig = PushConfig(), part: str = "all",
                 q_start: np.ndarray | None = None,
                 clear_of: tuple[np.ndarray, np.ndarray, float] | None = None):
        if plan.contact is None:
            raise InputError(f"nothing to push: {plan.reason}")
        if part not in PARTS:
            raise InputError(f"part must be one of {', '.join(PARTS)}, got {part!r}")
        if part == "press" and plan.carry_back_rad > 0.0:
            raise InputError("a press alone cannot carry the flap back: let go first (part='let_go')")
        if robot is None and q_start is None:
            raise InputError("without a robot, give q_start: where the check starts")
        self.robot, self.kinematics, self.plan, self.opening, self.config = robot, kinematics, plan, opening, config
        self.part, self._clear_of = part, clear_of
        self.ik = DifferentialIK(kinematics, opening.ik)
        self.q_cmd = np.asarray(q_cmd, dtype=float)
        self.phase = "over_edge" if part == "press" else ("carry_back" if plan.carry_back_rad > 0.0 else "release")
        self.failure, self.failed_in = None, None  # why it failed, and in which phase
        self.events: list[tuple[float, str]] = []
        self.pushed_rad = 0.0
        xi = plan.xi_world
        #: The contact's distance from the estimated hinge (m): the push's rate along the arc.
        self._lever_m = max(hinge_lever_m(xi, plan.contact), 0.05)
        away = plan.contact - kinematics.T_world_base[:3, 3]
        # Checked from where the arm is: the set point first comes there (``release``, or ``carry_back``).
        q_start = np.asarray(robot.joint_positions() if q_start is None else q_start, dtype=float)
        q_start = np.clip(q_start, opening.ik.lower_rad, opening.ik.upper_rad)
        #: The grasp where the opening stopped (measured): a carry-back starts there.
        self._T_carry0 = kinematics.T_world_grasp(q_start)
        self.feasible, self.infeasible_reason, self.tilt_deg, self.back_off_m = False, "", None, None
        reasons = []
        for back_off in (config.back_offs_m[:1] if part == "press" else config.back_offs_m):
            for tilt in (config.tilts_deg[:1] if part == "let_go" else config.tilts_deg):
                self._R_press = pressing_rotation(xi[:3], away, math.radians(tilt))
                self._waypoints = self._transit(back_off)
                if self._waypoints is None:
                    break
                ok, why = self._check(q_start)
                if ok:
                    self.feasible, self.tilt_deg, self.back_off_m = True, float(tilt), back_off
                    break
                reasons.append(why)
            if self.feasible:
                break
        if not self.feasible:
            self.infeasible_reason = "; ".join(sorted(set(reasons)))
        self._move: CartesianMove | None = None
        self._phase_t0 = 0.0 if robot is None else robot.time_s()
        self._bad_since: float | None = None
        self._phi_cmd = 0.0
        self._best = (0.0, self._phase_t0)
        self._let_go_t: float | None = None
        self._pressed: list[bool] = []
        self._at_contact = False
        self._carry_cmd, self._carried_t = 0.0, self._phase_t0

    # --- planning ----------------------------------------------------------------------------------

    def _tcp_at(self, tips: np.ndarray) -> np.ndarray:
        """The pressing TCP pose with the closed pads' tips at ``tips``."""
        return _pose(self._R_press, tips - TIP_OFFSET_M * self._R_press[:, 2])

    def _transit(self, back_off: tuple[float, float]) -> dict[str, np.ndarray] | None:
        """The motion's poses from the grasp to above the contact (see the module docstring); None for a
        back-off along a bar that does not run towards the free edge."""
        p, cl = self.plan, self.config.clearance_m
        up = np.array([0.0, 0.0, 1.0])
        press = {"over_edge": self._tcp_at(p.edge + 1.2 * cl * p.radial - cl * p.normal),
                 "descend": self._tcp_at(p.contact + cl * up)}
        if self.part == "press":
            return press
        T_back = offset_along_approach(p.T_world_grasp_now, back_off[0])
        if back_off[1] > 0.0:
            bar = p.T_world_grasp_now[:3, 0]
            if abs(bar @ p.radial) < math.cos(math.radians(45.0)):
                return None
            T_back[:3, 3] += back_off[1] * np.sign(bar @ p.radial) * bar
        if self.part == "let_go":
            return {"back_off": T_back}
        return {
            "back_off": T_back,
            "round_edge": _pose(self._halfway_rotation(), p.edge + 0.6 * cl * p.radial + 0.8 * cl * p.normal),
            **press,
        }

    def _halfway_rotation(self) -> np.ndarray:
        """Halfway from the grasp's rotation to the press's: beyond the edge, the wrist turns on the way
        (replayed on seed 13 #105, a horizontal bar 0.23 m up, the grasp's rotation there is out of reach)."""
        R_grasp = self.plan.T_world_grasp_now[:3, :3]
        r = np.asarray(gtsam.Rot3.Logmap(gtsam.Rot3(R_grasp.T @ self._R_press)))
        return R_grasp @ gtsam.Rot3.Expmap(0.5 * r).matrix()

    def _push_pose(self, phi: float, press_m: float) -> np.ndarray:
        """The TCP pose with the tips ``press_m`` into the face at the contact turned on by ``phi``."""
        T = exp_twist_matrix(self.plan.xi_world, phi)
        c = T[:3, :3] @ self.plan.contact + T[:3, 3]
        n = T[:3, :3] @ self.plan.normal
        return self._tcp_at(c + press_m * n)

    def _carry_pose(self, phi: float) -> np.ndarray:
        """The grasp carried ``phi`` back along the estimated arc from where the opening stopped."""
        return exp_twist_matrix(self.plan.xi_world, -phi) @ self._T_carry0

    def _check(self, q: np.ndarray) -> tuple[bool, str]:
        """Whether IK reaches the carry-back's arc (3 samples), each waypoint and the push's arc (5 samples),
        from ``q``: before letting go."""
        ik = DifferentialIK(self.kinematics, self.opening.ik)
        carry = self.plan.carry_back_rad
        targets = [("carry back", self._carry_pose(f * carry)) for f in ((1 / 3, 2 / 3, 1.0) if carry > 0.0 else ())]
        targets += list(self._waypoints.items())
        if self._clear_of is not None and "descend" in self._waypoints:
            # The way down onto the contact passes what stands out above the flap (seed 16 #9: the handle of
            # the front above, between the descend pose and the contact, both clear of it).
            top, bottom = self._waypoints["descend"], self._push_pose(0.0, 0.0)
            targets += [(f"way down ({100 * f:.0f} %)", _pose(top[:3, :3], (1 - f) * top[:3, 3] + f * bottom[:3, 3]))
                        for f in (0.25, 0.5, 0.75)]
        if self.part != "let_go":
            targets += [(f"push {math.degrees(f * self.plan.push_rad):.0f} deg",
                         self._push_pose(f * self.plan.push_rad, 0.0)) for f in (0.0, 0.25, 0.5, 0.75, 1.0)]
        self._q_at = {}
        q0 = q
        for name, T in targets:
            q, ok = ik.solve(q, T, dt_s=self.opening.dt_s, max_steps=400, tolerance_m=5e-3, tolerance_rad=3e-2)
            label = name.replace('_', ' ')
            if not ok:
                return False, f"the arm cannot reach the push's {label} pose"
            # The IK's floor limit slows a geom coming down to the floor; from an arm already on it, a solve can
            # still end below it (seed 14 #9: backing off 6 cm from a wrist on the floor, 2.3 cm into it).
            if self.kinematics.lowest_point_world_m(q) < 0.0:
                return False, f"the arm would go through the floor at the push's {label} pose"
            if self._clear_of is not None:
                obstacles, part, clearance = self._clear_of
                if self.kinematics.points_clearance_m(q, obstacles) < clearance:  # the gripper too
                    return False, f"the arm would hit what was seen at the push's {label} pose"
                if self.kinematics.points_clearance_m(q, part, gripper=False) < clearance:
                    return False, f"the arm would hit the part at the push's {label} pose"
                if name == "over_edge" and any(
                        self.kinematics.points_clearance_m(q0 + f * (q - q0), np.concatenate([obstacles, part]))
                        < clearance for f in (0.2, 0.4, 0.6, 0.8)):
                    return False, "the arm would hit the part or what was seen on its way over the edge"
            self._q_at[name] = q
        return True, ""

    # --- running -----------------------------------------------------------------------------------

    @property
    def finished(self) -> bool:
        return self.phase in ("done", "failed")

    @property
    def pressed_fraction(self) -> float | None:
        """The fraction of the push's cycles (once the tips passed the planned contact) that pressed on the
        flap (``contact_press_m``): the robot's evidence that it moved the flap, not the air; None before."""
        return None if not self._pressed else sum(self._pressed) / len(self._pressed)

    def _enter(self, phase: str, t: float) -> None:
        self.phase, self._phase_t0 = phase, t
        self.events.append((t, f"push: {phase}"))

    def _fail(self, why: str, t: float) -> None:
        self.failure, self.failed_in = why, self.phase
        self.phase = "failed"
        self.events.append((t, f"push failed: {why}"))

    def _tips(self, q: np.ndarray) -> np.ndarray:
        """Where the closed pads' tips are with the joints at ``q`` (world, m)."""
        T = self.kinematics.T_world_grasp(q)
        return T[:3, 3] + TIP_OFFSET_M * T[:3, 2]

    def _contact_progress(self, tips: np.ndarray) -> float:
        """The tips' angle about the estimated axis from the push's start (the robot's measure)."""
        T0 = np.eye(4)
        T0[:3, 3] = self.plan.contact
        T1 = np.eye(4)
        T1[:3, 3] = tips
        return measured_progress(self.plan.xi_world, T0, T1)

    def _track(self, T_target: np.ndarray, q_meas: np.ndarray, t: float) -> None:
        self.q_cmd = self.ik.step(self.q_cmd, T_target, self.opening.dt_s, q_measured=q_meas)
        distance, _ = pose_error(self.kinematics.T_world_grasp(self.q_cmd), T_target)
        if distance <= self.opening.tracking_limit_m:
            self._bad_since = None
        elif self._bad_since is None:
            self._bad_since = t
        elif t - self._bad_since > self.opening.tracking_timeout_s:
            self._fail(f"the arm could not follow the {self.phase.replace('_', ' ')} motion", t)

    def cycle(self) -> None:
        """One control cycle: the next set point, then ``1 / control_rate_hz`` s on the robot."""
        if self.finished:
            return
        t, o = self.robot.time_s(), self.opening
        q_meas = np.asarray(self.robot.joint_positions(), dtype=float)
        if self.phase == "carry_back":
            self._carry_cycle(q_meas, t)
        elif self.phase == "release":
            if not self.events or self.events[-1][1] != "push: release":
                self.events.append((t, "push: release"))
            if self._let_go_t is None:
                # First the set point comes to the measured joints (at the IK's speeds), so that the soft arm no
                # longer pulls on the part; letting go with it pulling moved a flap 13 deg (seed 14 #129).
                self.q_cmd = step_towards(self.q_cmd, q_meas, o.ik, o.dt_s)
                if t - self._phase_t0 >= self.config.relax_s:
                    self.robot.set_gripper(False)
                    self._let_go_t = t
            elif t - self._let_go_t >= o.gripper_close_time_s:
                self.robot.set_stiffness(np.asarray(o.approach_stiffness_nm_rad))  # accurate moves round the edge
                self._start_move("back_off", t)
        elif self.phase in JOINT_PHASES:
            if self._move is None:  # a press alone starts here, from where the arm is
                self.robot.set_stiffness(np.asarray(o.approach_stiffness_nm_rad))
                self._start_move(self.phase, t)
            self.q_cmd = self._move.q(t + o.dt_s)
            self._arrive(q_meas, t)
        elif self.phase in self._waypoints:
            self._track(self._move.pose(t + o.dt_s), q_meas, t)
            self._arrive(q_meas, t)
        elif self.phase == "push":
            self._push_cycle(q_meas, t)
        elif self.phase == "lift":
            self._track(self._move.pose(t + o.dt_s), q_meas, t)
            if not self.finished and self._move.finished(t):
                self._enter("done", t)
        if not self.finished:
            self.robot.command_joint_positions(self.q_cmd)
        self.robot.step(o.dt_s)

    def _carry_cycle(self, q_meas: np.ndarray, t: float) -> None:
        """The grasp carries the flap back along the estimated arc at the push's speed, then lets go."""
        if not self.events:
            self.events.append((t, "push: carry_back"))
        c, o = self.config, self.opening
        carry = self.plan.carry_back_rad
        self._carry_cmd = min(self._carry_cmd + c.push_speed_m_s / self._lever_m * o.dt_s, carry)
        self._track(self._carry_pose(self._carry_cmd), q_meas, t)
        if self.finished or self._carry_cmd < carry:
            self._carried_t = t
            return
        # Then, once the measured grasp is there or has had ``relax_s`` to settle (the soft arm lags under
        # the flap's weight; the push measures its contact's progress from where it starts), let go.
        distance, _ = pose_error(self.kinematics.T_world_grasp(q_meas), self.plan.T_world_grasp_now)
        if distance <= 2.0 * o.reach_tolerance_m or t - self._carried_t >= c.relax_s:
            self.phase, self._phase_t0 = "release", t

    def _arrive(self, q_meas: np.ndarray, t: float) -> None:
        """Past the move's time: on to the next phase once the measured TCP is at the waypoint."""
        if self.finished or not self._move.finished(t):
            return
        o = self.opening
        distance, _ = pose_error(self.kinematics.T_world_grasp(q_meas), self._waypoints[self.phase])
        if distance <= 2.0 * o.reach_tolerance_m:
            self._next_after(self.phase, t)
        elif t > self._move.t0 + self._move.duration_s + o.reach_timeout_s:
            self._fail(f"the {self.phase.replace('_', ' ')} pose was not reached", t)

    def _start_move(self, phase: str, t: float) -> None:
        c = self.config
        if phase in JOINT_PHASES:
            self._move = JointMove(self.q_cmd, self._q_at[phase], self.opening.ik.max_velocity_rad_s, t)
        else:
            self._move = CartesianMove(self.kinematics.T_world_grasp(self.q_cmd), self._waypoints[phase],
                                       c.move_speed_m_s, c.move_speed_rad_s, t)
        self._enter(phase, t)

    def _next_after(self, phase: str, t: float) -> None:
        order = list(self._waypoints)
        if phase != order[-1]:
            self._start_move(order[order.index(phase) + 1], t)
            return
        if self.part == "let_go":
            self._enter("done", t)
            return
        self.robot.set_gripper(True)  # closed pads press as one
        self.robot.set_stiffness(np.asarray(self.opening.opening_stiffness_nm_rad))  # a soft press
        self._phi_cmd = 0.0
        self._best = (0.0, t)
        self._enter("push", t)

    def _press_m(self, tips: np.ndarray, phi: float) -> float:
        """How far the set point's tips lie beyond the measured ``tips``, into the face turned by ``phi`` (m):
        about ``press_m`` or more while the pads press on the flap, near 0 in the air."""
        lag = self._tips(self.q_cmd) - tips
        return float(lag @ (exp_twist_matrix(self.plan.xi_world, phi)[:3, :3] @ self.plan.normal))

    def _push_cycle(self, q_meas: np.ndarray, t: float) -> None:
        c, o = self.config, self.opening
        tips = self._tips(q_meas)
        phi = self._contact_progress(tips)
        self.pushed_rad = max(self.pushed_rad, phi)
        if phi > 0.0:
            self._pressed.append(self._press_m(tips, phi) >= c.contact_press_m)
        if phi >= self.plan.push_rad:
            T = self.kinematics.T_world_grasp(self.q_cmd)
            T_up = T.copy()
            T_up[2, 3] += c.clearance_m
            self._move = CartesianMove(T, T_up, c.move_speed_m_s, c.move_speed_rad_s, t)
            self._enter("lift", t)
            return
        if not self._at_contact:
            start = self._push_pose(0.0, c.press_m)
            near = np.linalg.norm(tips - (start[:3, 3] + TIP_OFFSET_M * start[:3, 2])) <= c.contact_reach_m
            # Held off it (by a flap less open still) for as long as a stall takes: push on from where the tips are.
            self._at_contact = bool(near or t - self._phase_t0 > c.stall_time_s)
            if not self._at_contact:  # still coming down onto the contact: not yet a stall
                self._best = (max(self._best[0], phi), t)
                self._track(start, q_meas, t)
                return
        if phi > self._best[0] + c.stall_progress_rad:
            self._best = (phi, t)
        elif t - self._best[1] > c.stall_time_s:
            self._fail(f"the flap stopped after {math.degrees(self.pushed_rad):.0f} deg of pushing", t)
            return
        self._phi_cmd = min(self._phi_cmd + c.push_speed_m_s / self._lever_m * o.dt_s, phi + c.max_lead_rad,
                            self.plan.push_rad + c.max_lead_rad)
        self._track(self._push_pose(self._phi_cmd, c.press_m), q_meas, t)


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T
