"""Where a mobile base stands to open a part: the grasp and the predicted opening paths inside the workspace.

Usage::

    hypotheses = opening_hypotheses(T_world_handle, guess.twist_world, guess.joint_type)
    placement = choose_base_pose(T_world_handle, hypotheses, base_height_m=0.3)
    print(placement.T_world_base, placement.summary())

Before the approach, the robot knows the grasp (from the camera's view) and a guess of the joint (the
prior; none at all with ``--prior none``). :func:`opening_hypotheses` turns that into the opening paths the
part may take: the prior's own path, and the generic ways a front at a handle opens (hinged on either
side, a flap up or down, a drawer, a slider either way), the prior's with the most weight. The base pose
on the floor (x, y, yaw) is then chosen (:func:`choose_base_pose`) so that the arm reaches the grasp with
its pre-grasp and follows each likely path with margin:

1. **candidates** face the handle: the base's x within ``yaw_offsets_deg`` of the horizontal line to the
   handle, ``distances_m`` in front of it and ``lateral_m`` to either side; a candidate whose platform
   would stand on a path of the handle, or behind the part's face, is dropped;
2. **a quick screen** ranks them by the wrist's reach at samples along every path (the iiwa's wrist centre
   lies a fixed length behind the TCP along the approach, and must stay between the elbow's folded and
   straight reach of the shoulder): the weight of the paths inside, then the smallest reach margin; the
   best candidate of each distance from the handle goes first;
3. **IK samples** decide among the best ``n_ik_candidates`` (up to ``max_ik_candidates`` while none has
   every path inside): the pre-grasp and grasp
   (:func:`~screwgraph.control.grasp_motions.plan_grasp`), with the arm above the floor there and in
   front of the handle's plane all the way from the home posture to the pre-grasp, then IK continued from the grasp along each path
   to ``path_samples`` points, the gripper turning with the part by ``rotation_fraction`` about the
   bar and the closing axis (the controller leaves those rotations free, and the pads drag the gripper
   along: measured 60-70 %); a path counts
   when every sample converges with every joint at least ``min_joint_margin`` (a fraction of its range)
   from its limits, the elbow bent by ``min_elbow_bend_deg`` at least and the arm ``floor_clearance_m``
   above the floor. The most weight wins, then a pre-grasp standoff of at least ``preferred_standoff_m``,
   then the largest joint margin.

The base stays still while opening (the paper's set-up). Units: metres, radians; frames: world.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from screwgraph.control.differential_ik import DifferentialIK
from screwgraph.control.grasp_motions import (
    APPROACH_CLEARANCE_M,
    approach_sweep_clearance_m,
    follow_measured_rotation,
    grasp_candidates,
    plan_grasp,
)
from screwgraph.control.grasp_tilt import GraspTilt
from screwgraph.control.opening_config import OpeningConfig
from screwgraph.control.opening_schedule import hinge_lever_m, target_pose
from screwgraph.control.robot_kinematics import RobotKinematics, arm_kinematics_model, base_pose_world
from screwgraph.errors import InputError
from screwgraph.robots.iiwa14 import HOME_Q_RAD
from screwgraph.robots.mobile_base import MOBILE_BASE
from screwgraph.screw import JointType, twist_from_joint


@dataclass(frozen=True)
class JointHypothesis:
    """One way the part may open: a normalised twist in the world, how far to open, and a weight."""

    label: str
    joint_type: JointType
    twist_world: np.ndarray
    extent: float  # rad or m
    weight: float = 1.0


@dataclass(frozen=True)
class BasePlacementConfig:
    """The candidates of :func:`choose_base_pose` and what counts as inside the workspace."""

    distances_m: tuple[float, ...] = (0.55, 0.65, 0.75, 0.85, 0.95)
    lateral_m: tuple[float, ...] = (-0.3, -0.15, 0.0, 0.15, 0.3)
    yaw_offsets_deg: tuple[float, ...] = (-30.0, 0.0, 30.0)
    path_samples: int = 3  #: IK points along each path after the grasp (at extent/3, 2/3, 1 for 3)
    screen_samples: int = 6  #: wrist-reach points along each path in the quick screen
    n_ik_candidates: int = 4  #: candidates the quick screen passes to the IK check ...
    max_ik_candidates: int = 12  #: ... and more, up to this many, while none has every path inside
    min_joint_margin: float = 0.01  #: of each joint's range, at every IK sample (the IK keeps 3 deg off the limits already)
    reach_margin_m: float = 0.03  #: the wrist stays this far inside its reach in the screen
    good_joint_margin: float = 0.05  #: a candidate with every path inside and this margin ends the search
    #: The elbow (joint 4) keeps this much bend at every IK sample: a straight arm is at the edge of its
    #: reach, where the IK converges in 300 steps but the controller's one step per cycle lags by 1-2 cm
    #: (measured on campaign seed 4: three flaps stalled with joint 4 at 0 deg, the placement's check
    #: having passed them).
    min_elbow_bend_deg: float = 20.0
    #: How much of the part's rotation about the grasp's x (the bar), y (the closing axis) and z the
    #: gripper is assumed to turn with along a path. The controller commands none about x and 30 % about
    #: y, letting the rest follow the measurement, but the pads' friction drags the gripper along.
    #: Measured on campaign seed 4 (top flaps): #68, a vertical bar, had turned 40 deg about y at 58 deg
    #: of opening; #86, a horizontal bar, 28 deg about x at 46 deg. So the check takes 70 % about both.
    rotation_fraction: tuple[float, float, float] = (0.7, 0.7, 1.0)
    #: The arm's links keep this far above the floor at the grasp, its pre-grasp and every IK sample (with
    #: the lift low, the wrist reaching a bottom flap touched the floor: campaign seed 4, #3).
    floor_clearance_m: float = 0.03
    #: The arm's links stay in front of the plane through the handle's centre (the face's plane, moved out
    #: to the bar axis, where the neighbours' bars are too) by this much along the joint motion from the
    #: home posture to the pre-grasp (:func:`~screwgraph.control.grasp_motions.approach_sweep_clearance_m`):
    #: the approach the controller makes after the base has moved. Campaign seed 5, #21: the home posture
    #: at the chosen pose put the gripper 3 cm into the front above the target, which pushed it 13 deg
    #: open before the approach began.
    approach_clearance_m: float = APPROACH_CLEARANCE_M
    #: A pre-grasp at least this far in front of the bar is preferred (after the paths' weight, before the
    #: joint margin): its open fingers' tips stay 4 cm in front of the bar, and of a neighbouring front's
    #: bar beside it, at the end of the joint motion onto it. At the 4 cm the controller accepts, they are
    #: 1.25 cm in front, and the joint motion's end swept a pad into the bar of the front above (campaign
    #: seed 5, #17 and #98: `unreachable before the grasp`).
    preferred_standoff_m: float = 0.07
    ik_dt_s: float = 0.03  #: the IK's step here (the controller's is 0.01 s): three times fewer iterations
    #: The platform's footprint around the arm's base (m: back, front, half width) and its clearance from
    #: the handle's paths and the part's face.
    footprint_m: tuple[float, float, float] = (MOBILE_BASE.back_m, MOBILE_BASE.front_m, MOBILE_BASE.half_width_m)
    clearance_m: float = 0.1
    #: With the view's points (``obstacles_world``): the arm (the gripper too, in the home posture it
    #: arrives in) keeps this far from every obstacle point at arrival, along the approach, at the grasp
    #: and at every IK sample of a path (the links; the gripper is at the handle, where the face-plane
    #: checks above hold). Campaign seed 11's windows: the home posture 0.3 m up sat 5 cm inside the
    #: table's wall.
    obstacle_clearance_m: float = 0.03
    #: With the part's points (``part_world``): the links keep this far from the part as each path moves
    #: it (its points farther than ``part_grasp_radius_m`` from the handle; nearer, the gripper holds it).
    part_clearance_m: float = 0.02
    part_grasp_radius_m: float = 0.15
    #: Obstacle points farther than this from the arm's base cannot touch the arm (its reach with the
    #: gripper is about 1.2 m): left out at each candidate, for speed.
    obstacle_range_m: float = 1.5


@dataclass(frozen=True)
class BasePlacement:
    """The chosen base pose and why."""

    T_world_base: np.ndarray
    inside: tuple[str, ...]  # the hypotheses whose paths the arm follows from there (IK)
    outside: tuple[str, ...]
    joint_margin: float  # the smallest joint margin (fraction of range) over the grasp and the paths inside
    n_candidates: int
    n_ik_candidates: int
    cpu_s: float
    standoff_m: float = field(default=0.0)
    grasp_tilt: GraspTilt | None = None  # the grasp turned against a flap's opening, or None: straight
    seen_points: int = 0  # the view's obstacle and part points the arm was kept clear of
    dropped_by_view: int = 0  # candidates dropped because the arm would arrive inside what was seen
    #: The hypotheses (also in ``outside``) whose paths crossed every pose the platform could take, so that
    #: the pose was chosen without them.
    crossing: tuple[str, ...] = ()

    @property
    def position_world_m(self) -> tuple[float, float, float]:
        return tuple(float(v) for v in self.T_world_base[:3, 3])

    @property
    def yaw_deg(self) -> float:
        return math.degrees(math.atan2(self.T_world_base[1, 0], self.T_world_base[0, 0]))

    def summary(self) -> str:
        x, y, z = self.position_world_m
        outside = f"; outside: {', '.join(self.outside)}" if self.outside else ""
        return (f"base placed at x {x:.2f}, y {y:.2f} m, yaw {self.yaw_deg:.0f} deg, arm {z:.2f} m up: the grasp and "
                f"{len(self.inside)} of {len(self.inside) + len(self.outside)} predicted paths inside the "
                f"workspace ({', '.join(self.inside) or 'none'}{outside}), joint margin "
                f"{100 * self.joint_margin:.0f} % ({self.n_candidates} poses screened, {self.n_ik_candidates} "
                f"checked by IK, {self.cpu_s:.1f} s)"
                + ("" if not self.seen_points else f"; clear of {self.seen_points} points seen "
                   f"({self.dropped_by_view} poses dropped on arrival)")
                + ("" if not self.crossing else f"; placed without {', '.join(self.crossing)}, whose path "
                   f"crossed every pose the platform could take")
                + ("" if self.grasp_tilt is None else f"; {self.grasp_tilt.summary()}"))


#: The generic fronts a handle may belong to when there is no prior (and, with less weight, beside one):
#: the hinge 35 cm to either side of the handle or 30 cm above or below it, in the face; a drawer; a slider.
_HINGE_OFFSET_SIDE_M, _HINGE_OFFSET_FLAP_M, _FACE_DEPTH_M = 0.35, 0.30, 0.05
#: A hinge farther than this from the handle (m) is planned only as far as a slide (``target_m`` of travel
#: along its arc), not to ``target_rad``: no front has so long a lever (doors and flaps 0.2-0.9 m; the
#: estimator's ``TypeEvidenceConfig.radius_max_m``), and 60 deg of it would sweep more than a metre of
#: floor. A prior has one when the view's fit puts the hinge far off: campaign seed 16 #8, a top flap's
#: prior 5 deg from the true axis but 1.28 m from it, whose path left no base pose clear of it.
LONG_LEVER_M = 1.2
#: A path is planned only while the handle stays this far above the floor (m): no part opens into it.
#: Seed 16 #8: a top flap's prior from the view was a hinge 1.1 m below the handle, 0.33 m up, whose
#: path went 0.3 m into the floor and 0.8 m towards the robot, so that every base pose stood on it.
FLOOR_MARGIN_M = 0.05
#: The index of the iiwa's elbow (joint 4) in the joint vector.
_ELBOW = 3


def opening_hypotheses(T_world_handle: np.ndarray, prior_twist_world=None, prior_type: JointType | None = None,
                       target_rad: float = math.radians(60.0), target_m: float = 0.25,
                       generic_total_weight: float = 0.5, lead_m: float = 0.03) -> list[JointHypothesis]:
    """The paths a part with its handle at ``T_world_handle`` (z out of the part) may open along.

    With a prior (a normalised revolute or prismatic twist), its path first with weight 1 and the seven
    generic ones sharing ``generic_total_weight`` (less than 1, so that a pose from which the prior's path
    is inside always wins over one that covers only generic paths: measured on campaign seed 4, five
    generic paths at 0.25 each outweighed the prior's, and the base stood where 5 of 14 bottom flaps
    left the workspace); without a prior, the generic ones with weight 1 each. Every twist is signed so
    that the handle first moves out of the part. Each path goes to the target (``target_rad``,
    ``target_m``; a hinge more than :data:`LONG_LEVER_M` from the handle: ``target_m`` along its arc; never
    nearer the floor than :data:`FLOOR_MARGIN_M`) plus the controller's lead (``lead_m`` along the path,
    ``OpeningConfig.max_lead_m``): the set point runs that far ahead of the opening it must reach.
    """
    T = np.asarray(T_world_handle, dtype=float)
    p, n = T[:3, 3], T[:3, 2]
    up = np.array([0.0, 0.0, 1.0])
    side = np.cross(up, n)
    if np.linalg.norm(side) < 0.3:  # a face looking up or down: its in-face directions are the handle's
        side = T[:3, 0]
    side /= np.linalg.norm(side)
    vertical = np.cross(n, side)  # in the face
    behind = p - _FACE_DEPTH_M * n
    generic = [
        ("hinged left", JointType.REVOLUTE, vertical, behind - _HINGE_OFFSET_SIDE_M * side),
        ("hinged right", JointType.REVOLUTE, vertical, behind + _HINGE_OFFSET_SIDE_M * side),
        ("flap down", JointType.REVOLUTE, side, behind - _HINGE_OFFSET_FLAP_M * vertical),
        ("flap up", JointType.REVOLUTE, side, behind + _HINGE_OFFSET_FLAP_M * vertical),
        ("drawer", JointType.PRISMATIC, n, None),
        ("slider left", JointType.PRISMATIC, -side, None),
        ("slider right", JointType.PRISMATIC, side, None),
    ]
    def extent(joint_type: JointType, xi: np.ndarray) -> float:
        if joint_type is JointType.PRISMATIC:
            return target_m + lead_m
        lever = max(hinge_lever_m(xi, p), 0.1)
        if lever > LONG_LEVER_M:  # no front has so long a lever: as far as a slide would go
            return min(target_rad, target_m / lever) + lead_m / lever
        return target_rad + lead_m / lever

    hypotheses = []
    if prior_twist_world is not None and prior_type in (JointType.REVOLUTE, JointType.PRISMATIC):
        xi = _outward(np.asarray(prior_twist_world, dtype=float), p, n)
        hypotheses.append(JointHypothesis(f"prior ({prior_type.value})", prior_type, xi,
                                          _above_floor(xi, T, extent(prior_type, xi)), 1.0))
    weight = generic_total_weight / len(generic) if hypotheses else 1.0
    for label, joint_type, axis, point in generic:
        xi = _outward(twist_from_joint(joint_type, axis, point), p, n)
        hypotheses.append(JointHypothesis(label, joint_type, xi, _above_floor(xi, T, extent(joint_type, xi)), weight))
    return hypotheses


def _above_floor(xi: np.ndarray, T_world_handle: np.ndarray, extent: float, samples: int = 64) -> float:
    """``extent``, cut where the handle's path along ``xi`` would come within :data:`FLOOR_MARGIN_M` of the
    floor (a handle already that low keeps its extent)."""
    if T_world_handle[2, 3] <= FLOOR_MARGIN_M:
        return extent
    for k in range(1, samples + 1):
        if target_pose(xi, extent * k / samples, T_world_handle)[2, 3] < FLOOR_MARGIN_M:
            return extent * max(k - 1, 1) / samples
    return extent


def _outward(xi: np.ndarray, p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """``xi`` or ``-xi``, whichever first moves ``p`` along ``n`` (out of the part); a slide in the face keeps its sign."""
    velocity = xi[3:] + np.cross(xi[:3], p)
    return -xi if float(velocity @ n) < -1e-9 else xi


class _WristReach:
    """The iiwa's wrist centre (joints 6 and 7 meet) a fixed length behind the TCP, and its reach from joint 2."""

    def __init__(self):
        model = arm_kinematics_model()
        data = mujoco.MjData(model)
        data.qpos[:] = HOME_Q_RAD
        mujoco.mj_kinematics(model, data)
        tcp = RobotKinematics().T_base_grasp(HOME_Q_RAD)
        anchors = np.array(data.xanchor)
        self.shoulder = anchors[1]  # joint 2 (base frame; the base at the identity)
        self.tool_length = float(np.linalg.norm(tcp[:3, 3] - anchors[5]))
        upper, fore = float(np.linalg.norm(anchors[3] - anchors[1])), float(np.linalg.norm(anchors[5] - anchors[3]))
        elbow = math.radians(180.0 - 117.0)  # joint 4's range, less the IK's 3 deg: the most folded elbow
        self.reach = (math.sqrt(upper**2 + fore**2 - 2 * upper * fore * math.cos(elbow)), upper + fore)

    def margin(self, T_base_tcp: np.ndarray) -> float:
        wrist = T_base_tcp[:3, 3] - self.tool_length * T_base_tcp[:3, 2]
        r = float(np.linalg.norm(wrist - self.shoulder))
        return min(r - self.reach[0], self.reach[1] - r)


_WRIST: _WristReach | None = None


def _wrist() -> _WristReach:
    global _WRIST
    if _WRIST is None:
        _WRIST = _WristReach()
    return _WRIST


def _path(h: JointHypothesis, T_world_handle: np.ndarray, samples: int) -> list[np.ndarray]:
    """Handle poses along the hypothesis at ``extent * k / samples``, k = 1..samples."""
    return [target_pose(h.twist_world, h.extent * k / samples, T_world_handle) for k in range(1, samples + 1)]


def _candidates(T_world_handle: np.ndarray, base_heights_m: tuple[float, ...], config: BasePlacementConfig,
                facing_hint: np.ndarray | None) -> list[np.ndarray]:
    p, n = T_world_handle[:3, 3], T_world_handle[:3, 2]
    n_h = np.array([n[0], n[1], 0.0])
    if np.linalg.norm(n_h) < 0.3:  # a part facing up or down: stand where the hint says
        if facing_hint is None:
            raise InputError("the handle faces up or down: give the side to stand on (facing_hint)")
        n_h = np.array([facing_hint[0], facing_hint[1], 0.0])
    n_h /= np.linalg.norm(n_h)
    t_h = np.array([-n_h[1], n_h[0], 0.0])
    facing = math.atan2(-n_h[1], -n_h[0])
    out = []
    for height in base_heights_m:
        for d in config.distances_m:
            for lateral in config.lateral_m:
                xy = p[:2] + d * n_h[:2] + lateral * t_h[:2]
                for offset in config.yaw_offsets_deg:
                    out.append(base_pose_world((xy[0], xy[1], height), facing + math.radians(offset)))
    return out


def _platform_clear(T_world_base: np.ndarray, points: np.ndarray, face_point: np.ndarray, face_normal: np.ndarray,
                    config: BasePlacementConfig) -> bool:
    """Whether the platform's footprint keeps ``clearance_m`` from the handle's path and stays in front of the face."""
    back, front, half_width = config.footprint_m
    local = (points - T_world_base[:3, 3]) @ T_world_base[:3, :3]  # in the base frame
    c = config.clearance_m
    inside = (local[:, 0] > -back - c) & (local[:, 0] < front + c) & (np.abs(local[:, 1]) < half_width + c)
    if inside.any():
        return False
    corners = np.array([[x, y, 0.0] for x in (-back, front) for y in (-half_width, half_width)])
    corners_world = T_world_base[:3, 3] + corners @ T_world_base[:3, :3].T
    n_h = np.array([face_normal[0], face_normal[1], 0.0])
    if np.linalg.norm(n_h) < 0.3:
        return True
    n_h /= np.linalg.norm(n_h)
    return bool(np.all((corners_world[:, :2] - face_point[:2]) @ n_h[:2] > c))


def choose_base_pose(T_world_handle: np.ndarray, hypotheses: list[JointHypothesis],
                     base_height_m: float | tuple[float, ...],
                     config: BasePlacementConfig = BasePlacementConfig(),
                     opening: OpeningConfig = OpeningConfig(), facing_hint: np.ndarray | None = None,
                     tilts: tuple[GraspTilt, ...] = (), obstacles_world: np.ndarray | None = None,
                     part_world: np.ndarray | None = None) -> BasePlacement:
    """The base pose from which the grasp and the most weight of ``hypotheses`` stay inside the workspace.

    ``T_world_handle``: the grasp target (z out of the part). ``base_height_m``: the arm's base height
    above the floor, or the heights a lift can put it at (each is tried). Raises InputError when no
    candidate reaches the grasp with its pre-grasp. ``tilts``: grasps turned against a flap's opening
    (:func:`~screwgraph.control.grasp_tilt.grasp_tilts`) checked before the straight one at each pose, the
    most tilted first; the most tilted is chosen unless another brings more weight inside, a preferred
    standoff, or a joint margin of ``good_joint_margin`` it lacks (:attr:`BasePlacement.grasp_tilt`).
    ``obstacles_world`` (n, 3): what the camera saw besides the part (e.g.
    :func:`~screwgraph.perception.seen_scene.seen_scene`); the arm keeps ``obstacle_clearance_m`` from
    them. ``part_world`` (m, 3): the part's face, which each path moves; the links keep
    ``part_clearance_m`` from it (:class:`SceneClearance`). The platform keeps ``clearance_m`` from every
    path; when no pose does, the paths that cross every pose are left out and counted outside
    (:attr:`BasePlacement.crossing`).
    """
    cpu0 = time.process_time()
    T_world_handle = np.asarray(T_world_handle, dtype=float)
    heights = tuple(float(h) for h in np.atleast_1d(np.asarray(base_height_m, dtype=float)))
    if not heights or not all(math.isfinite(h) and h >= 0.0 for h in heights):
        raise InputError(f"the base heights must be finite and at least 0 m, got {base_height_m!r}")
    wrist = _wrist()
    screen_paths = {h.label: _path(h, T_world_handle, config.screen_samples) for h in hypotheses}
    candidates = _candidates(T_world_handle, heights, config, facing_hint)
    n_candidates = len(candidates)
    clear_of = {h.label: np.array([_platform_clear(T, np.array([X[:3, 3] for X in screen_paths[h.label]]
                                                               + [T_world_handle[:3, 3]]),
                                                   T_world_handle[:3, 3], T_world_handle[:3, 2], config)
                                   for T in candidates], dtype=bool) for h in hypotheses}
    keep = np.logical_and.reduce([clear_of[h.label] for h in hypotheses]) if hypotheses else np.ones(n_candidates, bool)
    crossing: tuple[str, ...] = ()
    if not keep.any():
        # A path that crosses every pose the platform could take (a far-off hinge from the view swinging the
        # handle down through the floor in front of the part: campaign seeds 11 #196 and 16 #262) cannot be
        # kept clear of; stand for the others and count it outside.
        crossing = tuple(h.label for h in hypotheses if not clear_of[h.label].any())
        rest = [h for h in hypotheses if h.label not in crossing]
        rest_keep = np.logical_and.reduce([clear_of[h.label] for h in rest]) if crossing and rest else keep
        if rest_keep.any():
            hypotheses, keep = rest, rest_keep
        else:
            crossing = ()
    candidates = [T for T, k in zip(candidates, keep) if k]
    n_platform_clear = len(candidates)
    if obstacles_world is not None and len(obstacles_world):
        # The cheap part of the scene check first: the arm must arrive (at home) clear of what was seen.
        candidates = [T for T in candidates
                      if SceneClearance(RobotKinematics(T), T_world_handle, obstacles_world, None, config)
                      .arrival_clear(HOME_Q_RAD)]
    seen_points = sum(0 if p is None else len(np.asarray(p).reshape(-1, 3)) for p in (obstacles_world, part_world))
    options = sorted(tilts, key=lambda t: abs(t.angle_rad), reverse=True) + [None]  # the most tilted first
    screened = []
    for T_world_base in candidates:
        T_base_world = np.linalg.inv(T_world_base)
        ranks = [_screen(wrist, T_base_world, T_world_handle, hypotheses, screen_paths,
                         option, config) for option in options]
        ranks = [r for r in ranks if r is not None]
        if ranks:
            screened.append((max(ranks), T_world_base))
    screened = _spread_over_distances(screened, T_world_handle)
    best = None
    ik_paths = {h.label: _path(h, T_world_handle, config.path_samples) for h in hypotheses}
    checked = 0
    for rank, (_, T_world_base) in enumerate(screened[:config.max_ik_candidates]):
        if rank >= config.n_ik_candidates and best is not None and not best[3]:
            break  # the first ones already found a pose with every path inside
        checked += 1
        kinematics = RobotKinematics(T_world_base)
        ik = DifferentialIK(kinematics, opening.ik)
        clear = SceneClearance(kinematics, T_world_handle, obstacles_world, part_world, config)
        enough = False
        for option in options:
            checked_pose = _check_pose(kinematics, ik, T_world_handle, hypotheses, ik_paths, option, config, opening,
                                       clear)
            if checked_pose is None:
                continue
            inside, outside, weight, margin, standoff = checked_pose
            good_standoff = standoff >= config.preferred_standoff_m - 1e-9
            # The most tilted grasp wins ties: it ends nearest the straight grasp's orientation, which the pads'
            # drag turns the straight one away from (grasp_tilt). It loses to more weight inside, a preferred
            # standoff, or a good margin that only a less tilted grasp has.
            tilted = 0.0 if option is None else round(abs(option.angle_rad), 6)
            score = (round(weight, 6), good_standoff, margin >= config.good_joint_margin, tilted, margin)
            if best is None or score > best[0]:
                best = (score, T_world_base, tuple(inside), tuple(outside), margin, standoff, option)
            enough = not outside and margin >= config.good_joint_margin and good_standoff
            if enough:
                break  # every path inside with room to spare
        if enough:
            break  # ... and no other pose can do better on weight
    if best is None:
        where = f"({', '.join(f'{v:.2f}' for v in T_world_handle[:3, 3])}) m"
        if not n_platform_clear:
            raise InputError(f"no base pose reaches the grasp at {where}: the platform would stand on a predicted "
                             f"path of the handle at every one of the {n_candidates} poses on the floor tried")
        raise InputError(f"no base pose reaches the grasp at {where} with its pre-grasp ({len(candidates)} poses on "
                         f"the floor screened, {checked} checked by IK)")
    _, T_world_base, inside, outside, margin, standoff, chosen_tilt = best
    return BasePlacement(T_world_base=T_world_base, inside=inside, outside=outside + crossing,
                         joint_margin=float(margin), crossing=crossing,
                         n_candidates=len(candidates), n_ik_candidates=checked, cpu_s=time.process_time() - cpu0,
                         standoff_m=float(standoff), grasp_tilt=chosen_tilt, seen_points=seen_points,
                         dropped_by_view=n_platform_clear - len(candidates))


class SceneClearance:
    """The arm's clearance from what the camera saw, at one base pose (see :func:`choose_base_pose`).

    Args:
        kinematics: the arm at the candidate pose.
        T_world_handle: the grasp (the part's points nearer than ``part_grasp_radius_m`` to it are the
            gripper's business).
        obstacles_world, part_world: the view's points (None or empty: nothing to keep clear of).
        config: the clearances and ``obstacle_range_m``.
    """

    def __init__(self, kinematics: RobotKinematics, T_world_handle: np.ndarray, obstacles_world, part_world,
                 config: BasePlacementConfig):
        self.kinematics, self.config = kinematics, config
        T_world_handle = np.asarray(T_world_handle, dtype=float)
        self.T_handle_world = np.linalg.inv(T_world_handle)
        base = kinematics.T_world_base[:3, 3]

        def within_range(points) -> np.ndarray:
            points = np.zeros((0, 3)) if points is None else np.asarray(points, dtype=float).reshape(-1, 3)
            return points[np.linalg.norm(points - base, axis=1) < config.obstacle_range_m]

        self.obstacles = within_range(obstacles_world)
        part = within_range(part_world)
        self.part = part[np.linalg.norm(part - T_world_handle[:3, 3], axis=1) > config.part_grasp_radius_m]

    @property
    def active(self) -> bool:
        return bool(len(self.obstacles) or len(self.part))

    def arrival_clear(self, q_home: np.ndarray) -> bool:
        """The arm, gripper included, in the posture it arrives in, clear of the obstacles."""
        return self.kinematics.points_clearance_m(q_home, self.obstacles) >= self.config.obstacle_clearance_m

    def links_clear(self, q: np.ndarray, T_world_handle_now: np.ndarray | None = None) -> bool:
        """The links at ``q`` clear of the obstacles and, with the handle moved to ``T_world_handle_now``,
        of the part moved with it."""
        if self.kinematics.points_clearance_m(q, self.obstacles, gripper=False) < self.config.obstacle_clearance_m:
            return False
        if T_world_handle_now is None or not len(self.part):
            return True
        motion = np.asarray(T_world_handle_now, dtype=float) @ self.T_handle_world
        moved = self.part @ motion[:3, :3].T + motion[:3, 3]
        return self.kinematics.points_clearance_m(q, moved, gripper=False) >= self.config.part_clearance_m


def _check_pose(kinematics: RobotKinematics, ik: DifferentialIK, T_world_handle: np.ndarray,
                hypotheses: list[JointHypothesis], ik_paths: dict, tilt: GraspTilt | None,
                config: BasePlacementConfig, opening: OpeningConfig,
                clear: SceneClearance | None = None) -> tuple | None:
    """At one base pose, with the grasp straight (``tilt`` None) or tilted: the hypotheses inside and
    outside, their weight, the joint margin and the pre-grasp standoff; None when the grasp is not
    reached with its pre-grasp, touches the floor, or its approach sweeps through the face or (with
    ``clear``) comes near what the camera saw. Whether the arm arrives clear of it is checked before
    (:func:`choose_base_pose` drops those candidates before the screen)."""
    seen = clear is not None and clear.active
    lower, upper = opening.ik.lower_rad, opening.ik.upper_rad
    min_elbow = math.radians(config.min_elbow_bend_deg)
    planned = plan_grasp(ik, kinematics.T_world_grasp(HOME_Q_RAD), HOME_Q_RAD, T_world_handle, opening,
                         dt_s=config.ik_dt_s, tilt=tilt)
    if planned is None:
        return None
    T_grasp, q_pre, standoff = planned
    q_grasp, _ = ik.solve(q_pre, T_grasp, dt_s=config.ik_dt_s, max_steps=400, tolerance_m=2e-4,
                          tolerance_rad=2e-3)
    margin = _joint_margin(np.stack([q_grasp, q_pre]), lower, upper)
    if min(kinematics.lowest_point_world_m(q) for q in (q_pre, q_grasp)) < config.floor_clearance_m:
        return None  # the arm would touch the floor at the grasp
    if approach_sweep_clearance_m(kinematics, HOME_Q_RAD, q_pre, T_world_handle) < config.approach_clearance_m:
        return None  # the approach from the home posture would sweep the arm through the part's face
    if seen and not all(clear.links_clear(q) for q in [*(HOME_Q_RAD + f * (q_pre - HOME_Q_RAD) for f in
                                                         np.linspace(0.0, 1.0, 6)[1:]), q_grasp]):
        return None  # the approach or the grasp would bring the arm into something the camera saw
    inside, outside, weight = [], [], 0.0
    T_handle_grasp = np.linalg.inv(T_world_handle) @ T_grasp  # the grasp held along the path
    for h in hypotheses:
        q, ok, path_margin = q_grasp, True, 1.0
        for T_handle in ik_paths[h.label]:
            # The gripper turns with the part by rotation_fraction (measured in the closed loop).
            T_set = follow_measured_rotation(T_handle @ T_handle_grasp, kinematics.T_world_grasp(q),
                                             config.rotation_fraction)
            q, converged = ik.solve(q, T_set, dt_s=config.ik_dt_s, max_steps=300, tolerance_m=1e-3,
                                    tolerance_rad=1e-2)
            path_margin = min(path_margin, _joint_margin(q[None], lower, upper))
            if not converged or path_margin < config.min_joint_margin or abs(q[_ELBOW]) < min_elbow \
                    or kinematics.lowest_point_world_m(q) < config.floor_clearance_m \
                    or seen and not clear.links_clear(q, T_handle):
                ok = False
                break
        if ok:
            inside.append(h.label)
            weight += h.weight
            margin = min(margin, path_margin)
        else:
            outside.append(h.label)
    return inside, outside, weight, margin, standoff


def _screen(wrist: _WristReach, T_base_world: np.ndarray, T_world_handle: np.ndarray,
            hypotheses: list[JointHypothesis], screen_paths: dict, tilt: GraspTilt | None,
            config: BasePlacementConfig) -> tuple[float, float] | None:
    """The quick screen's rank of one base pose for one grasp: the weight of the paths whose wrist stays
    inside its reach, then the smallest reach margin; None when the grasp itself is out of reach."""
    grasp_margin = wrist.margin(T_base_world @ grasp_candidates(T_world_handle, tilt)[0])
    if grasp_margin < config.reach_margin_m:
        return None
    weight, smallest = 0.0, grasp_margin
    for h in hypotheses:
        margins = [wrist.margin(T_base_world @ grasp_candidates(T, tilt)[0]) for T in screen_paths[h.label]]
        if min(margins) >= config.reach_margin_m:
            weight += h.weight
            smallest = min(smallest, min(margins))
    return round(weight, 6), smallest


def _spread_over_distances(screened: list, T_world_handle: np.ndarray) -> list:
    """The screened candidates in the order the IK check takes them: the best of each distance from the
    handle (and each lift height) first (the screen's reach margin cannot tell a drawer's folded elbow
    from a door's, and distance is what decides it), then the rest, each group best first."""
    screened = sorted(screened, key=lambda s: s[0], reverse=True)
    seen, first, rest = set(), [], []
    for item in screened:
        group = (round(float(np.linalg.norm(item[1][:2, 3] - T_world_handle[:2, 3])), 2), round(float(item[1][2, 3]), 3))
        (rest if group in seen else first).append(item)
        seen.add(group)
    return first + rest


def _joint_margin(qs: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    return float(np.min(np.minimum(qs - lower, upper - qs) / (upper - lower)))
