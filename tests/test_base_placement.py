"""The mobile base: the opening hypotheses, the chosen base pose, the platform in the world, and whole trials."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest

from screwgraph.cli import main
from screwgraph.control.base_placement import BasePlacementConfig, choose_base_pose, opening_hypotheses
from screwgraph.control.differential_ik import DifferentialIK
from screwgraph.control.grasp_motions import plan_grasp
from screwgraph.control.opening_config import OpeningConfig
from screwgraph.control.robot_kinematics import RobotKinematics, base_pose_world
from screwgraph.errors import InputError
from screwgraph.robots.iiwa14 import HOME_Q_RAD
from screwgraph.robots.mobile_base import MOBILE_BASE
from screwgraph.screw import JointType, point_velocity, twist_from_joint
from screwgraph.world.scene import DEFAULT_SCENE, SceneDescription, build_scene
from screwgraph.world.scene_io import load_scene, save_scene


def _handle(position, facing=(-1.0, 0.0, 0.0)) -> np.ndarray:
    """A vertical bar at ``position`` on a part facing ``facing`` (the handle's z)."""
    z = np.asarray(facing, dtype=float) / np.linalg.norm(facing)
    x = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = position
    return T


def test_every_hypothesis_first_moves_the_handle_out_of_the_part_or_along_the_face():
    T = _handle((2.0, 1.0, 0.8))
    hypotheses = opening_hypotheses(T)
    assert [h.label for h in hypotheses] == ["hinged left", "hinged right", "flap down", "flap up", "drawer",
                                             "slider left", "slider right"]
    for h in hypotheses:
        velocity = point_velocity(h.twist_world, T[:3, 3])
        assert velocity @ T[:3, 2] >= -1e-9, h.label
        assert h.weight == 1.0


def test_a_prior_comes_first_and_outweighs_all_the_generic_fronts_together():
    T = _handle((2.0, 1.0, 0.8))
    # A prior pointing the wrong way (into the part) is turned round.
    prior = -twist_from_joint(JointType.REVOLUTE, [0, 0, 1], [2.05, 1.35, 0.8])
    hypotheses = opening_hypotheses(T, prior, JointType.REVOLUTE)
    assert hypotheses[0].label == "prior (revolute)" and hypotheses[0].weight == 1.0
    assert point_velocity(hypotheses[0].twist_world, T[:3, 3]) @ T[:3, 2] > 0
    assert [h.weight for h in hypotheses[1:]] == pytest.approx([0.5 / 7] * 7)
    # A base pose that keeps only the prior's path inside beats one that keeps every generic path.
    assert sum(h.weight for h in hypotheses[1:]) < hypotheses[0].weight
    # Each path goes to the target plus the controller's lead: 3 cm at the hinge's lever of 35.4 cm ...
    lever = math.hypot(0.05, 0.35)
    assert hypotheses[0].extent == pytest.approx(math.radians(60.0) + 0.03 / lever)
    # ... or along a slide.
    assert [h.extent for h in hypotheses if h.label == "drawer"] == [pytest.approx(0.28)]
    with_less = opening_hypotheses(T, prior, JointType.REVOLUTE, generic_total_weight=0.25, lead_m=0.0)
    assert [h.weight for h in with_less[1:]] == pytest.approx([0.25 / 7] * 7)
    assert with_less[0].extent == pytest.approx(math.radians(60.0))


def test_a_hinge_farther_than_any_front_is_planned_only_as_far_as_a_slide():
    T = _handle((2.0, 1.0, 0.8))
    far = twist_from_joint(JointType.REVOLUTE, [0, 0, 1], [2.05, 2.5, 0.8])  # 1.5 m beside the handle
    near = twist_from_joint(JointType.REVOLUTE, [0, 0, 1], [2.05, 2.0, 0.8])  # 1.0 m: as a long door's
    lever = math.hypot(0.05, 1.5)
    assert opening_hypotheses(T, far, JointType.REVOLUTE)[0].extent == pytest.approx((0.25 + 0.03) / lever)
    assert opening_hypotheses(T, near, JointType.REVOLUTE)[0].extent == \
        pytest.approx(math.radians(60.0) + 0.03 / math.hypot(0.05, 1.0))


def test_no_path_is_planned_into_the_floor():
    """Seed 16 #8: a prior hinge far below a low handle swung its path into the floor and over every pose."""
    T = _handle((2.0, 1.0, 0.33))
    below = twist_from_joint(JointType.REVOLUTE, [0, 1, 0], [2.05, 1.0, 0.33 - 1.1])  # a flap hinged 1.1 m down
    prior = opening_hypotheses(T, below, JointType.REVOLUTE)[0]
    from screwgraph.control.base_placement import FLOOR_MARGIN_M
    from screwgraph.control.opening_schedule import target_pose

    assert math.radians(35.0) < prior.extent < math.radians(42.0)  # the handle reaches the floor at about 40 deg
    heights = [target_pose(prior.twist_world, prior.extent * k / 50, T)[2, 3] for k in range(51)]
    assert min(heights) >= FLOOR_MARGIN_M - 1e-9
    # ... and only as far as the floor: a little more (two of its 64 samples) would reach it.
    assert target_pose(prior.twist_world, prior.extent + math.radians(2.0), T)[2, 3] < FLOOR_MARGIN_M
    # A path that stays above the floor keeps its extent (the generic flap down from a high handle).
    high = _handle((2.0, 1.0, 0.9))
    flap_down = [h for h in opening_hypotheses(high) if h.label == "flap down"][0]
    assert flap_down.extent == pytest.approx(math.radians(60.0) + 0.03 / math.hypot(0.05, 0.30))


def test_a_handle_every_pose_of_which_stands_on_its_path_says_so():
    T = _handle((2.0, 1.0, 0.4))
    slide_at_robot = [h for h in opening_hypotheses(T, lead_m=0.0) if h.label == "drawer"]
    config = BasePlacementConfig(distances_m=(0.55,), lateral_m=(0.0,), yaw_offsets_deg=(0.0,))
    long_pull = [type(slide_at_robot[0])("drawer", JointType.PRISMATIC, slide_at_robot[0].twist_world, 1.0)]
    with pytest.raises(InputError, match=r"the platform would stand on a predicted path of the handle at every one "
                                         r"of the 1 poses on the floor tried"):
        choose_base_pose(T, long_pull, 0.02, config)


def test_a_path_crossing_every_pose_is_left_out_and_counted_outside():
    """Seeds 11 #196 and 16 #262: a drawer's prior from the view was a hinge about 1 m off, whose path swung the
    handle down through the floor in front of it, over every pose the platform could take. The robot stands
    for the other paths instead of giving up before the grasp."""
    T = _handle((2.0, 1.0, 0.78))
    far_hinge = twist_from_joint(JointType.REVOLUTE, [0, 1, 0], [2.05, 1.0, 0.78 - 1.0])
    hypotheses = opening_hypotheses(T, far_hinge, JointType.REVOLUTE)
    config = BasePlacementConfig(distances_m=(0.55, 0.75, 0.95), lateral_m=(-0.15, 0.15), yaw_offsets_deg=(0.0,))
    placement = choose_base_pose(T, hypotheses, MOBILE_BASE.lift_heights_m, config)
    assert placement.crossing == ("prior (revolute)",)
    assert "prior (revolute)" in placement.outside and "prior (revolute)" not in placement.inside
    assert "placed without prior (revolute), whose path crossed every pose the platform could take" in \
        placement.summary()
    # The platform keeps clear of every other path.
    from screwgraph.control.base_placement import _path, _platform_clear

    for h in hypotheses[1:]:
        points = np.array([X[:3, 3] for X in _path(h, T, config.screen_samples)] + [T[:3, 3]])
        assert _platform_clear(placement.T_world_base, points, T[:3, 3], T[:3, 2], config), h.label
    # A pose clear of every path leaves nothing out.
    assert choose_base_pose(T, hypotheses[1:], MOBILE_BASE.lift_heights_m, config).crossing == ()


@pytest.mark.parametrize("height_m", [0.3, 0.9, 1.3])
def test_the_chosen_base_faces_the_handle_keeps_clear_and_reaches_the_grasp(height_m):
    T = _handle((2.0, 1.0, height_m))
    config = BasePlacementConfig()
    placement = choose_base_pose(T, opening_hypotheses(T), MOBILE_BASE.height_m, config)
    x, y, z = placement.position_world_m
    assert z == pytest.approx(MOBILE_BASE.height_m)
    assert x < 2.0 - config.distances_m[0] + 1e-9  # in front of the part
    assert abs(placement.yaw_deg) <= max(config.yaw_offsets_deg) + 1e-6  # facing it (the part faces -x)
    assert placement.inside and set(placement.inside).isdisjoint(placement.outside)
    # The grasp is reachable from there (checked again here, from scratch).
    kinematics = RobotKinematics(placement.T_world_base)
    ik = DifferentialIK(kinematics, OpeningConfig().ik)
    assert plan_grasp(ik, kinematics.T_world_grasp(HOME_Q_RAD), HOME_Q_RAD, T, OpeningConfig()) is not None
    # The platform keeps its clearance from the handle.
    local = np.linalg.inv(placement.T_world_base) @ np.append(T[:3, 3], 1.0)
    assert local[0] > MOBILE_BASE.front_m + config.clearance_m


def test_a_path_out_of_reach_is_reported_outside():
    # A drawer pulled 25 cm straight at a base that may stand only 75 cm away: the elbow runs out.
    T = _handle((2.0, 1.0, 0.6))
    drawer = [h for h in opening_hypotheses(T, lead_m=0.0) if h.label == "drawer"]
    near = BasePlacementConfig(distances_m=(0.75,), lateral_m=(0.0,), yaw_offsets_deg=(0.0,))
    far = BasePlacementConfig(distances_m=(0.95,), lateral_m=(0.0,), yaw_offsets_deg=(0.0,))
    assert choose_base_pose(T, drawer, MOBILE_BASE.height_m, near).outside == ("drawer",)
    assert choose_base_pose(T, drawer, MOBILE_BASE.height_m, far).inside == ("drawer",)


def test_no_pose_reaches_a_handle_out_of_reach():
    T = _handle((2.0, 1.0, 2.4))
    with pytest.raises(InputError, match=r"no base pose reaches the grasp at \(2.00, 1.00, 2.40\) m"):
        choose_base_pose(T, opening_hypotheses(T), MOBILE_BASE.height_m)


def test_a_handle_facing_up_needs_a_side_to_stand_on():
    T = _handle((2.0, 1.0, 0.5), facing=(0.0, 0.0, 1.0))
    with pytest.raises(InputError, match="the handle faces up or down"):
        choose_base_pose(T, opening_hypotheses(T), MOBILE_BASE.height_m)


def test_the_platform_stands_under_the_arm_and_goes_through_scene_files(tmp_path):
    desc = SceneDescription(cabinets=DEFAULT_SCENE.cabinets, robot_base_position_world_m=(0.1, 0.2, 0.3),
                            robot_base_yaw_deg=90.0, robot_platform=True)
    model = build_scene(desc)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    geom = model.geom("robot_platform").id
    assert model.geom_size[geom][2] == pytest.approx(0.15)  # from the floor up to the arm's base
    centre = data.geom_xpos[geom]
    back_to_front = 0.5 * (MOBILE_BASE.front_m - MOBILE_BASE.back_m)
    np.testing.assert_allclose(centre, [0.1, 0.2 + back_to_front, 0.15], atol=1e-9)  # yaw 90: x forward is +y
    path = tmp_path / "scene.toml"
    save_scene(desc, path)
    assert load_scene(path).robot_platform is True
    with pytest.raises(InputError, match="a platform needs the arm's base above the floor"):
        build_scene(SceneDescription(cabinets=(), robot_platform=True))
    with pytest.raises(InputError, match="platform must be true or false"):
        SceneDescription(cabinets=(), robot_platform="yes")


def test_an_unknown_base_mode_is_refused():
    from screwgraph.trials.trial_config import TrialConfig

    with pytest.raises(InputError, match="unknown base 'wheels'; use one of fixed, mobile"):
        TrialConfig(base="wheels")


@pytest.mark.slow
def test_a_bottom_flap_the_fixed_arm_cannot_reach_opens_from_the_mobile_base():
    # Full-system trial 2 of seed 1 (bottom flap, wrong prior): 'unreachable' with the arm fixed.
    from screwgraph.experiments.full_system import trial_scene
    from screwgraph.trials.open_trial import run_trial
    from screwgraph.trials.trial_config import TrialConfig

    scene, front = trial_scene(np.random.default_rng([1, 2]), "bottom")
    fixed = run_trial(TrialConfig(scene=scene, front=front, prior="wrong", seed=1002))
    mobile = run_trial(TrialConfig(scene=scene, front=front, prior="wrong", base="mobile", seed=1002))
    assert fixed.failure == "unreachable" and fixed.base is None
    assert mobile.success and mobile.limit_violations == 0 and mobile.velocity_violations == 0
    assert mobile.base["mode"] == "mobile" and mobile.base["failure"] is None and mobile.base["moved_m"] > 0.05
    assert mobile.base["inside"][0] == "prior (prismatic)"  # the wrong prior: a drawer
    events = [e for _, e in mobile.events]
    assert events.index("approach") >= 0 and mobile.sim_time_s > 0


@pytest.mark.slow
def test_open_with_a_mobile_base_says_where_it_stood(capsys):
    code = main(["open", "--door", "3", "--base", "mobile", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    result = json.loads(out)
    assert result["success"] and result["base"]["mode"] == "mobile"
    x, y, z = result["base"]["position_m"]
    assert z == pytest.approx(MOBILE_BASE.height_m) and math.isfinite(result["base"]["yaw_deg"])
    assert result["base"]["summary"].startswith("base placed at x ")


def _posed_arms(seed: int):
    """Five random postures of an arm on a base at (1, 2, 0.3) m turned 0.7 rad: (kinematics, its model, a
    data with the posture's forward kinematics, q, the generator for the test's own draws)."""
    kinematics = RobotKinematics(base_pose_world((1.0, 2.0, 0.3), 0.7))
    model, data = kinematics.model, mujoco.MjData(kinematics.model)
    rng = np.random.default_rng(seed)
    for _ in range(5):
        q = rng.uniform(-2.0, 2.0, 7)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        yield kinematics, model, data, q, rng


def _solid_samples(model, data, g, rng, n=6000) -> np.ndarray:
    """Points inside geom ``g`` (a capsule: its segment's ends and points along it, each moved by up to its
    radius in a random direction; a box: its corners and points filling it), in the model's frame."""
    size = model.geom_size[g]
    if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
        u = rng.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        t = np.concatenate([np.full(n // 3, -1.0), np.full(n // 3, 1.0), rng.uniform(-1.0, 1.0, n - 2 * (n // 3))])
        points = np.column_stack([np.zeros((n, 2)), t * size[1]]) + size[0] * u
    else:
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
        points = np.vstack([signs, rng.uniform(-1.0, 1.0, (n, 3))]) * size[:3]
    return data.geom_xpos[g] + points @ data.geom_xmat[g].reshape(3, 3).T


def test_the_lowest_point_of_the_arm_is_its_lowest_surface_point():
    for kinematics, model, data, q, rng in _posed_arms(3):
        lowest = kinematics.lowest_point_world_m(q)
        surface = []
        for g in range(1, model.ngeom):
            world = _solid_samples(model, data, g, rng) @ kinematics.T_world_base[:3, :3].T
            surface.append(world[:, 2].min() + kinematics.T_world_base[2, 3])
        assert lowest <= min(surface) + 1e-9  # a bound from below ...
        assert lowest >= min(surface) - 2e-3  # ... and the surface's own (the capsules exactly, not their boxes)


def test_the_plane_clearance_of_the_arm_is_its_nearest_surface_point_to_the_plane():
    for kinematics, model, data, q, rng in _posed_arms(4):
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        point = np.array([1.0, 2.0, 0.8]) + rng.uniform(-0.5, 0.5, 3)
        clearance = kinematics.plane_clearance_m(q, point, normal)
        distances = []
        for g in range(1, model.ngeom):
            base = _solid_samples(model, data, g, rng)
            world = base @ kinematics.T_world_base[:3, :3].T + kinematics.T_world_base[:3, 3]
            distances.append(((world - point) @ normal).min())
        assert clearance <= min(distances) + 1e-9  # a bound ...
        assert clearance >= min(distances) - 2e-3  # ... and the surface's own


def test_the_support_point_of_other_shapes_is_exact_or_their_boxes_corner():
    """A sphere's and a cylinder's support points are on their surfaces; an ellipsoid (not modelled) falls
    back on its bounding box's corner, which lies outside it."""
    from screwgraph.control.robot_kinematics import box_corners_against, support_points_against

    model = mujoco.MjModel.from_xml_string("""<mujoco><worldbody><body euler="20 35 50">
        <geom type="sphere" size="0.1"/><geom type="cylinder" size="0.1 0.2" pos="1 0 0"/>
        <geom type="ellipsoid" size="0.1 0.2 0.3" pos="2 0 0"/></body></worldbody></mujoco>""")
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    up = np.array([0.0, 0.0, 1.0])
    low = support_points_against(model, data, up, np.arange(3))
    assert low[0][2] == pytest.approx(data.geom_xpos[0][2] - 0.1)
    axis = data.geom_xmat[1].reshape(3, 3)[:, 2]
    rim = 0.2 * abs(axis[2]) + 0.1 * math.sqrt(1.0 - axis[2] ** 2)  # the end face's rim, the lowest
    assert low[1][2] == pytest.approx(data.geom_xpos[1][2] - rim)
    np.testing.assert_allclose(low[2], box_corners_against(model, data, up, np.array([2]))[0])


def test_the_base_pose_keeps_the_approach_from_home_in_front_of_the_handles_plane():
    """A drawer's bar 1 m high: without the check, the best pose stands 0.55 m from it with the lift at
    its lowest, and the joint motion from home to the pre-grasp sweeps the arm 8 cm through the front
    (campaign seed 5, #21: the home posture at the chosen pose pushed the front above open)."""
    from dataclasses import replace

    from screwgraph.control.grasp_motions import approach_sweep_clearance_m

    T = _handle((2.0, 1.0, 1.0))
    hypotheses = [h for h in opening_hypotheses(T) if h.label == "drawer"]
    clearances = {}
    for name, config in {"off": replace(BasePlacementConfig(), approach_clearance_m=-1e9),
                         "on": BasePlacementConfig()}.items():
        placement = choose_base_pose(T, hypotheses, MOBILE_BASE.lift_heights_m, config=config)
        kinematics = RobotKinematics(placement.T_world_base)
        ik = DifferentialIK(kinematics, OpeningConfig().ik)
        _, q_pre, _ = plan_grasp(ik, kinematics.T_world_grasp(HOME_Q_RAD), HOME_Q_RAD, T, OpeningConfig())
        clearances[name] = approach_sweep_clearance_m(kinematics, HOME_Q_RAD, q_pre, T)
        assert placement.inside == ("drawer",), name
    assert clearances["off"] < -0.05 and clearances["on"] >= BasePlacementConfig().approach_clearance_m, clearances


def test_the_lift_raises_the_arm_for_a_high_top_flap_that_is_out_of_reach_0_3_m_up():
    # Campaign seed 4, #86: a top flap's horizontal bar 1.10 m high, 29 cm below its hinge; the true
    # path (to 60 deg plus the lead) from the grasp the camera's view gave.
    T = np.array([[0.0771, 0.0001, -0.997, 1.1456], [0.997, 0.0013, 0.0771, -0.6377],
                  [0.0013, -1.0, 0.0, 1.0961], [0.0, 0.0, 0.0, 1.0]])
    T[:3, :3] = np.linalg.qr(T[:3, :3])[0] * np.sign(np.diag(np.linalg.qr(T[:3, :3])[1]))  # re-orthonormalised
    truth = np.array([0.0771, 0.997, 0.0, -1.3718, 0.1061, 1.2543])
    hypotheses = opening_hypotheses(T, truth, JointType.REVOLUTE)[:1]
    facing = np.array([-1.1456, 0.6377, -0.7961])
    fixed_height = choose_base_pose(T, hypotheses, 0.3, facing_hint=facing)
    lifted = choose_base_pose(T, hypotheses, MOBILE_BASE.lift_heights_m, facing_hint=facing)
    assert fixed_height.outside == ("prior (revolute)",)
    assert lifted.inside == ("prior (revolute)",)
    assert lifted.position_world_m[2] == pytest.approx(0.75) and "arm 0.75 m up" in lifted.summary()
    # Wherever it stands, the arm keeps off the floor at the grasp.
    kinematics = RobotKinematics(lifted.T_world_base)
    ik = DifferentialIK(kinematics, OpeningConfig().ik)
    T_grasp, q_pre, _ = plan_grasp(ik, kinematics.T_world_grasp(HOME_Q_RAD), HOME_Q_RAD, T, OpeningConfig())
    assert kinematics.lowest_point_world_m(q_pre) > BasePlacementConfig().floor_clearance_m


@pytest.mark.parametrize("heights", [(), (-0.1,), (float("nan"),)])
def test_bad_base_heights_are_refused(heights):
    T = _handle((2.0, 1.0, 0.8))
    with pytest.raises(InputError, match="the base heights must be finite and at least 0 m"):
        choose_base_pose(T, opening_hypotheses(T), heights)
