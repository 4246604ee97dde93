"""MuJoCo geometry of a :class:`~screwgraph.world.cabinet.CabinetSpec`, added to an ``mujoco.MjSpec``.

Names in the model: the cabinet is a static body ``<cabinet.name>`` (carcass geoms ``<cabinet>_carcass_*``);
each front is a body ``<front.name>`` with joint ``<front>_joint``, geoms ``<front>_panel``,
``<front>_handle_bar`` and ``<front>_handle_post_{a,b}`` (a drawer also has ``<front>_box_*``), and the
site ``<front>_handle`` at the centre of the bar. That site's frame has z out of the panel (towards the
viewer) and x along the bar, so a gripper whose fingers close along the site's y axis grasps the bar.

Collisions: cabinet geoms use ``contype=1, conaffinity=2``, so fronts touch neither the carcass nor each
other (their joint limits keep them in place) but do touch anything with the default ``conaffinity=1``,
such as the robot and its gripper.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from screwgraph.world.cabinet import GAP_M, CabinetSpec, FrontSpec

HANDLE_LENGTH_M = 0.16
HANDLE_RADIUS_M = 0.01  # a 2 cm thick bar
HANDLE_STANDOFF_M = 0.045  # panel face to bar axis: 3.5 cm of room behind the bar for the fingers
HANDLE_POST_RADIUS_M = 0.006
HANDLE_EDGE_MARGIN_M = 0.06  # panel edge to bar axis, for handles near an edge
HANDLE_MASS_KG = 0.15
FRONT_AIR_GAP_M = 0.002  # between the carcass front edge and the back of a closed panel
JOINT_ARMATURE = 0.01
CABINET_CONTYPE, CABINET_CONAFFINITY = 1, 2

_Q_Z_TO_Y = (math.cos(-math.pi / 4), math.sin(-math.pi / 4), 0.0, 0.0)  # rotates a geom's z onto +y
_Q_Z_TO_X = (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)  # rotates a geom's z onto +x


def add_cabinet(spec: mujoco.MjSpec, cabinet: CabinetSpec) -> mujoco.MjsBody:
    """Add ``cabinet`` to ``spec``'s worldbody as a static body with one jointed child body per front."""
    yaw = math.radians(cabinet.yaw_deg)
    body = spec.worldbody.add_body(name=cabinet.name, pos=list(cabinet.position_world_m),
                                   quat=[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    _add_carcass(body, cabinet)
    centres = cabinet.front_centres_cab()
    # A spec's joint ranges are in its compiler's angle unit (MjSpec() defaults to degrees).
    angle_scale = math.degrees(1.0) if spec.compiler.degree else 1.0
    for front in cabinet.fronts:
        _add_front(body, cabinet, front, centres[front.name], angle_scale)
    return body


def _box(body, name, centre, half_sizes, rgba, mass=None, quat=None, kind=mujoco.mjtGeom.mjGEOM_BOX):
    size = [float(v) for v in half_sizes] + [0.0] * (3 - len(half_sizes))
    geom = body.add_geom(name=name, type=kind, pos=[float(v) for v in centre], size=size, rgba=list(rgba),
                         contype=CABINET_CONTYPE, conaffinity=CABINET_CONAFFINITY)
    if mass is not None:
        geom.mass = float(mass)
    if quat is not None:
        geom.quat = list(quat)
    return geom


def _add_carcass(body, cab: CabinetSpec) -> None:
    """Side, top, bottom and back walls (open front), a recessed plinth and a shelf/divider per gap."""
    w, h, d, t, p = cab.width_m(), cab.height_m(), cab.depth_m, cab.wall_thickness_m, cab.plinth_height_m
    rgba, n = cab.carcass_rgba, cab.name
    z_mid, half_z = (p + h) / 2, (h - p) / 2
    for side, y in (("left", -(w - t) / 2), ("right", (w - t) / 2)):
        _box(body, f"{n}_carcass_{side}", (-d / 2, y, z_mid), (d / 2, t / 2, half_z), rgba)
    _box(body, f"{n}_carcass_bottom", (-d / 2, 0, p + t / 2), (d / 2, w / 2 - t, t / 2), rgba)
    _box(body, f"{n}_carcass_top", (-d / 2, 0, h - t / 2), (d / 2, w / 2 - t, t / 2), rgba)
    _box(body, f"{n}_carcass_back", (-d + t / 2, 0, z_mid), (t / 2, w / 2 - t, half_z - t), rgba)
    if p > 0.02:
        _box(body, f"{n}_carcass_plinth", ((-d - 0.04) / 2, 0, p / 2), ((d - 0.08) / 2, w / 2 - 0.02, p / 2), rgba)
    x_in, half_x_in = -(d - t) / 2, (d - t) / 2
    z0 = p
    for i, (row, h_row) in enumerate(zip(cab.rows, cab.row_heights_m())):
        if i > 0:
            _box(body, f"{n}_carcass_shelf{i}", (x_in, 0, z0 - GAP_M / 2), (half_x_in, w / 2 - t, t / 2), rgba)
        y = -(sum(f.width_m for f in row) + GAP_M * (len(row) - 1)) / 2
        for j, front in enumerate(row[:-1]):
            y += front.width_m + GAP_M
            # Between the shelves (or bottom/top walls) above and below, so that no faces coincide.
            _box(body, f"{n}_carcass_divider{i}_{j}", (x_in, y - GAP_M / 2, z0 + h_row / 2),
                 (half_x_in, t / 2, h_row / 2 - t), rgba)
        z0 += h_row + GAP_M


def joint_anchor_cab(front: FrontSpec, centre_cab: np.ndarray) -> np.ndarray:
    """The front body's origin in the cabinet frame: a point on the hinge line, or the panel's back centre."""
    offsets = {"left": (0, -front.width_m / 2, 0), "right": (0, front.width_m / 2, 0),
               "top": (0, 0, front.height_m / 2), "bottom": (0, 0, -front.height_m / 2)}
    return centre_cab + np.array([FRONT_AIR_GAP_M, 0, 0]) + np.array(offsets.get(front.kind, (0, 0, 0)))


def handle_layout(front: FrontSpec) -> tuple[np.ndarray, bool]:
    """Handle centre offset (right, up) from the panel centre, and whether the bar is vertical."""
    half_w, half_h = front.width_m / 2 - HANDLE_EDGE_MARGIN_M, front.height_m / 2 - HANDLE_EDGE_MARGIN_M
    trailing = -half_w if front.slide_to == "right" else half_w
    defaults = {"left": ((half_w, 0), True), "right": ((-half_w, 0), True), "top": ((0, -half_h), False),
                "bottom": ((0, half_h), False), "drawer": ((0, 0), False), "slider": ((trailing, 0), True)}
    offset, vertical = defaults[front.kind]
    if front.handle_offset_m is not None:
        offset = front.handle_offset_m
    if front.handle_vertical is not None:
        vertical = front.handle_vertical
    return np.array(offset, dtype=float), vertical


def _add_front(cab_body, cab: CabinetSpec, front: FrontSpec, centre_cab: np.ndarray, angle_scale: float):
    anchor = joint_anchor_cab(front, centre_cab)
    body = cab_body.add_body(name=front.name, pos=anchor.tolist())
    if front.kind == "bottom":
        # Spring-balanced like a dishwasher door: without it gravity would slowly pull the door open
        # through MuJoCo's soft (creeping) joint friction.
        body.gravcomp = 1.0
    damping, frictionloss = front.joint_defaults()
    limit = front.resolved_open_limit(cab.depth_m) * (angle_scale if front.hinged else 1.0)
    body.add_joint(name=f"{front.name}_joint",
                   type=mujoco.mjtJoint.mjJNT_HINGE if front.hinged else mujoco.mjtJoint.mjJNT_SLIDE,
                   axis=front.axis_cab().tolist(), range=[0.0, limit],
                   limited=mujoco.mjtLimited.mjLIMITED_TRUE, damping=damping, frictionloss=frictionloss,
                   armature=JOINT_ARMATURE)
    # Geometry is placed relative to the closed panel's back-face centre, expressed in the body frame.
    back = centre_cab + np.array([FRONT_AIR_GAP_M, 0, 0]) - anchor
    th = front.thickness_m
    _box(body, f"{front.name}_panel", back + (th / 2, 0, 0), (th / 2, front.width_m / 2, front.height_m / 2),
         cab.front_rgba, mass=front.mass_kg)
    _add_handle(body, cab, front, back + (th, 0, 0))
    if front.kind == "drawer":
        _add_drawer_box(body, cab, front, back)


def _add_handle(body, cab: CabinetSpec, front: FrontSpec, face_centre: np.ndarray) -> None:
    """A bar standing off the panel face on two posts, and the ``<front>_handle`` site at its centre."""
    (right, up), vertical = handle_layout(front)
    bar_dir = np.array([0.0, 0.0, 1.0]) if vertical else np.array([0.0, 1.0, 0.0])
    bar_centre = face_centre + np.array([HANDLE_STANDOFF_M, right, up])
    _box(body, f"{front.name}_handle_bar", bar_centre, (HANDLE_RADIUS_M, HANDLE_LENGTH_M / 2), cab.handle_rgba,
         mass=HANDLE_MASS_KG * 0.7, quat=None if vertical else _Q_Z_TO_Y, kind=mujoco.mjtGeom.mjGEOM_CAPSULE)
    for tag, sign in (("a", -1.0), ("b", 1.0)):
        post = bar_centre + sign * (HANDLE_LENGTH_M / 2 - 0.015) * bar_dir - (HANDLE_STANDOFF_M / 2, 0, 0)
        _box(body, f"{front.name}_handle_post_{tag}", post, (HANDLE_POST_RADIUS_M, HANDLE_STANDOFF_M / 2),
             cab.handle_rgba, mass=HANDLE_MASS_KG * 0.15, quat=_Q_Z_TO_X, kind=mujoco.mjtGeom.mjGEOM_CYLINDER)
    z_site = np.array([1.0, 0.0, 0.0])
    R_body_site = np.column_stack([bar_dir, np.cross(z_site, bar_dir), z_site])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, R_body_site.flatten())
    body.add_site(name=f"{front.name}_handle", pos=bar_centre.tolist(), quat=quat.tolist(),
                  size=[0.008, 0.0, 0.0], rgba=[1.0, 0.2, 0.2, 0.0])


def _add_drawer_box(body, cab: CabinetSpec, front: FrontSpec, back: np.ndarray) -> None:
    """The drawer's sides, bottom and back behind the panel, inside the carcass when closed."""
    depth = 0.9 * (cab.depth_m - cab.wall_thickness_m)
    wi, hi, t = front.width_m - 0.05, front.height_m - 0.06, 0.006
    c = back + (-depth / 2 - FRONT_AIR_GAP_M, 0, 0)
    parts = {"bottom": ((0, 0, -hi / 2), (depth / 2, wi / 2, t)),
             "left": ((0, -wi / 2, 0), (depth / 2, t, hi / 2)),
             "right": ((0, wi / 2, 0), (depth / 2, t, hi / 2)),
             "back": ((-depth / 2 + t, 0, 0), (t, wi / 2, hi / 2))}
    for tag, (offset, half) in parts.items():
        _box(body, f"{front.name}_box_{tag}", c + offset, half, cab.carcass_rgba, mass=0.1)
