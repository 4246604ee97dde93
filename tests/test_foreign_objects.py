"""Other projects' articulated objects, as their files are, opened given only a point on the handle.

The objects and where they come from: :mod:`screwgraph.world.registry_objects`. Each test skips, naming the package,
when that package is not installed.
"""

from __future__ import annotations

import numpy as np
import pytest

from foreign_objects import FOREIGN_OBJECTS, foreign_object_file
from screwgraph.trials.open_trial import run_trial
from screwgraph.trials.trial_config import TrialConfig
from screwgraph.world.handle_point import locate_handle

IDS = [obj.id for obj in FOREIGN_OBJECTS]


@pytest.mark.parametrize("obj", FOREIGN_OBJECTS, ids=IDS)
def test_the_point_finds_the_part_and_joint_the_authors_named(obj, tmp_path):
    path = foreign_object_file(obj, tmp_path)
    (kind, value), = obj.handle.items()
    mark = locate_handle(path, **{"site" if kind == "handle_site" else "point": value})
    assert mark.joint_name == obj.joint
    assert abs(mark.normal_obj[2]) < 0.1  # these fronts all face sideways
    assert mark.handle_shape == "bar"


@pytest.mark.slow
@pytest.mark.parametrize("prior", ["none", "network"])
@pytest.mark.parametrize("obj", FOREIGN_OBJECTS, ids=IDS)
def test_it_opens_from_the_point_alone(obj, prior, tmp_path):
    result = run_trial(TrialConfig(object_file=foreign_object_file(obj, tmp_path), prior=prior, **obj.handle))
    assert result.success, (result.failure, result.events[-3:])
    assert result.joint_type_true == obj.joint_type and result.joint_type_est == obj.joint_type
    assert result.limit_violations == 0 and result.velocity_violations == 0 and not result.slipped
    assert result.grasp["source"] == "view" and result.grasp["centre_error_m"] < 0.07
    if prior == "network":
        assert result.vision is not None and result.vision.get("failure") is None, result.vision
    assert np.isfinite(result.tangent_similarity) and result.tangent_similarity > 0.95


# --- the campaign's views, where the click is on a bar at the part's edge ----------------------------------

#: Two campaign placements (seed 5, trials 31 and 47) whose grasp failed before: a slide cabinet standing on
#: the floor, its bar at the door's outer edge with the floor behind it (the seed plane was the floor's), and
#: a window whose bar is on the sash's stile while the mask holds only the pane beside it.
CAMPAIGN_VIEWS = {
    "slide cabinet on the floor": {
        "seed": 5, "index": 31, "prior": "network", "grasp": "view", "source": "foreign",
        "object": "gymnasium_robotics:slidecabinet:slide_site", "kind": "foreign prismatic",
        "handle_height_m": 0.3225, "distance_m": 1.7723, "lateral_m": -0.6120, "yaw_jitter_deg": 5.3053},
    "window on its table": {
        "seed": 5, "index": 47, "prior": "network", "grasp": "view", "source": "foreign",
        "object": "metaworld:window_horiz", "kind": "foreign prismatic",
        "handle_height_m": 0.8952, "distance_m": 1.6710, "lateral_m": -0.0057, "yaw_jitter_deg": -0.9074},
}


@pytest.mark.parametrize("name", list(CAMPAIGN_VIEWS))
def test_a_click_on_a_bar_at_the_parts_edge_masks_the_part_and_grasps_the_bar(name, tmp_path):
    from screwgraph.experiments.campaign_trials import campaign_object
    from screwgraph.perception.click_segmentation import segment_click
    from screwgraph.perception.handle_grasp import handle_grasp
    from screwgraph.trials.network_prior import capture_view
    from screwgraph.trials.trial_scene import trial_scene
    from screwgraph.world.sim_world import SimWorld

    spec = CAMPAIGN_VIEWS[name]
    obj = next(o for o in FOREIGN_OBJECTS if o.id == spec["object"])
    foreign_object_file(obj, tmp_path)  # skips, naming the package, when it is absent
    config = TrialConfig(prior="network", base="mobile", grasp="view", **campaign_object(spec, tmp_path))
    scene, fronts, _ = trial_scene(config)
    with SimWorld(scene, object_fronts=fronts) as world:
        T_site = world.handle_pose_world(config.front_name)
        try:
            step = capture_view(world, T_site, config)
        except Exception as error:  # no OpenGL on this machine
            pytest.skip(f"offscreen rendering unavailable: {error}")
        part = segment_click(step.frame, *step.click_uv)
        seen = step.frame.segmentation[part.mask]
        floor_share = float(np.mean(seen == -1))
        assert floor_share < 0.05, f"{100 * floor_share:.0f} % of the mask is the floor"
        grasp = handle_grasp(step.frame, part)
    assert grasp.shape == "bar"
    assert np.degrees(np.arccos(min(1.0, abs(grasp.T_world_handle[:3, 0] @ T_site[:3, 0])))) < 5.0
    normal_error = np.degrees(np.arccos(min(1.0, grasp.face_normal_world @ T_site[:3, 2])))
    assert normal_error < 5.0, normal_error
    assert np.linalg.norm(grasp.T_world_handle[:3, 3] - T_site[:3, 3]) < 0.03
