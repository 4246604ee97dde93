"""The arm's clearance from what the camera saw: distances to the arm's geoms, the view's points, and the base
placement that keeps the arm clear of the scene and of the part as it opens."""

from __future__ import annotations

from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from screwgraph.control.base_placement import BasePlacementConfig, SceneClearance, choose_base_pose, opening_hypotheses
from screwgraph.control.robot_kinematics import (
    RobotKinematics,
    base_pose_world,
    distances_to_geoms,
    support_points_against,
)
from screwgraph.errors import InputError
from screwgraph.perception.seen_scene import seen_scene, voxel_points
from screwgraph.robot_interface import RGBDFrame
from screwgraph.robots.iiwa14 import HOME_Q_RAD
from screwgraph.robots.mobile_base import MOBILE_BASE
from screwgraph.trials.base_step import without_platform

_SHAPES = mujoco.MjModel.from_xml_string("""<mujoco><worldbody><body euler="20 35 50">
    <geom type="sphere" size="0.1"/><geom type="cylinder" size="0.1 0.2" pos="1 0 0"/>
    <geom type="capsule" size="0.05 0.3" pos="0 1 0"/><geom type="box" size="0.1 0.2 0.3" pos="1 1 0"/>
    <geom type="ellipsoid" size="0.1 0.2 0.3" pos="2 0 0"/></body></worldbody></mujoco>""")


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


@settings(max_examples=40, deadline=None)
@given(q=st.lists(st.floats(-2.0, 2.0), min_size=7, max_size=7),
       u=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1),
       t=st.floats(1e-3, 0.3))
def test_a_point_moved_off_a_geoms_support_point_is_that_far_from_it(q, u, t):
    """Convex shapes: the point farthest along u has u in its normal cone, so moving t along u is t away."""
    kinematics = RobotKinematics()
    kinematics.T_base_grasp(np.array(q))
    model, data, u = kinematics.model, kinematics._data, _unit(u)
    geoms = np.arange(1, model.ngeom)
    points = support_points_against(model, data, -u, geoms) + t * u
    np.testing.assert_allclose(np.diag(distances_to_geoms(model, data, geoms, points)), t, atol=1e-9)
    shapes = mujoco.MjData(_SHAPES)
    mujoco.mj_kinematics(_SHAPES, shapes)
    exact = np.arange(4)
    points = support_points_against(_SHAPES, shapes, -u, exact) + t * u
    np.testing.assert_allclose(np.diag(distances_to_geoms(_SHAPES, shapes, exact, points)), t, atol=1e-9)


def test_points_inside_a_geom_are_at_a_negative_distance_and_other_shapes_are_bounded_from_below():
    data = mujoco.MjData(_SHAPES)
    mujoco.mj_kinematics(_SHAPES, data)
    centres = data.geom_xpos[:4]
    inside = np.diag(distances_to_geoms(_SHAPES, data, np.arange(4), centres))
    # The centre of each shape: minus its smallest half extent (sphere 0.1, cylinder 0.1, capsule 0.05, box 0.1).
    np.testing.assert_allclose(inside, [-0.1, -0.1, -0.05, -0.1], atol=1e-12)
    # The ellipsoid is not modelled: its bounding sphere (radius 0.3) gives a distance never above the truth.
    R = data.geom_xmat[4].reshape(3, 3)
    on_x_axis = data.geom_xpos[4] + R[:, 0] * 0.5  # 0.4 m off its 0.1 m semi-axis
    assert distances_to_geoms(_SHAPES, data, np.array([4]), on_x_axis[None])[0, 0] == pytest.approx(0.2)


def test_the_gripper_can_be_left_out_of_the_clearance():
    kinematics = RobotKinematics()
    tcp = kinematics.T_world_grasp(HOME_Q_RAD)[:3, 3]
    assert kinematics.points_clearance_m(HOME_Q_RAD, tcp[None]) < 0.01  # at the pads
    assert kinematics.points_clearance_m(HOME_Q_RAD, tcp[None], gripper=False) > 0.05
    assert kinematics.points_clearance_m(HOME_Q_RAD, np.zeros((0, 3))) == np.inf


def _handle(position, facing=(-1.0, 0.0, 0.0)) -> np.ndarray:
    z = _unit(facing)
    x = np.array([0.0, 0.0, 1.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = position
    return T


def _arm_surface(kinematics: RobotKinematics, q: np.ndarray, n: int = 400, geoms=None) -> np.ndarray:
    """Points on the links' capsules (world frame; ``geoms``: those only) at ``q``."""
    rng = np.random.default_rng(0)
    kinematics.T_base_grasp(q)
    model, data = kinematics.model, kinematics._data
    out = []
    for g in kinematics._link_geoms if geoms is None else geoms:
        r, h = model.geom_size[g][:2]
        u = rng.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        local = np.column_stack([np.zeros((n, 2)), rng.uniform(-h, h, n)]) + r * u
        out.append(data.geom_xpos[g] + local @ data.geom_xmat[g].reshape(3, 3).T)
    base = np.vstack(out)
    return base @ kinematics.T_world_base[:3, :3].T + kinematics.T_world_base[:3, 3]


def test_the_base_placement_keeps_the_arm_it_arrives_with_out_of_what_the_camera_saw():
    """Meta-World's window (campaign seed 11, #47): a pose that puts the home posture into the table's wall is
    not chosen. Here the wall is the surface of the upper arm and elbow (links 3 and 4) in the home posture
    where the placement would stand without it."""
    T = _handle((2.0, 1.0, 0.9))
    hypotheses = opening_hypotheses(T)
    blind = choose_base_pose(T, hypotheses, MOBILE_BASE.height_m)
    wall = _arm_surface(RobotKinematics(blind.T_world_base), HOME_Q_RAD, geoms=[3, 4])
    seeing = choose_base_pose(T, hypotheses, MOBILE_BASE.height_m, obstacles_world=wall)
    assert not np.allclose(seeing.T_world_base, blind.T_world_base)
    clearance = RobotKinematics(seeing.T_world_base).points_clearance_m(HOME_Q_RAD, wall)
    assert clearance >= BasePlacementConfig().obstacle_clearance_m
    # The record says so: how many points, how many poses dropped on arrival (the blind pose among them).
    assert seeing.seen_points == len(wall) and seeing.dropped_by_view >= 1
    assert f"; clear of {len(wall)} points seen ({seeing.dropped_by_view} poses dropped on arrival)" in seeing.summary()
    assert blind.seen_points == 0 and "points seen" not in blind.summary()
    # Points the arm cannot reach change nothing.
    far = wall + np.array([0.0, 0.0, 5.0])
    assert np.allclose(choose_base_pose(T, hypotheses, MOBILE_BASE.height_m, obstacles_world=far).T_world_base,
                       blind.T_world_base)


def test_the_part_moved_along_a_path_onto_the_links_is_not_clear():
    """A flap whose handle is near its hinge swings its far edge onto the wrist (docs/campaign.md, seventh
    round): a part point that the path's motion carries onto a link fails the check; unmoved, it is clear."""
    kinematics = RobotKinematics(base_pose_world((0.0, 0.0, 0.3), 0.0))
    T_handle = _handle((0.9, 0.0, 0.9))
    on_link = _arm_surface(kinematics, HOME_Q_RAD, n=1)[3]  # a point on link 4's capsule
    motion = base_pose_world((0.0, 0.0, 0.0), 0.0)
    motion[:3, 3] = [0.0, 0.0, 0.5]  # the path lifts the part 0.5 m
    part_point = on_link - motion[:3, 3]  # ... and so brings this point of it onto the link
    clear = SceneClearance(kinematics, T_handle, None, part_point[None], BasePlacementConfig())
    assert clear.active and len(clear.part) == 1
    assert clear.links_clear(HOME_Q_RAD, T_handle)
    assert not clear.links_clear(HOME_Q_RAD, motion @ T_handle)
    # The part's points the gripper holds (within part_grasp_radius_m of the handle) are left to it.
    held = SceneClearance(kinematics, T_handle, None, T_handle[:3, 3][None] + 0.05, BasePlacementConfig())
    assert not held.active


def _wall_frame(mask_box=(200, 280, 280, 360)) -> tuple[RGBDFrame, np.ndarray]:
    """A camera 1 m up looking along the world's x at a wall 2 m away, and a part mask (rows, cols)."""
    h, w = 480, 640
    K = np.array([[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]])
    T_world_cam = np.eye(4)
    T_world_cam[:3, :3] = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # x right, y down
    T_world_cam[:3, 3] = [0.0, 0.0, 1.0]
    depth = np.full((h, w), 2.0, dtype=np.float32)
    depth[-120:] = 0.0  # no depth at the bottom (a dark floor)
    mask = np.zeros((h, w), dtype=bool)
    r0, r1, c0, c1 = mask_box
    mask[r0:r1, c0:c1] = True
    return RGBDFrame(rgb=np.zeros((h, w, 3), dtype=np.uint8), depth_m=depth, K=K, T_world_cam=T_world_cam), mask


def test_the_seen_scene_splits_the_view_into_the_part_and_obstacles_without_the_handle_or_the_floor():
    frame, mask = _wall_frame()
    T_handle = _handle((2.0, 0.5, 1.0))  # beside the part, on the wall
    scene = seen_scene(frame, mask, T_handle)
    assert len(scene.part_world) and len(scene.obstacles_world)
    np.testing.assert_allclose(scene.part_world[:, 0], 2.0, atol=1e-9)
    np.testing.assert_allclose(scene.obstacles_world[:, 0], 2.0, atol=1e-9)
    # The part: the mask's rows 200-280 (z 1.158..0.838 m) and columns 280-360 (y 0.158..-0.162 m).
    assert np.all(np.abs(scene.part_world[:, 1]) <= 0.162 + 1e-9)
    assert np.all((scene.part_world[:, 2] >= 0.838 - 1e-9) & (scene.part_world[:, 2] <= 1.158 + 1e-9))
    # No obstacle on the part (its mask grown by 3 px, 1.2 cm here) or near the handle.
    on_part = (np.abs(scene.obstacles_world[:, 1]) < 0.15) & (np.abs(scene.obstacles_world[:, 2] - 1.0) < 0.15)
    assert not on_part.any()
    assert np.min(np.linalg.norm(scene.obstacles_world - T_handle[:3, 3], axis=1)) >= 0.15
    # One point per 2 cm cube.
    cells = np.floor(scene.obstacles_world / 0.02).astype(int)
    assert len(np.unique(cells, axis=0)) == len(cells)
    # Below the floor band, points are dropped (here the depth reaches down to z = 1 - 2 * 120/500 = 0.52 m).
    low = seen_scene(frame, mask, T_handle, floor_band_m=0.8)
    assert low.obstacles_world[:, 2].min() >= 0.8 > scene.obstacles_world[:, 2].min()


def test_voxel_points_keep_one_point_per_cube():
    points = np.array([[0.001, 0.0, 0.0], [0.015, 0.01, 0.0], [0.025, 0.0, 0.0], [0.0, 0.0, -0.001]])
    np.testing.assert_allclose(voxel_points(points, 0.02), points[[0, 2, 3]])
    assert voxel_points(np.zeros((0, 3)), 0.02).shape == (0, 3)


@pytest.mark.parametrize("kwargs, message", [
    ({"stride_px": 0}, "seen_scene's stride_px must be a positive integer, got 0"),
    ({"part_dilation_px": -1}, "seen_scene's part_dilation_px must be a non-negative integer, got -1"),
    ({"voxel_m": -0.02}, "seen_scene's voxel_m must be a positive number of metres, got -0.02"),
    ({"handle_radius_m": float("nan")}, "seen_scene's handle_radius_m must be a positive number of metres, got nan"),
])
def test_bad_seen_scene_settings_are_refused(kwargs, message):
    frame, mask = _wall_frame()
    with pytest.raises(InputError, match=message.replace("(", r"\(")):
        seen_scene(frame, mask, _handle((2.0, 0.5, 1.0)), **kwargs)


def test_a_mask_of_another_size_is_refused():
    frame, mask = _wall_frame()
    with pytest.raises(InputError, match=r"the part mask must be \(480, 640\) like the frame's depth, got \(10, 10\)"):
        seen_scene(frame, mask[:10, :10], _handle((2.0, 0.5, 1.0)))


def test_the_robots_own_platform_is_not_an_obstacle():
    desc = SimpleNamespace(robot_base_position_world_m=(1.0, 2.0, 0.3), robot_base_yaw_deg=90.0)
    # In the base frame (x forward = world +y here): on the platform's top, beside it, and above the arm's base.
    points_base = np.array([[-0.3, 0.0, -0.1], [0.0, 0.5, -0.1], [0.0, 0.0, 0.4]])
    T = base_pose_world(desc.robot_base_position_world_m, np.radians(90.0))
    world = points_base @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(without_platform(world, desc), world[1:])


def test_clear_of_view_is_a_bool():
    from screwgraph.trials.trial_config import TrialConfig

    assert TrialConfig().clear_of_view is True
    with pytest.raises(InputError, match="TrialConfig.clear_of_view must be True or False"):
        TrialConfig(clear_of_view="yes")
