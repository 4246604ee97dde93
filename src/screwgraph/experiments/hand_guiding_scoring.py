"""Scoring the hand-guiding experiment: every method on one trajectory, and their aggregate over trials.

The study's windows and pose counts (as in the paper's Fig. 5) are here too, so that the synthetic and the
real study (:mod:`~screwgraph.experiments.hand_guiding_synthetic`, ``_real``) share them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from screwgraph import metrics
from screwgraph.errors import ScrewgraphError
from screwgraph.estimation.batch_estimator import estimate_articulation
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.estimation.two_pose_shortcut import two_pose_estimate
from screwgraph.experiments.baselines import sturm_estimate
from screwgraph.noise_profile import MeasurementNoise
from screwgraph.screw import JointType
from screwgraph.trajectory import Trajectory

WINDOWS_DEG = (0.5, 1.0, 2.0, 5.0, 10.0)
WINDOW_MEASUREMENTS = 10
N_STUDY = tuple(range(2, 21))
DOOR_RANGE_RAD = np.pi / 2
DRAWER_RANGE_M = 0.40
REFERENCE_RADIUS_M = 0.45
METHODS = ("screwgraph", "screwgraph-bic", "screwgraph-paper", "two-pose", "sturm")


@dataclass(frozen=True)
class Score:
    """One method on one trajectory; ``joint_type`` is None where the method could not run."""

    tangent_similarity: float
    joint_type: JointType | None


def run_methods(trajectory: Trajectory, noise: MeasurementNoise, truth_motion, theta_max: float) -> dict[str, Score]:
    """Every method on one trajectory; a method that cannot run on it scores NaN (and type None)."""
    out = {}
    for method in METHODS:
        try:
            twist, jtype = _run_method(method, trajectory, noise)
            ts = metrics.tangent_similarity(twist, truth_motion.grasp_position, truth_motion.grasp_velocity, theta_max)
            out[method] = Score(ts, jtype)
        except (ScrewgraphError, ValueError):
            out[method] = Score(float("nan"), None)
    return out


def _run_method(method: str, trajectory: Trajectory, noise: MeasurementNoise) -> tuple[np.ndarray, JointType]:
    if method.startswith("screwgraph"):
        rule = {"screwgraph": "evidence", "screwgraph-bic": "bic", "screwgraph-paper": "paper"}[method]
        est = estimate_articulation(trajectory, EstimatorConfig(noise=noise, type_rule=rule))
        return est.twist_world, est.joint_type
    if method == "two-pose":
        b = two_pose_estimate(trajectory)
    else:
        b = sturm_estimate(trajectory, noise.sigma_position_m)
    return np.asarray(b.twist_world), b.joint_type


def aggregate_scores(scores: list[dict[str, Score]], true_type: JointType) -> dict:
    agg = {}
    for method in METHODS:
        ts = np.array([s[method].tangent_similarity for s in scores])
        ok = np.isfinite(ts)
        agg[method] = {
            "mean": float(np.mean(ts[ok])) if ok.any() else None,
            "std": float(np.std(ts[ok])) if ok.any() else None,
            "type_accuracy": float(np.mean([s[method].joint_type == true_type for s in scores])),
            "n": int(ok.sum()),
        }
    return agg
