"""The grasp from the clicked geometry (perception/handle_grasp.py), checked against the handle sites of
objects it never reads: the default cabinet's four fronts and a door whose handle is rebuilt as bars of every
orientation and thickness, knobs, and a bar near the panel's edge.

Tolerances: the simulated camera's depth is exact to well under a millimetre at these distances, so the face
normal comes out within a fraction of a degree; the handle's axis within 3 degrees; the centre within 1 cm for
bars (a round bar's visible half biases its footprint by a few millimetres) and 1.5 cm for knobs (whose depth
behind the front is not seen). The gripper's fingers open 14 cm, so these errors still close on the handle.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from screwgraph.errors import InputError
from screwgraph.perception import PerceptionError
from screwgraph.perception.click_segmentation import segment_click
from screwgraph.perception.handle_grasp import HandleGraspConfig, handle_grasp
from screwgraph.perception.point_cloud import organized_points_cam, project_points_world
from screwgraph.trials.network_prior import LOOK_AWAY_Q_RAD
from screwgraph.trials.trial_config import TrialConfig
from screwgraph.trials.trial_scene import trial_scene
from screwgraph.world.scene import DEFAULT_SCENE
from screwgraph.world.sim_world import SimWorld
from sim_views import capture_with_arm_at

ROOT = Path(__file__).resolve().parents[1]
DOOR = (ROOT / "examples" / "objects" / "door.xml").read_text()
#: The example door's handle: its bar, posts and site, replaced by each variant below.
DOOR_HANDLE = re.compile(r'        <geom name="handle_bar".*?<site name="handle"[^>]*/>\n', re.S)


def _bar(direction, centre=(0.063, 0.34, 0.355), radius=0.01, half_length=0.08) -> str:
    """A capsule bar (no posts) and its site: z out of the door (the door body's x), x along the bar."""
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    y = np.cross([1.0, 0.0, 0.0], d)
    c, dd, yy = (" ".join(f"{v:.4f}" for v in a) for a in (centre, d, y))
    return (f'        <geom name="handle_bar" class="steel" type="capsule" pos="{c}" size="{radius} {half_length}" '
            f'zaxis="{dd}" mass="0.1"/>\n        <site name="handle" pos="{c}" xyaxes="{dd} {yy}" size="0.008"/>\n')


def _knob(geom: str, centre=(0.05, 0.34, 0.355)) -> str:
    """A knob on a stem from the door's face (x = 0.018 in the door body), its site at the knob's centre."""
    c = " ".join(f"{v:.4f}" for v in centre)
    stem_half = (centre[0] - 0.018) / 2
    return (f'        <geom name="handle_bar" class="steel" {geom} pos="{c}" mass="0.1"/>\n'
            f'        <geom name="handle_stem" class="steel" type="cylinder" pos="{0.018 + stem_half:.4f} '
            f'{centre[1]} {centre[2]}" size="0.006 {stem_half:.4f}" zaxis="1 0 0" mass="0.02"/>\n'
            f'        <site name="handle" pos="{c}" xyaxes="0 0 1 0 -1 0" size="0.008"/>\n')


# name -> (handle MJCF, expected shape)
HANDLES = {
    "vertical bar": (_bar((0, 0, 1)), "bar"),
    "horizontal bar overhanging the edge": (_bar((0, 1, 0)), "bar"),
    "bar slanted 45 deg": (_bar((0, 1, 1)), "bar"),
    "bar slanted -60 deg": (_bar((0, 0.5, -0.866)), "bar"),
    "thin bar (12 mm)": (_bar((0, 0, 1), radius=0.006), "bar"),
    "thick bar (40 mm)": (_bar((0, 0, 1), centre=(0.073, 0.34, 0.355), radius=0.02), "bar"),
    "short bar (9 cm)": (_bar((0, 0, 1), half_length=0.035), "bar"),
    "bar 2 cm from the free edge": (_bar((0, 0, 1), centre=(0.063, 0.378, 0.355)), "bar"),
    "bar near the top edge": (_bar((0, 1, 0), centre=(0.063, 0.25, 0.575)), "bar"),
    "round knob": (_knob('type="sphere" size="0.02"'), "knob"),
    "square knob": (_knob('type="box" size="0.018 0.018 0.018"'), "knob"),
}


def _capture(world: SimWorld):
    """The scene camera's frame with the arm turned out of the view (as a network trial captures)."""
    return capture_with_arm_at(world, LOOK_AWAY_Q_RAD)


def _click(frame, point_world):
    uv, _ = project_points_world(frame, np.asarray(point_world, dtype=float)[None])
    return uv[0]


def _errors(grasp, T_true):
    """(face normal error deg, handle axis error deg (either sign), centre error m)."""
    T = grasp.T_world_handle
    z = np.degrees(np.arccos(np.clip(T[:3, 2] @ T_true[:3, 2], -1.0, 1.0)))
    x = np.degrees(np.arccos(np.clip(abs(T[:3, 0] @ T_true[:3, 0]), -1.0, 1.0)))
    return z, x, float(np.linalg.norm(T[:3, 3] - T_true[:3, 3]))


@pytest.fixture(scope="module")
def default_view():
    world = SimWorld(DEFAULT_SCENE)
    yield world, _capture(world)
    world.close()


@pytest.mark.parametrize("front", ["front_a", "front_b", "front_c", "front_d"])
@pytest.mark.parametrize("click_offset_m", [0.0, 0.05], ids=["on the bar", "5 cm beside it on the panel"])
def test_grasp_of_each_default_front_matches_its_handle_site(default_view, front, click_offset_m):
    world, frame = default_view
    T_true = world.handle_pose_world(front)
    click = _click(frame, T_true[:3, 3] + click_offset_m * T_true[:3, 1])
    grasp = handle_grasp(frame, segment_click(frame, *click))
    z_deg, x_deg, centre_m = _errors(grasp, T_true)
    assert grasp.shape == "bar"
    assert z_deg < 1.0 and x_deg < 3.0 and centre_m < 0.01, (z_deg, x_deg, centre_m)
    assert 0.15 < grasp.length_m < 0.20 and 0.015 < grasp.width_m < 0.025  # the cabinets' 18 cm, 2 cm bars


@pytest.fixture(scope="module")
def handle_views(tmp_path_factory):
    """One rendered view per handle variant of the example door, placed as `screwgraph open` places it."""
    folder = tmp_path_factory.mktemp("handles")
    views = {}
    for i, (name, (xml, _)) in enumerate(HANDLES.items()):
        path = folder / f"door_{i}.xml"
        path.write_text(DOOR_HANDLE.sub(xml, DOOR))
        scene, fronts, _ = trial_scene(TrialConfig(object_file=str(path), handle_site="handle", object_joint="hinge"))
        world = SimWorld(scene, object_fronts=fronts)
        views[name] = (_capture(world), world.handle_pose_world(fronts[0].object_name))
        world.close()
    return views


def test_the_door_variants_replace_the_example_handle():
    assert DOOR_HANDLE.search(DOOR), "examples/objects/door.xml changed: update DOOR_HANDLE"


@pytest.mark.parametrize("name", list(HANDLES))
def test_grasp_of_every_handle_shape_matches_its_site(handle_views, name):
    frame, T_true = handle_views[name]
    grasp = handle_grasp(frame, segment_click(frame, *_click(frame, T_true[:3, 3])))
    z_deg, x_deg, centre_m = _errors(grasp, T_true)
    shape = HANDLES[name][1]
    assert grasp.shape == shape
    assert z_deg < 1.0, z_deg
    assert x_deg < 3.0, x_deg
    assert centre_m < (0.01 if shape == "bar" else 0.015), centre_m


def test_a_thick_bar_reads_wider_and_standing_further_out_than_a_thin_one(handle_views):
    thin = handle_views["thin bar (12 mm)"]
    thick = handle_views["thick bar (40 mm)"]
    g_thin = handle_grasp(thin[0], segment_click(thin[0], *_click(thin[0], thin[1][:3, 3])))
    g_thick = handle_grasp(thick[0], segment_click(thick[0], *_click(thick[0], thick[1][:3, 3])))
    assert g_thin.width_m < 0.016 < 0.032 < g_thick.width_m
    assert g_thick.standoff_m > g_thin.standoff_m + 0.015


def test_a_click_on_a_flat_part_of_the_panel_far_from_the_handle_is_refused(default_view):
    world, frame = default_view
    T = world.handle_pose_world("front_c")  # the drawer: its face is wide and its bar horizontal
    click = _click(frame, T[:3, 3] - 0.2 * T[:3, 1])
    part = segment_click(frame, *click)
    with pytest.raises(PerceptionError, match="no handle stands off the part within 8 cm"):
        handle_grasp(frame, part, HandleGraspConfig(search_radius_m=0.08))


def _floor_pixel(frame) -> tuple[int, int]:
    """A pixel that sees the floor (no body, world height 0), as far from the image's centre row as any."""
    points_cam = organized_points_cam(frame.depth_m, frame.K)
    z_world = points_cam @ np.asarray(frame.T_world_cam)[2, :3] + np.asarray(frame.T_world_cam)[2, 3]
    v, u = np.nonzero((frame.segmentation == -1) & (np.abs(np.nan_to_num(z_world, nan=9.0)) < 0.005))
    assert len(u), "the default view shows no floor"
    i = int(np.argmax(v))
    return int(u[i]), int(v[i])


def test_a_click_on_the_floor_or_the_sky_is_refused_before_a_grasp_is_sought(default_view):
    _, frame = default_view
    with pytest.raises(PerceptionError, match="the floor"):
        segment_click(frame, *_floor_pixel(frame))
    with pytest.raises(PerceptionError, match="no valid depth"):
        segment_click(frame, 2, 2)  # above the floor's far edge


@pytest.mark.parametrize("field, value, message", [
    ("search_radius_m", 0.0, "search_radius_m must be a positive number"),
    ("min_standoff_m", float("nan"), "min_standoff_m must be a positive number"),
    ("max_standoff_m", 0.005, "max_standoff_m .* must exceed min_standoff_m"),
    ("bar_elongation", 0.5, "bar_elongation must be at least 1"),
])
def test_bad_config_is_refused_with_what_was_wrong(field, value, message):
    with pytest.raises(InputError, match=message):
        HandleGraspConfig(**{field: value})


# --- in the closed loop -----------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("prior", ["network", "none"])
def test_a_trial_that_grasps_where_the_view_says_opens_the_door(prior):
    """``--grasp view``: the gripper goes where handle_grasp puts the handle, not to the site; without the
    network prior the robot takes the camera step for the grasp alone."""
    from screwgraph.trials.open_trial import run_trial

    result = run_trial(TrialConfig(front="front_a", prior=prior, grasp="view"))
    assert result.success, (result.failure, result.notes)
    assert (result.vision is not None) == (prior == "network")
    assert [e for _, e in result.events][:3] == ["vision: turn out of the camera's view", "vision: capture",
                                                 "vision: turn back home"]
    grasp = result.grasp
    assert grasp["source"] == "view" and grasp["shape"] == "bar"
    assert grasp["normal_error_deg"] < 1.0 and grasp["axis_error_deg"] < 3.0 and grasp["centre_error_m"] < 0.01
    assert "grasp from the view: a bar" in result.summary()


def test_a_grasp_source_must_be_known_and_a_click_needs_a_camera_step():
    with pytest.raises(InputError, match="unknown grasp source 'hand'; use one of site, view"):
        TrialConfig(prior="network", grasp="hand")
    with pytest.raises(InputError, match="needs prior 'network' or grasp 'view'"):
        TrialConfig(prior="none", click_uv=(300, 200))
    TrialConfig(prior="none", grasp="view", click_uv=(300, 200))  # a click for the grasp alone


def test_open_with_grasp_view_and_a_click_on_the_sky_says_so_in_one_line_and_exits_2(capsys):
    from screwgraph.cli import main

    assert main(["open", "--prior", "none", "--grasp", "view", "--click", "2,2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("screwgraph: error: ") and "no valid depth" in err[0]
