"""The grasp turned against a flap's opening: its geometry against the gripper's model, when it applies,
the gripper's open width, and a low bottom flap opened with it."""

from __future__ import annotations

import math

import gtsam
import mujoco
import numpy as np
import pytest

from screwgraph.control.grasp_motions import grasp_candidates
from screwgraph.control.grasp_tilt import (
    ACROSS,
    BAR,
    GraspTilt,
    GraspTiltConfig,
    grasp_tilts,
    max_tilt_across_rad,
    open_width_for_tilt,
    pad_reach_m,
)
from screwgraph.errors import InputError
from screwgraph.robots.iiwa14 import FINGER_JOINT_NAMES, GRASP_SITE, GRIPPER_STROKE_M, iiwa_xml
from screwgraph.screw import JointType, point_velocity, twist_from_joint


def _horizontal_bar(position, facing=(-1.0, 0.0, 0.0)) -> np.ndarray:
    """A horizontal bar (x along the face, level) at ``position`` on a part facing ``facing`` (z)."""
    z = np.asarray(facing, dtype=float) / np.linalg.norm(facing)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = position
    return T


def _opening(xi: np.ndarray, T: np.ndarray) -> np.ndarray:
    """``xi`` signed so that it moves the handle out of the part."""
    return xi if point_velocity(xi, T[:3, 3]) @ T[:3, 2] >= 0 else -xi


def _bottom_flap(T: np.ndarray, hinge_below_m: float = 0.3) -> np.ndarray:
    hinge = T[:3, 3] - 0.05 * T[:3, 2] - np.array([0.0, 0.0, hinge_below_m])
    return _opening(twist_from_joint(JointType.REVOLUTE, T[:3, 0], hinge), T)


def _gripper_corners_in_tcp(open_width_m: float) -> np.ndarray:
    """The corners of the gripper's housing and pads (the MJCF's own boxes) in the TCP frame, fingers open."""
    model = mujoco.MjModel.from_xml_string(iiwa_xml())
    data = mujoco.MjData(model)
    for name in FINGER_JOINT_NAMES:
        data.qpos[model.jnt_qposadr[model.joint(name).id]] = open_width_m / 2
    mujoco.mj_kinematics(model, data)
    site = model.site(GRASP_SITE).id
    R_site, p_site = data.site_xmat[site].reshape(3, 3), data.site_xpos[site]
    corners = []
    for name in ("gripper_housing", "pad_left", "pad_right"):
        g = model.geom(name).id
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
        local = signs * model.geom_size[g]
        world = data.geom_xpos[g] + local @ data.geom_xmat[g].reshape(3, 3).T
        corners.append((world - p_site) @ R_site)
    return np.vstack(corners)


@pytest.mark.parametrize("axis", [BAR, ACROSS])
@pytest.mark.parametrize("tilt_deg", [0.0, 20.0, 40.0, -45.0])
def test_the_pad_reach_is_the_gripper_models_nearest_corner_to_the_face(tilt_deg, axis):
    T = _horizontal_bar((2.0, 0.0, 0.4))
    for width in (0.02, 0.045, GRIPPER_STROKE_M):
        corners = _gripper_corners_in_tcp(width)
        for T_grasp in grasp_candidates(T, GraspTilt(math.radians(tilt_deg), width, axis)):
            # How far each corner lies past the bar's centre towards the face (along -z of the handle).
            advance = (corners @ T_grasp[:3, :3].T) @ -T[:3, 2]
            assert pad_reach_m(math.radians(tilt_deg), width, axis) == pytest.approx(advance.max(), abs=1e-9)


def test_a_bar_across_the_tilted_fingers_passes_the_clearance_beside_the_housing():
    tilt = max_tilt_across_rad(0.02, 0.005)
    assert math.degrees(tilt) == pytest.approx(20.9, abs=0.1)
    assert max_tilt_across_rad(0.05, 0.005) < 0  # a bar too thick to pass at all
    corners = _gripper_corners_in_tcp(GRIPPER_STROKE_M)
    housing = corners[:8]  # the housing's box comes first
    T = _horizontal_bar((0.0, 0.0, 0.0))
    T_grasp = grasp_candidates(T, GraspTilt(tilt, GRIPPER_STROKE_M, ACROSS))[0]
    # The bar (the handle's x through the TCP) in the TCP frame; its distance from the housing's box.
    bar = T_grasp[:3, :3].T @ T[:3, 0]
    points = np.linspace(-0.1, 0.1, 2001)[:, None] * bar
    low, high = housing.min(axis=0), housing.max(axis=0)
    gap = np.linalg.norm(np.maximum(np.maximum(low - points, points - high), 0.0), axis=1).min()
    assert gap == pytest.approx(0.01 + 0.005, abs=1e-4)  # the bar's radius plus the clearance, at the corner


def test_the_open_width_for_a_tilt_puts_the_pads_the_margin_in_front_of_the_face():
    for tilt_deg in (10.0, 30.0, 40.0, 45.0, 60.0):
        tilt = math.radians(tilt_deg)
        width = open_width_for_tilt(tilt, bar_depth_m=0.045, face_margin_m=0.003)
        if width < GRIPPER_STROKE_M:
            assert pad_reach_m(tilt, width) == pytest.approx(0.042)  # exactly the margin ...
        assert pad_reach_m(tilt, width) <= 0.042 + 1e-12  # ... never nearer
    # Straight, the fingers open fully; a face nearer than the pads' half length leaves no room at all.
    assert open_width_for_tilt(0.0, 0.045) == GRIPPER_STROKE_M
    assert open_width_for_tilt(0.0, 0.02) < 0 and open_width_for_tilt(math.radians(40), 0.015) < 0


def test_a_bottom_flap_gets_its_grasp_turned_down_from_above_and_a_top_flap_none_from_below():
    T = _horizontal_bar((2.0, 0.0, 0.4))
    tilts = grasp_tilts(T, _bottom_flap(T), JointType.REVOLUTE, math.radians(60.0), 0.018, 0.046)
    assert [abs(t.angle_rad) for t in tilts] == pytest.approx([math.radians(60.0), math.radians(40.0),
                                                               math.radians(20.0)])
    tilt = tilts[0]
    assert tilt.axis == BAR and tilt.about == "bar"
    approach = grasp_candidates(T, tilt)[0][:3, 2]
    assert approach[2] == pytest.approx(-math.sin(math.radians(60.0)))  # pointing down: from above
    assert approach[0] == pytest.approx(math.cos(math.radians(60.0)))  # ... and into the part (+x)
    assert tilt.open_width_m == pytest.approx(open_width_for_tilt(math.radians(60.0), 0.046))
    assert 0.018 + 2 * 0.01 <= tilt.open_width_m < GRIPPER_STROKE_M
    # Against the opening, which turns a bottom flap's face to the floor and the dragged grasp up at the handle.
    R_open = gtsam.Rot3.Expmap(_bottom_flap(T)[:3] * math.radians(30.0)).matrix()
    assert (R_open @ grasp_candidates(T)[0][:3, :3])[2, 2] > 0.4  # the straight grasp, turned with it: up
    hinge_top = T[:3, 3] - 0.05 * T[:3, 2] + np.array([0.0, 0.0, 0.3])
    top_flap = _opening(twist_from_joint(JointType.REVOLUTE, T[:3, 0], hinge_top), T)
    assert grasp_tilts(T, top_flap, JointType.REVOLUTE, math.radians(60.0), 0.018, 0.046) == ()  # not from below
    top = grasp_tilts(T, top_flap, JointType.REVOLUTE, math.radians(60.0), 0.018, 0.046,
                      GraspTiltConfig(from_above_only=False))[0]
    assert grasp_candidates(T, top)[0][2, 2] == pytest.approx(math.sin(math.radians(60)))
    # A small target turns it by all, two thirds and one third of the target; a large one by 60 deg at most.
    small = grasp_tilts(T, _bottom_flap(T), JointType.REVOLUTE, math.radians(30.0), 0.018, 0.046)
    assert [abs(t.angle_rad) for t in small] == pytest.approx([math.radians(30.0), math.radians(20.0),
                                                              math.radians(10.0)])
    large = grasp_tilts(T, _bottom_flap(T), JointType.REVOLUTE, math.radians(180.0), 0.018, 0.046)
    assert [abs(t.angle_rad) for t in large] == pytest.approx([math.radians(60.0)])  # 180, 120, 60 deg: capped


def _vertical_bar(T: np.ndarray) -> np.ndarray:
    vertical_bar = T.copy()
    vertical_bar[:3, :2] = np.column_stack([T[:3, 1], -T[:3, 0]])  # the same face, the bar upright
    return vertical_bar


def test_a_vertical_bar_on_a_bottom_flap_is_turned_about_the_closing_axis_by_at_most_21_deg():
    T = _horizontal_bar((2.0, 0.0, 0.4))
    vertical_bar = _vertical_bar(T)
    tilts = grasp_tilts(vertical_bar, _bottom_flap(T), JointType.REVOLUTE, math.radians(60.0), 0.02, 0.046)
    # 60 and 40 deg are capped at 20.9 deg; a third of 60 (20 deg) is within 2 deg of it and not offered.
    across = [t for t in tilts if not t.yaw]
    assert [t.axis for t in across] == [ACROSS]
    assert [abs(t.angle_rad) for t in across] == pytest.approx([max_tilt_across_rad(0.02, 0.005)])
    assert all(t.open_width_m == GRIPPER_STROKE_M for t in across)
    approach = grasp_candidates(vertical_bar, across[0])[0][:3, 2]
    assert approach[2] < -0.3  # from above, as for a horizontal bar


def test_a_vertical_bar_on_a_flap_is_also_grasped_turned_about_the_bar_towards_the_hinge_both_ways():
    T = _horizontal_bar((2.0, 0.0, 0.4))
    vertical_bar = _vertical_bar(T)
    flap = _bottom_flap(T)
    tilts = grasp_tilts(vertical_bar, flap, JointType.REVOLUTE, math.radians(60.0), 0.02, 0.055)
    yaws = [t for t in tilts if t.yaw]
    assert tilts[:2] == tuple(yaws)  # the most turned first
    assert sorted(t.angle_rad for t in yaws) == pytest.approx([-math.radians(60.0), math.radians(60.0)])
    assert all(t.axis == BAR for t in yaws)
    assert {t.about for t in tilts} == {"bar_towards_hinge", "closing_axis"}  # as the base record names them
    hinge = flap[:3] / np.linalg.norm(flap[:3])
    for tilt in yaws:
        T_grasp = grasp_candidates(vertical_bar, tilt)[0]
        approach = T_grasp[:3, 2]
        assert approach[2] == pytest.approx(0.0, abs=1e-12)  # level: neither from above nor from below
        assert abs(approach @ hinge) == pytest.approx(math.sin(math.radians(60.0)))  # partly along the hinge
        # The part's turn, seen from the gripper, is sin(60 deg) about the approach axis (the wrist's roll):
        # turned 60 deg with the part, the wrist 0.2 m behind the TCP drops by cos(60 deg) of the straight's.
        R_open = gtsam.Rot3.Expmap(flap[:3] * math.radians(60.0)).matrix()
        drop = (R_open @ approach)[2] * 0.2
        straight_drop = (R_open @ grasp_candidates(vertical_bar)[0][:3, 2])[2] * 0.2
        assert drop == pytest.approx(0.5 * straight_drop)
        # The gripper's own boxes stay the face margin or more in front of the face (0.055 m behind the bar).
        corners = _gripper_corners_in_tcp(tilt.open_width_m) @ T_grasp[:3, :3].T
        in_front = corners @ vertical_bar[:3, 2] + 0.055
        assert in_front.min() >= 0.003 - 1e-9
    # A horizontal bar on a flap has its hinge along the bar: no such grasp.
    assert not any(t.yaw for t in grasp_tilts(T, flap, JointType.REVOLUTE, math.radians(60.0), 0.018, 0.046))
    # Off in the configuration, or no room for the fingers beside the bar on a shallow standoff: none.
    assert not any(t.yaw for t in grasp_tilts(vertical_bar, flap, JointType.REVOLUTE, math.radians(60.0), 0.02,
                                               0.055, GraspTiltConfig(across_yaw_deg=())))
    assert not any(t.yaw for t in grasp_tilts(vertical_bar, flap, JointType.REVOLUTE, math.radians(60.0), 0.02,
                                               0.04))


def test_no_tilt_for_doors_drawers_a_slanted_hinge_or_an_unseen_bar():
    T = _horizontal_bar((2.0, 0.0, 0.4))
    flap = _bottom_flap(T)
    target = math.radians(60.0)
    door = _opening(twist_from_joint(JointType.REVOLUTE, [0, 0, 1], T[:3, 3] + [0.05, 0.35, 0.0]), T)
    slanted = T.copy()  # the bar turned 45 deg in the face: the hinge is along neither axis
    c = math.sqrt(0.5)
    slanted[:3, :2] = np.column_stack([c * (T[:3, 0] + T[:3, 1]), c * (T[:3, 1] - T[:3, 0])])
    assert grasp_tilts(T, door, JointType.REVOLUTE, target, 0.018, 0.046) == ()  # a vertical hinge
    assert grasp_tilts(slanted, flap, JointType.REVOLUTE, target, 0.018, 0.046) == ()
    drawer = np.concatenate([np.zeros(3), T[:3, 2]])
    assert grasp_tilts(T, drawer, JointType.PRISMATIC, target, 0.018, 0.046) == ()
    assert grasp_tilts(T, flap, None, target, 0.018, 0.046) == ()
    assert grasp_tilts(T, flap, JointType.REVOLUTE, target, None, None) == ()  # no bar seen (a site's grasp)
    # A thick bar on a shallow standoff leaves no room for the fingers beside it at that tilt.
    assert grasp_tilts(T, flap, JointType.REVOLUTE, target, 0.04, 0.04) == ()


@pytest.mark.parametrize("field, value", [("fractions", (-0.1,)), ("fractions", ()), ("fractions", ("a",)),
                                          ("fractions", 0.5), ("max_tilt_deg", 90.0), ("max_tilt_deg", "45"),
                                          ("face_margin_m", float("nan")), ("bar_clearance_m", None),
                                          ("across_yaw_deg", (90.0,)), ("across_yaw_deg", 60.0),
                                          ("across_yaw_deg", (True,))])
def test_bad_tilt_settings_are_refused(field, value):
    with pytest.raises(InputError, match=f"GraspTiltConfig.{field} must be"):
        GraspTiltConfig(**{field: value})


def test_a_sim_robot_opens_its_gripper_to_the_width_asked_and_refuses_a_width_outside_its_stroke():
    from screwgraph.world.sim_world import SimWorld

    world = SimWorld()
    try:
        robot = world.robot
        robot.set_gripper(False, open_width_m=0.045)
        for _ in range(100):
            robot.step(0.01)
        assert robot.gripper_width_m() == pytest.approx(0.045, abs=1e-3)
        robot.set_gripper(False)
        for _ in range(100):
            robot.step(0.01)
        assert robot.gripper_width_m() == pytest.approx(GRIPPER_STROKE_M, abs=1e-3)
        for bad in (0.0, -0.01, 0.2, float("nan"), "wide"):
            with pytest.raises(InputError, match=r"open_width_m must be in \(0, 0.085\] m"):
                robot.set_gripper(False, open_width_m=bad)
    finally:
        world.close()


@pytest.mark.slow
def test_a_low_bottom_flap_opens_from_the_mobile_base_with_the_grasp_tilted():
    """Campaign seed 7, #201: a bottom flap's horizontal bar 0.41 m up. With the straight grasp the wrist
    followed the handle down to the floor and the trial ended `unreachable` at 59 of 60 deg; tilted against
    the opening (``tilt_flaps``; 40 deg opened it when that was the most offered, now 60), the gripper 4-5 cm
    open, it opens to the target."""
    from screwgraph.experiments.campaign_trials import campaign_trial, run_campaign_trial

    spec = campaign_trial(7, 201, tilt_flaps=True)
    assert spec["kind"] == "bottom" and not spec["handle_vertical"] and spec["tilt_flaps"]
    assert "tilt_flaps" not in campaign_trial(7, 201)  # the campaigns run before the flag keep their specs
    record = run_campaign_trial(spec)
    assert record["front_kind"] == "bottom" and record["handle_position_world_m"][2] < 0.45
    assert record["base"]["grasp_tilt_deg"] == pytest.approx(60.0, abs=0.5)
    assert 0.04 < record["base"]["open_width_m"] < GRIPPER_STROKE_M
    assert record["success"], record["failure"]
    assert record["limit_violations"] == 0 and record["velocity_violations"] == 0


def test_tilt_flaps_needs_the_mobile_base_and_is_a_bool(capsys):
    from screwgraph.cli import main
    from screwgraph.trials.trial_config import TrialConfig

    assert main(["open", "--tilt-flaps"]) == 2
    assert "--tilt-flaps needs --base mobile" in capsys.readouterr().err
    with pytest.raises(InputError, match="TrialConfig.tilt_flaps must be True or False"):
        TrialConfig(tilt_flaps="yes")
