"""Where the mobile base stands to press a bottom flap on when it cannot from where it let go.

Usage (inside :func:`~screwgraph.trials.push_step.plan_push_elsewhere`, once the grasp can let go)::

    stance = choose_push_stance(plan, T_world_grasp0, MOBILE_BASE.lift_heights_m, part_world, obstacles_world)
    if stance.T_world_base is not None:   # else stance.reason says why not
        ... let go, move the platform there, then PushFinish(..., part="press") ...

Why: a low bottom flap ends under the arm that pulled it, near the floor. :mod:`~screwgraph.control.push_finish`
lets go and presses it on from above, but from the stance that suited the pull the arm may not reach over the
flap's free edge (campaign seed 16 #9 and #273, seed 15 #297: the push's round-edge, over-edge or last poses
out of reach from every carry-back). Pressing down on a flap from above is the arm's easiest motion from a
stance nearer the part. So the base placement's candidate poses in front of the part are tried, each:

1. its platform clear of the flap from where it is let go to the push's end (its seen points turned along the
   estimated arc) and in front of the part's face (``BasePlacementConfig.clearance_m``);
2. the arm arriving (at home) clear of what the camera saw and of the open flap;
3. a quick screen: the wrist inside its reach (``reach_margin_m``) at the press's descend pose and its end;
4. for the ``max_ik_candidates`` best screened, the press checked by IK from home
   (:class:`~screwgraph.control.push_finish.PushFinish` with ``part="press"``): the arm, gripper included,
   clear of what was seen (campaign seed 16 #9: the gripper's housing ran into the handle of the front
   above), its links clear of the flap.

The first that passes, in the screen's order (the most wrist margin first), is chosen.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from screwgraph.control.base_placement import BasePlacementConfig, SceneClearance, _candidates, _platform_clear, _wrist
from screwgraph.control.opening_config import OpeningConfig
from screwgraph.control.opening_schedule import exp_twist_matrix
from screwgraph.control.push_finish import PushConfig, PushFinish, PushPlan, pressing_rotation
from screwgraph.control.robot_kinematics import RobotKinematics
from screwgraph.errors import InputError
from screwgraph.robots.iiwa14 import HOME_Q_RAD

__all__ = ["PushStance", "PushStanceConfig", "choose_push_stance", "flap_points"]


@dataclass(frozen=True)
class PushStanceConfig:
    """The candidates of :func:`choose_push_stance` (the base placement's, and nearer: a press from above
    reaches down in front of the arm)."""

    distances_m: tuple[float, ...] = (0.45, 0.55, 0.65, 0.75, 0.85, 0.95)
    part_contact_radius_m: float = 0.15  #: the flap's points this near the contact are the gripper's business
    #: The press's IK samples keep the arm, gripper included, this far from what was seen: its way down
    #: onto the contact is a joint motion of the soft arm, not the sampled line (seed 16 #9: sampled 2.3 cm
    #: from the handle of the front above, the gripper's housing came down onto it).
    clearance_m: float = 0.04
    max_points: int = 400  #: the flap's seen points are subsampled to this many for the clearance checks

    def __post_init__(self):
        if not self.distances_m or not all(isinstance(d, (int, float)) and 0.3 <= d <= 1.5 for d in self.distances_m):
            raise InputError(f"PushStanceConfig.distances_m must be distances from 0.3 to 1.5 m, got {self.distances_m!r}")
        for name in ("part_contact_radius_m", "max_points", "clearance_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"PushStanceConfig.{name} must be a positive number, got {value!r}")


@dataclass(frozen=True)
class PushStance:
    """The chosen stance for a press (:func:`choose_push_stance`): ``T_world_base`` None when there is none,
    and ``reason`` then says why."""

    T_world_base: np.ndarray | None
    reason: str
    tilt_deg: float | None = None
    n_candidates: int = 0
    n_checked: int = 0
    cpu_s: float = 0.0

    @property
    def position_world_m(self) -> tuple[float, float, float] | None:
        return None if self.T_world_base is None else tuple(float(v) for v in self.T_world_base[:3, 3])

    @property
    def yaw_deg(self) -> float | None:
        if self.T_world_base is None:
            return None
        return math.degrees(math.atan2(self.T_world_base[1, 0], self.T_world_base[0, 0]))


def flap_points(plan: PushPlan, part_world: np.ndarray, angles_rad, max_points: int = 400) -> np.ndarray:
    """The part's seen points (closed, as the camera saw them) turned along the estimated arc to each of
    ``angles_rad`` (from closed), subsampled evenly to at most ``max_points`` per angle."""
    points = np.asarray(part_world, dtype=float).reshape(-1, 3)
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) > max_points:
        points = points[np.linspace(0, len(points) - 1, int(max_points)).astype(int)]
    out = []
    for angle in angles_rad:
        T = exp_twist_matrix(plan.xi_world, float(angle))
        out.append(points @ T[:3, :3].T + T[:3, 3])
    return np.concatenate(out) if out else np.zeros((0, 3))


def choose_push_stance(plan: PushPlan, T_world_grasp0: np.ndarray, base_heights_m, part_world: np.ndarray,
                       obstacles_world: np.ndarray | None = None, opening: OpeningConfig = OpeningConfig(),
                       push: PushConfig = PushConfig(), placement: BasePlacementConfig = BasePlacementConfig(),
                       config: PushStanceConfig = PushStanceConfig()) -> PushStance:
    """Where to stand to press the flap of ``plan`` on from above, with the arm arriving at home and its
    gripper open: see the module docstring. ``T_world_grasp0``: the grasp where the opening began (the flap
    closed; the TCP's z into the part), in front of which the candidates stand. ``part_world``: the part's seen points
    (closed); ``obstacles_world``: the rest of what was seen (None: nothing)."""
    cpu0 = time.process_time()
    if plan.contact is None:
        raise InputError(f"nothing to push: {plan.reason}")
    if part_world is None or not len(np.asarray(part_world).reshape(-1, 3)):
        return PushStance(None, "the part's points were not seen")
    heights = tuple(float(h) for h in np.atleast_1d(np.asarray(base_heights_m, dtype=float)))
    if not heights or not all(math.isfinite(h) and h >= 0.0 for h in heights):
        raise InputError(f"the base heights must be finite and at least 0 m, got {base_heights_m!r}")
    start, end = plan.theta_contact_rad, plan.theta_contact_rad + plan.push_rad
    swept = flap_points(plan, part_world, np.linspace(start, end, 4), config.max_points)
    now = flap_points(plan, part_world, [start], config.max_points)
    now = now[np.linalg.norm(now - plan.contact, axis=1) > config.part_contact_radius_m]
    obstacles = np.zeros((0, 3)) if obstacles_world is None else np.asarray(obstacles_world, dtype=float).reshape(-1, 3)
    # The candidates stand in front of the face as for a grasp: the handle's frame, z out of the part.
    grasp0 = np.asarray(T_world_grasp0, dtype=float) @ np.diag([1.0, -1.0, -1.0, 1.0])
    stance_config = replace(placement, distances_m=config.distances_m)
    candidates = _candidates(grasp0, heights, stance_config, None)
    n_candidates = len(candidates)
    # 1. The platform clear of the flap along the push, in front of the part.
    candidates = [T for T in candidates if _platform_clear(T, swept, grasp0[:3, 3], grasp0[:3, 2], placement)]
    if not candidates:
        return PushStance(None, f"the platform would stand on the open flap at every one of the {n_candidates} "
                                "poses tried", n_candidates=n_candidates, cpu_s=time.process_time() - cpu0)
    # 2. Arriving at home clear of what was seen and of the open flap.
    arriving = []
    for T in candidates:
        kinematics = RobotKinematics(T)
        if SceneClearance(kinematics, grasp0, obstacles, None, placement).arrival_clear(HOME_Q_RAD) \
                and kinematics.points_clearance_m(HOME_Q_RAD, now) >= placement.obstacle_clearance_m:
            arriving.append(T)
    if not arriving:
        return PushStance(None, f"the arm would arrive inside what was seen or the open flap at every one of the "
                                f"{len(candidates)} poses clear of it", n_candidates=n_candidates,
                          cpu_s=time.process_time() - cpu0)
    # 3. The wrist's reach at the press's descend pose and end (pointing down: the first tilt).
    wrist = _wrist()
    up = np.array([0.0, 0.0, 1.0])
    end_T = exp_twist_matrix(plan.xi_world, plan.push_rad)
    contact_end = end_T[:3, :3] @ plan.contact + end_T[:3, 3]
    screened = []
    for T in arriving:
        R = pressing_rotation(plan.xi_world[:3], plan.contact - T[:3, 3], math.radians(push.tilts_deg[0]))
        T_base_world = np.linalg.inv(T)
        margins = []
        for tips in (plan.contact + push.clearance_m * up, contact_end):
            T_tcp = np.eye(4)
            T_tcp[:3, :3] = R
            T_tcp[:3, 3] = tips
            margins.append(wrist.margin(T_base_world @ T_tcp))
        if min(margins) >= placement.reach_margin_m:
            screened.append((min(margins), T))
    if not screened:
        return PushStance(None, f"the press is out of the wrist's reach from every one of the {len(arriving)} poses "
                                "the arm can arrive at", n_candidates=n_candidates, cpu_s=time.process_time() - cpu0)
    screened.sort(key=lambda m_T: -m_T[0])
    reasons, checked = [], 0
    for _, T in screened[:placement.max_ik_candidates]:
        checked += 1
        kinematics = RobotKinematics(T)
        near = [p[np.linalg.norm(p - T[:3, 3], axis=1) < placement.obstacle_range_m] for p in (obstacles, now)]
        press = PushFinish(None, kinematics, plan, HOME_Q_RAD, opening, push, part="press", q_start=HOME_Q_RAD,
                           clear_of=(*near, config.clearance_m))
        if press.feasible:
            return PushStance(T, "", tilt_deg=press.tilt_deg, n_candidates=n_candidates, n_checked=checked,
                              cpu_s=time.process_time() - cpu0)
        reasons.append(press.infeasible_reason)
    return PushStance(None, f"IK reached no press from the {checked} poses checked ("
                            f"{'; '.join(sorted(set(r for part in reasons for r in part.split('; '))))})",
                      n_candidates=n_candidates, n_checked=checked, cpu_s=time.process_time() - cpu0)
