"""Tests of the vision prior (click -> mask -> flow network -> twist prior), the network prior source of a
trial, and ``screwgraph demo``."""

from __future__ import annotations

import json
import os
from dataclasses import replace

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from screwgraph.cli import main  # noqa: E402
from screwgraph.control.prior_source import PRIOR_KINDS, PRIOR_SOURCES, make_prior  # noqa: E402
from screwgraph.errors import InputError  # noqa: E402
from screwgraph.perception.flow_network import NETWORK_POINTS, load_flow_network  # noqa: E402
from screwgraph.perception.vision_prior import STAGES, vision_prior  # noqa: E402
from screwgraph.robot_interface import RGBDFrame  # noqa: E402
from screwgraph.robots.iiwa14 import HOME_Q_RAD  # noqa: E402
from screwgraph.screw import JointType  # noqa: E402
from screwgraph.trials.network_prior import (  # noqa: E402
    LOOK_AWAY_Q_RAD,
    compare_with_truth,
    handle_click,
)
from screwgraph.trials.open_trial import run_trial
from screwgraph.trials.trial_config import TrialConfig

# noqa: E402
from screwgraph.world.camera import SimCamera  # noqa: E402
from screwgraph.world.scene import DEFAULT_SCENE, build_scene  # noqa: E402
from screwgraph.world.sim_world import SimWorld  # noqa: E402
from sim_views import capture_with_arm_at


@pytest.fixture(scope="module")
def default_world():
    """The default scene with the arm turned out of the camera's view, as a network trial captures it."""
    world = SimWorld(DEFAULT_SCENE)
    frame = capture_with_arm_at(world, LOOK_AWAY_Q_RAD)
    yield world, frame
    world.close()


def _prior_for(world, frame, front: str, seed: int = 0):
    T = world.handle_pose_world(front)
    result = vision_prior(frame, handle_click(frame, T), seed=seed)
    assert result.failure is None, result.failure
    return result, compare_with_truth(result.prior.twist_world, world.front_truth(front).twist_world, T[:3, 3])


# --- the view --------------------------------------------------------------------------------------


def test_the_arm_turned_away_hides_no_front_but_at_home_it_hides_half_the_right_door(default_world):
    """The reason a network trial turns the arm away before capturing (see experiments/network_prior.py)."""
    world, away = default_world
    model = build_scene(DEFAULT_SCENE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with SimCamera.for_scene(model, data, DEFAULT_SCENE.camera) as camera:
        unobstructed = camera.capture()
    with SimWorld(DEFAULT_SCENE) as at_home:
        home = capture_with_arm_at(at_home, HOME_Q_RAD)
    for name in DEFAULT_SCENE.front_names():
        pixels = (unobstructed.segmentation == model.body(name).id).sum()
        assert (away.segmentation == world.model.body(name).id).sum() >= 0.99 * pixels, name
    b = world.model.body("front_b").id
    assert (home.segmentation == b).sum() < 0.6 * (unobstructed.segmentation == model.body("front_b").id).sum()


# --- the vision prior on the default scene -----------------------------------------------------------


@pytest.mark.parametrize("front, joint_type", [("front_c", JointType.PRISMATIC), ("front_d", JointType.REVOLUTE)])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_network_prior_has_the_right_type_and_axis_on_the_drawer_and_the_flap(default_world, front, joint_type,
                                                                              seed):
    """docs/perception.md: flow cosine 0.99 (drawers) and 0.98 (flaps) on unseen cabinets. Measured here
    with the committed network over 20 subset seeds each: the type right every time; axis error median
    1.1 deg, at most 3.1 (drawer), median 0.8, at most 3.0 (flap); the flap's hinge 2.1 cm off (median),
    at most 2.6 cm."""
    world, frame = default_world
    result, errors = _prior_for(world, frame, front, seed)
    assert result.joint_type is joint_type and result.prior.joint_type is joint_type
    assert errors["type_right"] is True and errors["axis_error_deg"] < 8.0
    if joint_type is JointType.REVOLUTE:
        assert errors["axis_offset_m"] < 0.05


@pytest.mark.parametrize("front", ["front_a", "front_b"])
def test_network_prior_on_side_hinged_doors_gets_the_type_and_the_axis_direction(default_world, front):
    """The network's flow cosine on side-hinged doors is 0.87-0.89 on unseen cabinets (the lowest of the
    kinds: a closed door and a sliding door look alike). With the two-plane fit (the default) the default
    doors' priors were right in all 20 subset seeds measured, axis error median 4.1 (left) and 0.7 deg
    (right), at most 10.5 and 3.8; hinge 2-4 cm off (at most 7). Asserted here (seed 0): the type and the
    axis direction."""
    world, frame = default_world
    result, errors = _prior_for(world, frame, front)
    assert errors["type_right"] is True and errors["axis_error_deg"] < 12.0


def test_vision_prior_feeds_the_network_disjoint_training_sized_subsets_and_times_every_stage(default_world):
    world, frame = default_world
    result, _ = _prior_for(world, frame, "front_d")
    context = load_flow_network().context_points  # the committed network's context points per subset
    assert len(result.points_cam) == 4 * (NETWORK_POINTS - context) == len(result.flow_cam)
    assert len(result.context_points_cam) == 4 * context
    assert len(np.unique(result.points_cam, axis=0)) == len(result.points_cam)
    assert result.n_mask_pixels > 10_000 and result.mask.sum() >= result.n_mask_pixels
    assert set(result.timings_s) == set(STAGES) | {"total"}
    assert all(t >= 0.0 for t in result.timings_s.values())
    assert result.timings_s["total"] >= sum(result.timings_s[s] for s in STAGES)
    # Repeatable for a seed, different subsets for another.
    again = vision_prior(frame, result.click_px, seed=0)
    np.testing.assert_array_equal(again.points_cam, result.points_cam)
    other = vision_prior(frame, result.click_px, seed=1)
    assert not np.array_equal(other.points_cam, result.points_cam)


def test_vision_prior_gives_a_context_network_ring_points_around_the_mask(default_world):
    """A network trained with context gets its context points from the ring around the mask, none from
    the mask itself, and only the mask points' flow is kept."""
    import torch

    from screwgraph.perception.flow_network import FlowNetwork
    from screwgraph.perception.point_cloud import pixels_from_points_cam

    world, frame = default_world
    torch.manual_seed(0)
    network = FlowNetwork(part_indicator=True, context_points=100).eval()
    click = handle_click(frame, world.handle_pose_world("front_c"))
    result = vision_prior(frame, click, network=network)
    assert result.failure is None, result.failure
    assert len(result.points_cam) == len(result.flow_cam) == 4 * (NETWORK_POINTS - 100)
    assert len(result.context_points_cam) == 4 * 100
    uv = np.round(pixels_from_points_cam(frame.K, result.context_points_cam)).astype(int)
    assert not result.mask[uv[:, 1], uv[:, 0]].any()
    from scipy.spatial import cKDTree

    distance = cKDTree(result.points_cam).query(result.context_points_cam)[0]
    assert np.all(distance < 0.12)  # within the ring's 2 x 5 cm of the mask (and the subsampling gaps)
    without = vision_prior(frame, click, network=FlowNetwork().eval())
    assert len(without.context_points_cam) == 0 and len(without.points_cam) == 4 * NETWORK_POINTS


def test_vision_prior_returns_a_world_frame_prior_oriented_to_open(default_world):
    """+theta moves the grasp point out of the panel, towards the camera side (the handle's z)."""
    from screwgraph.screw import point_velocity

    world, frame = default_world
    for front in DEFAULT_SCENE.front_names():
        result, _ = _prior_for(world, frame, front)
        T = world.handle_pose_world(front)
        velocity = point_velocity(result.prior.twist_world, result.grasp_point_world)
        assert velocity @ T[:3, 2] > 0.0, front
        assert result.prior.source == "network"


# --- failures: one line, no prior ----------------------------------------------------------------------


def _assert_failure(result, *words: str) -> None:
    assert result.prior is None and result.fit is None
    assert isinstance(result.failure, str) and "\n" not in result.failure
    for word in words:
        assert word in result.failure, result.failure


def test_a_click_on_the_floor_says_so_and_gives_no_prior(default_world):
    _, frame = default_world
    result = vision_prior(frame, (60, 450))
    _assert_failure(result, "(60, 450)", "horizontal surface", "not on a door or drawer front")
    assert result.mask is None and "segment" not in result.timings_s


def test_a_click_on_the_background_without_depth_says_so(default_world):
    _, frame = default_world
    assert frame.depth_m[5, 5] == 0.0  # the top left corner sees nothing
    _assert_failure(vision_prior(frame, (5, 5)), "no valid depth", "(5, 5)")


def test_a_click_off_the_image_says_so(default_world):
    _, frame = default_world
    _assert_failure(vision_prior(frame, (700, 100)), "outside the 640x480 image")
    _assert_failure(vision_prior(frame, (float("nan"), 100)), "outside")


def test_a_frame_without_depth_gives_no_prior(default_world):
    world, frame = default_world
    blind = replace(frame, depth_m=np.zeros_like(frame.depth_m))
    click = handle_click(frame, world.handle_pose_world("front_d"))
    _assert_failure(vision_prior(blind, click), "no valid depth")


def _flat_frame(depth: np.ndarray, segmentation: np.ndarray | None = None) -> RGBDFrame:
    """A 640x480 frame looking along world x (image up = world z) at whatever ``depth`` holds."""
    K = np.array([[617.0, 0.0, 319.5], [0.0, 617.0, 239.5], [0.0, 0.0, 1.0]])
    T_world_cam = np.eye(4)
    T_world_cam[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    return RGBDFrame(np.full((480, 640, 3), 200, np.uint8), depth.astype(np.float32), K, T_world_cam, segmentation)


def test_an_empty_mask_gives_no_prior():
    """The clicked part covers 30 pixels (a mask needs 50): the oracle backend's mask is empty."""
    segmentation = np.full((480, 640), -1, np.int32)
    segmentation[200:205, 300:306] = 7
    frame = _flat_frame(np.ones((480, 640)), segmentation)
    _assert_failure(vision_prior(frame, (302, 202), backend="oracle"), "mask", "is empty", "30 pixels")


def test_a_tiny_patch_gives_no_surface_to_segment():
    """A flat patch of 8 x 8 pixels facing the camera 1 m away, nothing around it: too few pixels with
    depth (and normals) for the geometric backend to find a plane."""
    depth = np.zeros((480, 640))
    depth[200:208, 300:308] = 1.0
    _assert_failure(vision_prior(_flat_frame(depth), (303, 203)), "no surface", "too few pixels with depth")


def test_bad_arguments_raise_input_error(default_world):
    _, frame = default_world
    with pytest.raises(InputError, match="two numbers"):
        vision_prior(frame, (1, 2, 3))
    with pytest.raises(InputError, match="segmentation backend"):
        vision_prior(frame, (300, 300), backend="magic")
    with pytest.raises(InputError, match="n_subsets"):
        vision_prior(frame, (300, 300), n_subsets=0)
    # An unknown fit method is refused before any stage runs, even for a click that would fail.
    with pytest.raises(InputError, match="unknown affordance fit method 'magic'"):
        vision_prior(frame, (5, 5), method="magic")
    h, w = frame.depth_m.shape
    with pytest.raises(InputError, match=f"colour image must be \\({h}, {w}, 3\\)"):
        vision_prior(replace(frame, rgb=frame.rgb[: h // 2]), (300, 300))
    with pytest.raises(InputError, match="depth image must be 2-D"):
        vision_prior(replace(frame, depth_m=frame.depth_m[..., None]), (300, 300))
    with pytest.raises(InputError, match="segmentation must be"):
        vision_prior(replace(frame, segmentation=frame.segmentation[:, : w // 2]), (300, 300))


# --- the prior source in trials ----------------------------------------------------------------------


def test_network_is_a_trial_prior_source_but_not_one_make_prior_can_draw():
    assert "network" in PRIOR_SOURCES and "network" not in PRIOR_KINDS
    with pytest.raises(InputError, match="needs a camera frame and a click"):
        make_prior("network", np.eye(4))


@pytest.mark.parametrize("kwargs, match", [
    (dict(prior="none", click_uv=(300, 200)), "needs prior 'network' or grasp 'view'"),
    (dict(prior="network", click_uv=(300,)), "two numbers"),
    (dict(prior="network", click_uv=(float("inf"), 2)), "finite"),
])
def test_trial_config_checks_the_click(kwargs, match):
    with pytest.raises(InputError, match=match):
        TrialConfig(**kwargs)


def test_trial_with_the_network_prior_opens_the_flap():
    """The whole loop (about 18 s simulated, 4-7 s of wall time): turn away, capture, click the handle,
    vision prior, turn back, approach, grasp, open."""
    result = run_trial(TrialConfig(front="front_d", prior="network", seed=0))
    assert result.success, result.summary()
    v = result.vision
    assert v["failure"] is None and v["click_source"] == "handle" and v["clicked_part"] == "front_d"
    assert v["prior_type"] == "revolute" and v["type_right"] is True and v["axis_error_deg"] < 8.0
    assert result.prior == "network" and result.prior_type == "revolute" and result.prior_wrong is False
    context = load_flow_network().context_points
    assert v["mask_pixels"] > 10_000 and v["n_points"] == 4 * (NETWORK_POINTS - context)
    assert v["n_context_points"] == 4 * context
    assert 5.0 < v["observe_sim_s"] < 9.0 and result.sim_time_s > v["observe_sim_s"]
    assert [e for _, e in result.events][:3] == ["vision: turn out of the camera's view", "vision: capture",
                                                 "vision: turn back home"]
    assert result.limit_violations == 0 and result.velocity_violations == 0
    assert result.max_speed_fraction < 0.7
    json.dumps(result.to_json_dict())  # the vision record is JSON-ready
    assert "vision: click (" in result.summary() and "prior revolute" in result.summary()


def test_trial_can_capture_with_the_arm_at_home_for_comparison():
    result = run_trial(TrialConfig(front="front_b", prior="network", clear_view=False, time_limit_s=0.5))
    assert result.vision["clear_view"] is False and result.vision["observe_sim_s"] == 0.0
    assert [e for _, e in result.events][0] == "vision: capture"
    assert result.vision["mask_pixels"] < 0.6 * 16_132  # the arm hides about half of the right door


def test_trial_with_a_bad_click_runs_without_a_prior_and_says_why():
    result = run_trial(TrialConfig(front="front_c", prior="network", click_uv=(5, 5), time_limit_s=1.0))
    v = result.vision
    assert "no valid depth" in v["failure"] and v["prior_type"] is None and v["clicked_part"] is None
    assert result.prior == "network" and result.prior_type is None and result.prior_wrong is False
    assert "no prior: the vision prior failed" in result.prior_description
    assert "ran without a prior" in result.summary()


# --- the command line ---------------------------------------------------------------------------------


@pytest.mark.parametrize("argv", [
    ["demo", "--click", "3"],
    ["demo", "--click", "a,b"],
    ["demo", "--click", "1,nan"],
    ["open", "--prior", "network", "--click", "1,2,3"],
    ["open", "--click", "300,200"],  # a click without --prior network
    ["demo", "--front", "front_z"],
])
def test_bad_click_or_front_exits_2_with_one_line(capsys, argv):
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert captured.out == "" and len(lines) == 1 and lines[0].startswith("screwgraph: error: ")
    assert "--click" in lines[0] or "--front" in lines[0]


def test_demo_refuses_a_bad_out_folder_or_video_path_before_any_work(tmp_path, capsys):
    occupied = tmp_path / "a_file"
    occupied.write_text("not a folder")
    for argv, words in ((["demo", "--out", str(occupied)], "--out"),
                        (["demo", "--click", "5,5", "--video", str(tmp_path / "x.mp4")], "--video")):
        assert main(argv) == 2
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("screwgraph: error: ") and words in lines[0], lines


def test_demo_writes_its_pictures_and_summaries(tmp_path, capsys):
    """A short opening (6 s of simulated time after the camera step) keeps this fast."""
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--time-limit", "6", "--video", str(out / "demo.gif")]) == 0
    captured = capsys.readouterr()
    for name in ("camera.png", "mask.png", "flow.png", "estimate.png", "summary.json", "summary.md", "demo.gif"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
        assert str(out / name) in captured.out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["front"] == "front_d" and summary["vision"]["prior_type"] == "revolute"
    assert summary["vision"]["failure"] is None and summary["wall_time_s"] > 0
    assert "![flow and prior](flow.png)" in (out / "summary.md").read_text()
    assert "vision: click" in captured.err and "grasping the handle of front_d" in captured.err


def test_demo_with_a_click_on_nothing_goes_on_without_a_prior(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--click", "5,5", "--time-limit", "1"]) == 0
    captured = capsys.readouterr()
    message = [line for line in captured.err.splitlines() if line.startswith("screwgraph demo:")]
    assert len(message) == 1 and "no valid depth" in message[0] and "without a prior" in message[0]
    assert (out / "camera.png").is_file() and not (out / "mask.png").exists() and not (out / "flow.png").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["front"] == "front_d" and summary["vision"]["failure"] is not None
    assert "no prior" in (out / "summary.md").read_text()


def test_demo_click_picks_the_front_under_it():
    from screwgraph.demo.demo_run import front_under_click

    assert front_under_click(DEFAULT_SCENE, (240, 300)) == "front_a"
    assert front_under_click(DEFAULT_SCENE, (413, 150)) == "front_d"
    assert front_under_click(DEFAULT_SCENE, (5, 5)) is None


def test_colour_only_capture_is_the_captures_colour_image(default_world):
    world, frame = default_world
    np.testing.assert_array_equal(world.camera.capture_rgb(), frame.rgb)
