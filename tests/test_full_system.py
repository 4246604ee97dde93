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


@pytest.mark.parametrize("argv,message", [
    (["--trials", "0"], "--trials must be at least 1"),
    (["--kinds", "left,window"], "unknown front kind"),
])
def test_full_system_bad_arguments_exit_2_with_one_line(capsys, argv, message):
    assert main(["experiment", "full-system", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
