"""Closed-loop trials: the iiwa grasps a handle and opens the front with the online estimator in the loop.

The slow tests run seeded trials on the default scene from the ``wrong`` prior (the paper's hardest
successful case: the network's wrong joint type), and require success with no joint beyond its range and
no joint faster than its datasheet speed; and sliding doors that the starting guess pulls orthogonally
to their motion (the paper's failure case), which open only after the controller explores. The fast
tests check the trial's inputs and the ground truth the trial scores against.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from screwgraph.control.opening_config import OpeningConfig
from screwgraph.errors import InputError
from screwgraph.screw import JointType, point_velocity
from screwgraph.trials.open_trial import run_trial
from screwgraph.trials.trial_config import TrialConfig
from screwgraph.trials.trial_result import TrialResult
from screwgraph.world.cabinet import FrontSpec
from screwgraph.world.scene import DEFAULT_SCENE, SceneDescription
from screwgraph.world.sim_world import SimWorld


@pytest.mark.slow
@pytest.mark.parametrize("front, kind", [("front_a", "left"), ("front_c", "drawer"), ("front_d", "top")])
def test_wrong_prior_trial_opens_the_front_within_joint_limits_and_speeds(front, kind):
    frames = []
    result = run_trial(TrialConfig(front=front, prior="wrong", seed=0), on_frame=lambda world, t: frames.append(t))
    assert result.front_kind == kind and result.prior_wrong
    assert result.success, (result.failure, result.opened, result.events)
    assert result.opened >= result.target
    assert result.limit_violations == 0 and result.velocity_violations == 0
    assert result.joint_type_est == result.joint_type_true
    assert result.tangent_similarity > 0.99
    assert not (result.slipped or result.grasp_lost)
    # on_frame at about 25 Hz of simulated time.
    assert len(frames) == pytest.approx(25 * result.sim_time_s, rel=0.05)
    json.dumps(result.to_json_dict())
    assert all(0.0 <= h["opened"] <= result.opened + 1e-9 for h in result.history)


def _slider_scene(front: str, slide_to: str) -> SceneDescription:
    """The default scene with ``front`` replaced by a sliding door of the same size (handle at its
    trailing edge)."""
    cabinet = DEFAULT_SCENE.cabinets[0]
    rows = tuple(tuple(FrontSpec(f.name, "slider", f.width_m, f.height_m, slide_to=slide_to) if f.name == front else f
                       for f in row) for row in cabinet.rows)
    return dataclasses.replace(DEFAULT_SCENE, cabinets=(dataclasses.replace(cabinet, rows=rows),))


# (front, slide_to, prior, seed): without exploration each fails with no_motion. The wrong prior's hinge
# at a panel edge and the no-prior pull-back both pull the handle out of the panel; the pull-back's
# sideways push (the arm's coupled Cartesian stiffness) opens some sliders (e.g. front_a sliding right)
# but pushes these against their closed stop.
SLIDERS_THE_GUESS_CANNOT_MOVE = [("front_a", "left", "none", 0), ("front_b", "right", "none", 0),
                                 ("front_a", "right", "wrong", 1), ("front_b", "left", "wrong", 0)]


@pytest.mark.slow
@pytest.mark.parametrize("front, slide_to, prior, seed", SLIDERS_THE_GUESS_CANNOT_MOVE)
def test_a_slider_the_guess_cannot_move_opens_after_compliant_exploration(front, slide_to, prior, seed):
    result = run_trial(TrialConfig(scene=_slider_scene(front, slide_to), front=front, prior=prior, seed=seed))
    assert result.front_kind == "slider"
    explored = [(t, e) for t, e in result.events if e.startswith("explore")]
    assert len(explored) == 2, result.events
    assert "no progress along the" in explored[0][1] and "the grasp moved" in explored[1][1]
    assert explored[1][0] - explored[0][0] < 4.0  # bounded: the release and at most two strokes here
    assert result.explorations == 1 and 0.0 < result.exploration_time_s <= explored[1][0] - explored[0][0] + 1e-9
    assert result.success, (result.failure, result.opened, result.events)
    assert result.limit_violations == 0 and result.velocity_violations == 0
    assert result.joint_type_est == "prismatic" and result.tangent_similarity > 0.99
    assert not (result.slipped or result.grasp_lost)


@pytest.mark.slow
def test_without_exploration_a_slider_pulled_out_of_its_plane_does_not_move():
    result = run_trial(TrialConfig(scene=_slider_scene("front_a", "left"), front="front_a", prior="wrong", seed=0,
                                   controller=OpeningConfig(explore=False)))
    assert result.failure == "no_motion" and result.opened < 0.005
    assert not any(e.startswith("explore") for _, e in result.events)
    assert result.explorations == 0 and result.exploration_time_s == 0.0


def test_trial_config_rejects_an_unknown_front_listing_the_valid_names():
    with pytest.raises(InputError, match="front_a, front_b, front_c, front_d"):
        TrialConfig(front="front_z")


def test_trial_config_rejects_an_unknown_prior_listing_the_sources():
    with pytest.raises(InputError, match="none, truth, wrong, noisy"):
        TrialConfig(prior="vision")


def test_trial_config_defaults_to_the_first_front():
    assert TrialConfig().front_name == DEFAULT_SCENE.front_names()[0]


def test_trial_result_json_is_plain_data():
    result = TrialResult(front="f", front_kind="left", success=False, opened=0.0, opened_final=0.0, target=1.0,
                         unit="rad", joint_type_true="revolute", truth_twist_world=[0.0] * 6, joint_type_est=None, tangent_similarity=float("nan"),
                         slipped=False, grasp_lost=False, limit_violations=0, velocity_violations=0,
                         max_speed_fraction=0.0, sim_time_s=1.0, wall_time_s=0.5, failure="no_motion", prior="none",
                         prior_type=None, prior_wrong=False, prior_description="", seed=0, n_measurements=0,
                         cpu_time_s=0.25, estimator_cpu_s=0.0, events=[(0.0, "approach")])
    data = json.loads(json.dumps(result.to_json_dict()))
    assert data["tangent_similarity"] is None and data["events"] == [[0.0, "approach"]]
    assert data["realtime_factor"] == 2.0 and data["cpu_realtime_factor"] == 4.0
    assert "FAILED (no_motion)" in result.summary()


@pytest.mark.parametrize("front", DEFAULT_SCENE.front_names())
def test_sim_world_truth_opens_the_front_and_starts_at_the_closed_handle(front):
    world = SimWorld()
    truth = world.front_truth(front)
    T_handle = world.handle_pose_world(front)
    np.testing.assert_allclose(truth.T_world_grasp0.matrix(), T_handle, atol=1e-9)
    # Opening moves the handle out of the panel, towards the robot.
    assert point_velocity(truth.twist_world, T_handle[:3, 3]) @ T_handle[:3, 2] > 0
    if truth.joint_type is JointType.REVOLUTE:
        assert 0.2 < truth.radius_m < 0.45
    assert world.front_opening(front) == 0.0
    check = world.grasp_check(front)
    assert check.pads_touching == (False, False) and check.tcp_to_handle_m > 0.1


def test_sim_world_rejects_an_unknown_front_listing_the_valid_names():
    with pytest.raises(InputError, match="front_a, front_b, front_c, front_d"):
        SimWorld().handle_pose_world("door")
