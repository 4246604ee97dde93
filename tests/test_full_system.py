"""Tests of the full-system experiment's trial scenes, summary and argument checks (the trials themselves
run in tests/test_closed_loop.py)."""

from __future__ import annotations

import numpy as np
import pytest

from screwgraph.cli import main
from screwgraph.errors import InputError
from screwgraph.experiments.full_system import (
    DEFAULT_KINDS,
    Y_JITTER_M,
    _handle_position_world,
    markdown_table,
    summarise,
    trial_scene,
)


@pytest.mark.parametrize("kind", DEFAULT_KINDS)
def test_trial_scene_has_the_target_kind_in_the_upper_row_among_look_alikes(kind):
    scene, front = trial_scene(np.random.default_rng([3, 1]), kind)
    (cabinet,) = scene.cabinets
    upper = [f.name for f in cabinet.rows[1]]
    target = next(f for f in cabinet.fronts if f.name == front)
    assert target.kind == kind and front in upper
    assert len({(f.width_m, f.height_m) for f in cabinet.fronts}) == 1  # all fronts the same size


def test_facing_placement_puts_the_robot_in_front_of_the_target():
    for i in range(3):
        scene, front = trial_scene(np.random.default_rng([5, i]), "left", placement="facing")
        assert abs(_handle_position_world(scene, front)[1]) <= Y_JITTER_M + 1e-6


def test_unknown_placement_raises_input_error():
    with pytest.raises(InputError, match="unknown placement"):
        trial_scene(np.random.default_rng(0), "left", placement="nowhere")


def test_summary_counts_successes_failures_and_wrong_priors():
    def record(kind, success, failure=None):
        return {"kind": kind, "success": success, "failure": failure, "prior_wrong": True, "joint_type_est": "revolute",
                "joint_type_true": "revolute", "tangent_similarity": None if not success else 1.0,
                "limit_violations": 0, "velocity_violations": 0, "sim_time_s": 10.0, "wall_time_s": 3.0}

    records = [record("left", True), record("left", False, "unreachable"), record("slider", False, "no_motion")]
    s = summarise(records)
    assert s["by_kind"]["left"] == {**s["by_kind"]["left"], "trials": 2, "successes": 1,
                                    "success_despite_wrong_prior": 1, "failures": {"unreachable": 1}}
    assert s["success_rate_doors_and_drawers"] == 0.5  # sliders are reported apart
    table = markdown_table({"prior": "wrong", "trials": 3, "seed": 0, "summary": s})
    assert "| left | 1/2 |" in table and "unreachable 1" in table


def test_the_outcome_picture_draws_one_bar_per_kind(tmp_path):
    from matplotlib import image

    from screwgraph.experiments.full_system_report import plot_outcomes

    def record(kind, success, failure=None):
        return {"kind": kind, "success": success, "failure": failure, "prior_wrong": True, "joint_type_est": "revolute",
                "joint_type_true": "revolute", "tangent_similarity": 1.0, "limit_violations": 0,
                "velocity_violations": 0, "sim_time_s": 10.0, "wall_time_s": 3.0}

    s = summarise([record("left", True), record("bottom", False, "unreachable"), record("slider", True)])
    path = plot_outcomes({"prior": "wrong", "seed": 0, "placement": "side", "summary": s}, tmp_path / "outcomes.png")
    picture = image.imread(path)
    assert picture.shape[0] > 150 and picture.shape[1] > 500
    # The success green and the unreachable orange are both drawn.
    rgb = (picture[..., :3] * 255).round().astype(int).reshape(-1, 3)
    colours = {tuple(c) for c in rgb}
    assert (0x2e, 0x8b, 0x57) in colours and (0xd9, 0x5f, 0x02) in colours


def test_network_priors_are_counted_wrong_only_when_measured_wrong_and_vision_failures_apart():
    def record(kind, success, prior_wrong, vision_failure=None):
        return {"kind": kind, "success": success, "failure": None if success else "stopped_short",
                "prior_wrong": prior_wrong, "joint_type_est": "revolute", "joint_type_true": "revolute",
                "tangent_similarity": 1.0, "limit_violations": 0, "velocity_violations": 0, "sim_time_s": 10.0,
                "wall_time_s": 3.0, "vision": {"failure": vision_failure}}

    records = [record("slider", True, True), record("slider", False, True), record("left", True, False),
               record("left", True, False, "no valid depth at the click")]
    s = summarise(records)
    assert (s["successes"], s["prior_wrong"], s["success_despite_wrong_prior"]) == (3, 2, 1)
    assert s["by_kind"]["left"]["vision_failed"] == 1 and s["by_kind"]["slider"]["vision_failed"] == 0
    table = markdown_table({"prior": "network", "trials": 4, "seed": 0, "summary": s})
    assert "| vision failed |" in table and "| slider | 1/2 | 2 | 1 |" in table
    assert "3/4 successes; in 1 of them the starting guess was of the wrong type (wrong in 2 of the 4 trials" in table
    assert "vision step failed, so no prior, in 1" in table
    assert "vision failed" not in markdown_table({"prior": "wrong", "trials": 4, "seed": 0, "summary": s})


@pytest.mark.parametrize("argv,message", [
    (["--trials", "0"], "--trials must be at least 1"),
    (["--kinds", "left,window"], "unknown front kind"),
])
def test_full_system_bad_arguments_exit_2_with_one_line(capsys, argv, message):
    assert main(["experiment", "full-system", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
