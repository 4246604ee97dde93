"""The vision experiment and benchmark: metrics with known answers, an end-to-end run on a few views, the
benchmark on one repeat, and the command line's answers to bad arguments."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from screwgraph.cli import main
from screwgraph.errors import InputError
from screwgraph.experiments.vision_metrics import (
    balanced_accuracy,
    flow_score,
    pooled_rmse,
    score_prior,
    true_twist,
    wilson_interval,
)
from screwgraph.flow_training.flow_dataset import KIND_NAMES


def _rot_x(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


# --- metrics --------------------------------------------------------------------------------------------


def test_score_of_a_hinge_tilted_by_10_deg_and_moved_by_5_cm():
    """True hinge: the z axis through the origin; grasp 0.4 m along x (a door's handle). The prior's axis
    is tilted by 10 deg about x and passes 5 cm from the true one, on the same side of the grasp point."""
    s_true, q_true = np.array([0.0, 0.0, 1.0]), np.zeros(3)
    grasp = np.array([0.4, 0.0, 0.0])
    s_pred, q_pred = _rot_x(10.0) @ s_true, np.array([0.05, 0.0, 0.0])
    score = score_prior(true_twist(s_pred, q_pred), True, s_true, q_true, grasp)
    assert score.type_right and score.joint_right and score.hinge_side_right and score.opens_right_way
    assert score.axis_error_deg == pytest.approx(10.0, abs=1e-9)
    # Nearest points to the grasp: (0, 0, 0) on the truth; on the tilted line through (0.05, 0, 0), the
    # grasp's projection is (0.05, 0, 0) itself (the grasp offset is along x, normal to both lines).
    assert score.axis_offset_m == pytest.approx(0.05, abs=1e-9)
    # Twice the scale and the opposite sign of the twist: the same line, but the grasp moves the other way.
    flipped = score_prior(-2.0 * true_twist(s_pred, q_pred), True, s_true, q_true, grasp)
    assert flipped.axis_error_deg == pytest.approx(10.0) and not flipped.opens_right_way and not flipped.joint_right


def test_score_of_a_door_taken_for_one_hinged_on_the_other_side():
    """A left door (hinge at y = -0.2 m, handle at y = +0.15) taken for a right one (hinge at y = +0.2):
    the axis direction is right (0 deg) and the grasp point still moves outwards, but the hinge is on the
    wrong side of the grasp point, so the joint is wrong."""
    s_true, q_true = np.array([0.0, 0.0, -1.0]), np.array([0.0, -0.2, 0.0])
    grasp = np.array([0.0, 0.15, 0.0])
    s_pred, q_pred = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.2, 0.0])
    score = score_prior(true_twist(s_pred, q_pred), True, s_true, q_true, grasp)
    assert score.type_right and score.opens_right_way
    assert score.axis_error_deg == pytest.approx(0.0, abs=1e-9)
    assert score.hinge_side_right is False and not score.joint_right
    assert score.axis_offset_m == pytest.approx(0.4)


def test_score_of_prismatic_priors_and_of_a_wrong_type():
    d_true, grasp = np.array([1.0, 0.0, 0.0]), np.array([0.3, 0.1, 0.8])
    tilted = np.array([math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0])
    score = score_prior(true_twist(tilted, None), False, d_true, None, grasp)
    assert score.type_right and score.axis_error_deg == pytest.approx(30.0) and not score.joint_right
    assert math.isnan(score.axis_offset_m) and score.hinge_side_right is None
    small = np.array([math.cos(math.radians(5)), math.sin(math.radians(5)), 0.0])
    assert score_prior(true_twist(small, None), False, d_true, None, grasp).joint_right
    backwards = score_prior(true_twist(-d_true, None), False, d_true, None, grasp)
    assert backwards.axis_error_deg == pytest.approx(0.0) and not backwards.joint_right
    hinge_for_drawer = score_prior(true_twist(np.array([0.0, 0.0, 1.0]), np.zeros(3)), True, d_true, None, grasp)
    assert not hinge_for_drawer.type_right and not hinge_for_drawer.joint_right
    assert math.isnan(hinge_for_drawer.axis_error_deg)


def test_flow_score_on_the_moving_points_only():
    """Unit flow turned by 60 deg: cosine 0.5 and error length 1 (|a - b| = 2 sin 30 deg); points whose
    true flow is shorter than MOVING_FLOW_MIN (0.1) are left out."""
    target = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.0, 0.0]])
    a = math.radians(60)
    predicted = np.array([[math.cos(a), math.sin(a), 0.0], [-math.sin(a), math.cos(a), 0.0], [0.0, 1.0, 0.0],
                          [1.0, 0.0, 0.0]])
    score = flow_score(predicted, target)
    assert score.n_moving == 2
    assert score.cosine_mean == pytest.approx(0.5, abs=1e-6)
    assert pooled_rmse([score, score]) == pytest.approx(1.0)
    assert math.isnan(flow_score(predicted, np.zeros_like(target)).cosine_mean)
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        flow_score(predicted, target[:2])


def test_flow_score_agrees_with_the_training_metrics():
    from screwgraph.flow_training.train_flow import flow_metrics

    rng = np.random.default_rng(0)
    target = rng.normal(size=(3, 50, 3))
    target[:, :10] *= 0.01  # a few non-moving points
    predicted = target + rng.normal(scale=0.5, size=target.shape)
    reference = flow_metrics(predicted, target, np.zeros(3, dtype=int))
    scores = [flow_score(p, t) for p, t in zip(predicted, target)]
    assert np.mean([s.cosine_mean for s in scores]) == pytest.approx(reference.cosine_mean)
    assert pooled_rmse(scores) == pytest.approx(reference.rmse)


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert all(math.isnan(x) for x in wilson_interval(0, 0))
    with pytest.raises(InputError):
        wilson_interval(3, 2)


def test_balanced_accuracy_is_at_chance_for_a_rule_that_always_answers_the_same():
    """Always 'door': every door right, every slider wrong; 50 %, and the interval holds 0.5. A perfect
    rule on 20 + 20 views is far from chance."""
    accuracy, lo, hi = balanced_accuracy(30, 30, 0, 12)
    assert accuracy == pytest.approx(0.5) and lo < 0.5 < hi
    accuracy, lo, hi = balanced_accuracy(20, 20, 20, 20)
    assert accuracy == 1.0 and lo > 0.85
    accuracy, lo, hi = balanced_accuracy(15, 20, 5, 20)  # 75 % and 25 %: a coin with a bias
    assert accuracy == pytest.approx(0.5) and lo < 0.5 < hi
    assert all(math.isnan(x) for x in balanced_accuracy(3, 4, 0, 0))


# --- experiment and benchmark ---------------------------------------------------------------------------


def test_vision_experiment_runs_end_to_end_and_writes_its_files(tmp_path, capsys):
    """One view per kind (6 views, about 15 s): the files are written and every view is scored."""
    out = tmp_path / "vision"
    assert main(["experiment", "vision", "--views", "1", "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["n_views"] == 6 and len(results["records"]) == 6
    assert sorted(r["kind"] for r in results["records"]) == sorted(KIND_NAMES)
    assert results["better_method"] in ("linear", "two_plane")
    for record in results["records"]:
        assert record["group"] in ("visible", "ajar", "closed") and 0.0 <= record["mask_iou"] <= 1.0
        if record["failure"] is None:
            assert -1.0 <= record["flow"]["cosine_mean"] <= 1.0 or record["flow"]["n_moving"] == 0
            assert set(record["methods"]) == {"linear", "two_plane"}
    text = (out / "results.md").read_text()
    assert "## Closed look-alikes" in text and "## Targets (joint visible)" in text
    assert (out / "vision.png").stat().st_size > 10_000
    assert "## Flow network" in capsys.readouterr().out


def test_the_experiment_refuses_the_training_streams():
    from screwgraph.experiments.vision_experiment import check_unseen_seed

    for seed in (0, 10_000):
        with pytest.raises(InputError, match="trained or validated on"):
            check_unseen_seed(seed, {"seed": 0})
    check_unseen_seed(20_000, {"seed": 0})
    check_unseen_seed(0, {"seed": 5})


def test_bench_vision_times_every_front_of_the_default_scene(tmp_path, monkeypatch, capsys):
    import screwgraph.benchmarks.bench_sim

    monkeypatch.setattr(screwgraph.benchmarks.bench_sim, "pin_to_one_core", lambda: None)  # keep the test process free
    out = tmp_path / "bench.json"
    assert main(["bench", "vision", "--repeats", "1", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    assert [r["front"] for r in result["rows"]] == ["front_a", "front_b", "front_c", "front_d"]
    for row in result["rows"]:
        assert row["mask_iou"] > 0.75
        stages = sum(row[s]["median_ms"] for s in ("segment", "cloud", "network", "fit"))
        assert 0 < stages <= row["total"]["median_ms"] * 1.01
    assert "target total <= 100 ms" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["experiment", "vision", "--views", "-1"], "--views must be at least 1"),
    (["experiment", "vision", "--views", "0"], "--views must be at least 1"),
    (["experiment", "vision", "--visible-deg", "0"], "must be positive"),
    (["experiment", "vision", "--visible-cm", "-5"], "must be positive"),
    (["experiment", "vision", "--views", "1", "--seed", "0"], "trained or validated on"),
    (["bench", "vision", "--repeats", "0"], "--repeats must be at least 1"),
])
def test_bad_arguments_exit_2_with_one_line(argv, message, capsys, tmp_path):
    assert main(argv + ["--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and err.startswith("screwgraph: error:")
