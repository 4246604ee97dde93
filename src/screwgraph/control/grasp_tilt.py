"""The grasp turned against a flap's opening, about the bar or about the closing axis.

Usage::

    tilts = grasp_tilts(T_world_handle, xi_prior_world, JointType.REVOLUTE, target_rad=1.05,
                        bar_width_m=0.02, bar_depth_m=0.045)   # the largest first; () when none applies
    for tilt in tilts:
        candidates = grasp_candidates(T_world_handle, tilt)
        robot.set_gripper(False, open_width_m=tilt.open_width_m)

The straight grasp (:func:`~screwgraph.control.grasp_motions.grasp_candidates` with no tilt) approaches
along the face's normal. A flap turns about a horizontal hinge, and the pads' friction drags the grasp
along (about 70 %, measured: ``BasePlacementConfig.rotation_fraction``): a bottom flap's face ends looking
at the floor, and the gripper ends pointing up at the handle from below, its wrist under the lowered
handle. With the handle low (a bottom flap's below 0.5 m), the wrist then reaches the floor and the path
leaves the workspace before the target (campaign seed 7: 0 of 18 such flaps opened, all ``unreachable``
at 48-59 deg of about 60). Turned in advance *against* the opening by ``fraction * target`` (each of
``fractions``), the grasp starts from above a bottom flap and ends near the straight grasp's orientation,
the wrist behind the handle rather than under it. A top flap would be grasped from below: that is not
offered (``from_above_only``: on campaign seed 8 it lost 4 top flaps that open with the straight grasp).

The turn is about the handle's axis that the hinge runs along:

* **the bar** (x; a horizontal bar on a flap). The pads, turned against the face, come nearer to it:
  :func:`pad_reach_m` is how far the pads' and housing's corners reach past the bar's centre towards
  the face. The gripper then opens only so wide that they stay ``face_margin_m`` in front of the face
  (:func:`open_width_for_tilt`), and a tilt that leaves less than ``bar_clearance_m`` on either side of
  the bar is not offered.
* **the closing axis** (y; a vertical bar on a flap). The pads stay parallel to the bar, but the bar
  crosses the fingers diagonally, and nearer the housing the more they turn: the tilt is capped where
  the bar passes ``housing_clearance_m`` beside the housing's corner (:func:`max_tilt_across_rad`:
  21 deg for a 2 cm bar; it touches at 28 deg). The gripper opens fully. Such a bar is also offered
  turned about itself by ``across_yaw_deg`` either way (a yaw for a vertical bar): the approach then runs
  partly along the hinge, the part's turn is partly the wrist's roll, and the wrist drops less.

The bar's width and its depth in front of the face come from the view
(:class:`~screwgraph.perception.handle_grasp.HandleGrasp`). Whether a tilt is used is decided by the base
placement (:func:`~screwgraph.control.base_placement.choose_base_pose`), which checks the grasps along the
predicted paths and takes the most tilted one unless a less tilted or the straight one keeps more of them
inside (a low handle may leave no room for the pre-grasp above it at the full tilt). Doors, whose hinge is
vertical, keep the straight grasp (see ``max_hinge_elevation_deg``); so do a grasp from a site (no bar
seen) and a fixed base.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np

from screwgraph.errors import InputError
from screwgraph.robots.iiwa14 import GRIPPER_STROKE_M, HOUSING_HALF_SIZE_M, PAD_HALF_SIZE_M
from screwgraph.screw import JointType


@dataclass(frozen=True)
class GraspTiltConfig:
    """When the grasp is tilted, and by how much. Angles in degrees, lengths in metres."""

    #: The tilts offered, as fractions of the target opening, largest first. Measured (docs/campaign.md,
    #: fourth round): 40 deg on a 60 deg target opened seed 7's four low horizontal-bar bottom flaps
    #: (63-68 deg); 65 deg left no grasp reachable. The pads drag the grasp along by about 2/3. With the
    #: joint measured (a second stance, trials/restand_step.py), 60 deg opened 4 of the 6 low
    #: horizontal-bar bottom flaps of campaign seed 9 that 40 deg left out of reach (the wrist under the
    #: handle at the floor): so the full target is offered first, up to ``max_tilt_deg``.
    fractions: tuple[float, ...] = (1.0, 2.0 / 3.0, 1.0 / 3.0)
    max_tilt_deg: float = 60.0
    #: The prior's hinge must be within this angle of the bar or of the closing axis (the network's axis
    #: is off by up to 20-25 deg on campaign flaps: seed 7, #92, 23 deg) ...
    max_axis_angle_deg: float = 35.0
    #: ... and within this angle of the horizontal: a flap's, not a door's. Doors opened 70 of 70 on
    #: seed 7 with the straight grasp, and the tilt was not measured on them.
    max_hinge_elevation_deg: float = 45.0
    #: Only tilts that bring the gripper from above (a bottom flap's). Measured on campaign seed 8: of the
    #: 8 top flaps whose grasp was tilted from below, 4 opened; 6 of them, the 4 failures among them,
    #: replayed with the straight grasp: all 6 opened.
    from_above_only: bool = True
    #: The pads' and housing's corners stay this far in front of the face at the grasp (the replays of the
    #: fourth round opened the gripper 4.5 cm at 40 deg: 3 mm from the face).
    face_margin_m: float = 0.003
    #: The open fingers leave at least this much room on either side of the bar: the arm tracks its set
    #: point to about 1 cm.
    bar_clearance_m: float = 0.01
    #: A bar crossing the fingers (a tilt about the closing axis) passes this far beside the housing. The
    #: bar cannot be off along itself, only across the fingers, where the pads centre it as they close.
    housing_clearance_m: float = 0.005
    #: A bar across the hinge (a vertical bar on a flap) is also grasped turned *about the bar* by these
    #: angles, either way (:attr:`GraspTilt.yaw`), so that the approach runs partly along the hinge: the part's turn
    #: about the approach axis is the wrist's roll, and only ``cos(yaw)`` of the drop (or rise) of the wrist
    #: under (over) the handle is left. The tilt about the closing axis is capped at 21 deg by the housing;
    #: at 60 deg about the bar the housing's corner stays 2.1 cm in front of a face 5.5 cm behind the bar.
    across_yaw_deg: tuple[float, ...] = (60.0,)

    def __post_init__(self):
        fractions = self.fractions if isinstance(self.fractions, (tuple, list)) else ()
        if not fractions or not all(_is_number(f) and math.isfinite(f) and f > 0.0 for f in fractions):
            raise InputError(f"GraspTiltConfig.fractions must be numbers > 0, got {self.fractions!r}")
        for name in ("max_tilt_deg", "max_axis_angle_deg", "max_hinge_elevation_deg",
                     "face_margin_m", "bar_clearance_m", "housing_clearance_m"):
            value = getattr(self, name)
            if not _is_number(value) or not math.isfinite(value) or value < 0.0:
                raise InputError(f"GraspTiltConfig.{name} must be a finite number >= 0, got {value!r}")
        if self.max_tilt_deg >= 90.0:
            raise InputError(f"GraspTiltConfig.max_tilt_deg must be below 90, got {self.max_tilt_deg!r}")
        yaws = self.across_yaw_deg if isinstance(self.across_yaw_deg, (tuple, list)) else None
        if yaws is None or not all(_is_number(y) and math.isfinite(y) and 0.0 < y < 90.0 for y in yaws):
            raise InputError("GraspTiltConfig.across_yaw_deg must be a tuple of angles in (0, 90) deg, "
                             f"got {self.across_yaw_deg!r}")


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


#: The handle's axes a grasp may be turned about: its x (along the bar) and its y (across it, in the face).
BAR, ACROSS = 0, 1


@dataclass(frozen=True)
class GraspTilt:
    """A grasp turned by ``angle_rad`` about the handle's axis ``axis`` (:data:`BAR` or :data:`ACROSS`,
    right-handed), with the gripper opened ``open_width_m``."""

    angle_rad: float
    open_width_m: float
    axis: int = BAR

    def rotation_world(self, T_world_handle: np.ndarray) -> np.ndarray:
        """The world rotation that turns the straight grasp into this one (about the handle's centre)."""
        u = np.asarray(T_world_handle, dtype=float)[:3, self.axis]
        return gtsam.Rot3.AxisAngle(gtsam.Point3(*u), float(self.angle_rad)).matrix()

    #: Turned about the bar to bring the approach along a hinge that runs across the bar (``across_yaw_deg``),
    #: rather than against the opening.
    yaw: bool = False

    @property
    def about(self) -> str:
        """What the grasp is turned about, as the trial's record names it: ``bar``, ``closing_axis`` or
        ``bar_towards_hinge`` (:attr:`yaw`)."""
        return "bar_towards_hinge" if self.yaw else ("bar" if self.axis == BAR else "closing_axis")

    def summary(self) -> str:
        about = "the bar" if self.axis == BAR else "the closing axis"
        why = " (the approach along the hinge)" if self.yaw else ""
        return (f"grasp tilted {math.degrees(self.angle_rad):+.0f} deg about {about}{why}, gripper opened "
                f"{100 * self.open_width_m:.1f} cm")


def pad_reach_m(tilt_rad: float, open_width_m: float, axis: int = BAR) -> float:
    """How far the pads' and the housing's corners reach past the TCP towards the face, with the approach
    turned ``tilt_rad`` from the face's normal about the handle's ``axis`` and the fingers ``open_width_m`` apart."""
    c, s = math.cos(abs(tilt_rad)), math.sin(abs(tilt_rad))
    pad_length, pad_thickness = PAD_HALF_SIZE_M[2], 2.0 * PAD_HALF_SIZE_M[1]
    if axis == ACROSS:  # the corners' offsets along the bar (x) turn towards the face
        return max(pad_length * c + PAD_HALF_SIZE_M[0] * s, -pad_length * c + HOUSING_HALF_SIZE_M[0] * s)
    pads = pad_length * c + (open_width_m / 2.0 + pad_thickness) * s  # the outer tip on the side turned in
    housing = -pad_length * c + HOUSING_HALF_SIZE_M[1] * s  # its corner at the pads' root
    return max(pads, housing)


def max_tilt_across_rad(bar_width_m: float, clearance_m: float) -> float:
    """The largest turn about the closing axis at which a bar through the TCP passes ``clearance_m`` beside
    the housing's corner (negative: not even straight). In the plane of the bar and the approach, the
    corner lies ``L = PAD_HALF_SIZE_M[2]`` behind the TCP and ``h = HOUSING_HALF_SIZE_M[0]`` along the
    bar; turned by ``a``, the bar passes it at ``L cos a - h sin a``."""
    L, h = PAD_HALF_SIZE_M[2], HOUSING_HALF_SIZE_M[0]
    need = bar_width_m / 2.0 + clearance_m
    if need >= L:
        return -1.0
    return math.acos(need / math.hypot(L, h)) - math.atan2(h, L)


def open_width_for_tilt(tilt_rad: float, bar_depth_m: float, face_margin_m: float = 0.003) -> float:
    """The widest opening (at most the stroke) whose pads stay ``face_margin_m`` in front of a face
    ``bar_depth_m`` behind the bar's centre at the tilt; negative when none does."""
    room = bar_depth_m - face_margin_m
    c, s = math.cos(abs(tilt_rad)), math.sin(abs(tilt_rad))
    if s < 1e-9:
        return GRIPPER_STROKE_M if PAD_HALF_SIZE_M[2] <= room else -1.0
    width = 2.0 * ((room - PAD_HALF_SIZE_M[2] * c) / s - 2.0 * PAD_HALF_SIZE_M[1])
    if pad_reach_m(tilt_rad, 0.0) > room:  # the housing's corner alone is too near
        return -1.0
    return min(width, GRIPPER_STROKE_M)


def grasp_tilts(T_world_handle: np.ndarray, twist_world, joint_type: JointType | None, target_rad: float,
                bar_width_m: float | None, bar_depth_m: float | None,
                config: GraspTiltConfig = GraspTiltConfig()) -> tuple[GraspTilt, ...]:
    """The grasps turned against the opening of a revolute guess ``twist_world`` (normalised, signed so that
    it opens) whose hinge lies near the horizontal and runs along the bar or across it, one per
    ``config.fractions``, the largest first; none for another joint, no bar geometry, a hinge along
    neither axis, or where the fingers have no room beside the bar at that tilt."""
    if joint_type is not JointType.REVOLUTE or twist_world is None or bar_width_m is None or bar_depth_m is None:
        return ()
    if not (math.isfinite(bar_width_m) and math.isfinite(bar_depth_m) and bar_width_m > 0 and bar_depth_m > 0):
        return ()
    T = np.asarray(T_world_handle, dtype=float)
    w = np.asarray(twist_world, dtype=float)[:3]
    norm = float(np.linalg.norm(w))
    if norm < 1e-9:
        return ()
    w = w / norm
    if abs(w[2]) > math.sin(math.radians(config.max_hinge_elevation_deg)):
        return ()
    near = math.cos(math.radians(config.max_axis_angle_deg))
    along, across = float(w @ T[:3, 0]), float(w @ T[:3, 1])
    if abs(along) >= near:
        axis, sense = BAR, along
    elif abs(across) >= near:
        axis, sense = ACROSS, across
    else:
        return ()
    cap = math.radians(config.max_tilt_deg)
    if axis == ACROSS:
        cap = min(cap, max_tilt_across_rad(bar_width_m, config.housing_clearance_m))
    def width_beside_bar(angle: float) -> float | None:
        """The open width at a turn about the bar, or None where it leaves the fingers no room beside it."""
        width = open_width_for_tilt(angle, bar_depth_m, config.face_margin_m)
        return width if width >= bar_width_m + 2.0 * config.bar_clearance_m else None

    tilts = []
    for angle in sorted({min(f * abs(float(target_rad)), cap) for f in config.fractions}, reverse=True):
        if angle < math.radians(1.0) or any(abs(abs(t.angle_rad) - angle) < math.radians(2.0) for t in tilts):
            continue  # too small to matter, or within 2 deg of one offered already
        if axis == BAR:
            width = width_beside_bar(angle)
            if width is None:
                continue
        else:
            if pad_reach_m(angle, GRIPPER_STROKE_M, ACROSS) > bar_depth_m - config.face_margin_m:
                continue
            width = GRIPPER_STROKE_M
        # Against the opening: the opening turns the grasp by +angle about the hinge, i.e. by sign(sense)
        # times it about the handle's axis.
        tilt = GraspTilt(angle_rad=-math.copysign(angle, sense), open_width_m=float(width), axis=axis)
        if config.from_above_only and (tilt.rotation_world(T) @ -T[:3, 2])[2] >= -T[2, 2] - 1e-9:
            continue  # it would come from below (a top flap's)
        tilts.append(tilt)
    if axis == ACROSS:
        # Turned about the bar, towards the hinge either way: level, so never from below.
        for yaw in sorted({math.radians(float(y)) for y in config.across_yaw_deg}, reverse=True):
            width = width_beside_bar(yaw)
            if width is None:
                continue
            tilts.extend(GraspTilt(angle_rad=sign * yaw, open_width_m=float(width), axis=BAR, yaw=True)
                         for sign in (1.0, -1.0))
    return tuple(sorted(tilts, key=lambda t: abs(t.angle_rad), reverse=True))
