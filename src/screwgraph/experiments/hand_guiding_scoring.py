"""Scoring the hand-guiding experiment: every method on one trajectory, and their aggregate over trials.

The study's windows and pose counts (as in the paper's Fig. 5) are here too, so that the synthetic and the
real study (:mod:`~screwgraph.experiments.hand_guiding_synthetic`, ``_real``) share them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from screwgraph import metrics
from screwgraph.errors import ScrewgraphError
from screwgraph.estimation.batch_estimator import (
    estimate_articulation,
    estimate_from_fits,
    farthest_from_first,
    fit_models,
)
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
#: The default rule with the noise as the profile gives it (the default until issue 12), scored only on request
#: (``--given-noise``): it costs a third more time.
GIVEN_NOISE_METHOD = "screwgraph-given-noise"
#: The screwgraph rows: the type rule, and whether the noise is read from the data (the default) or taken as the
#: profile gives it (``EstimatorConfig.noise_scale``; the default until issue 12).
SCREWGRAPH_METHODS = {"screwgraph": ("evidence", "estimated"), "screwgraph-given-noise": ("evidence", "given"),
                      "screwgraph-bic": ("bic", "estimated"), "screwgraph-paper": ("paper", "estimated")}


@dataclass(frozen=True)
class Score:
    """One method on one trajectory; ``joint_type`` is None where the method could not run."""

    tangent_similarity: float
    joint_type: JointType | None


def run_methods(trajectory: Trajectory, noise: MeasurementNoise, truth_motion, theta_max: float,
                methods: tuple[str, ...] = METHODS) -> dict[str, Score]:
    """Every method on one trajectory; a method that cannot run on it scores NaN (and type None)."""
    out, shared = {}, {}
    for method in methods:
        try:
            twist, jtype = _run_method(method, trajectory, noise, shared)
            ts = metrics.tangent_similarity(twist, truth_motion.grasp_position, truth_motion.grasp_velocity, theta_max)
            out[method] = Score(ts, jtype)
        except (ScrewgraphError, ValueError):
            out[method] = Score(float("nan"), None)
    return out


def score_all(jobs: list[tuple], pool=None, methods: tuple[str, ...] = METHODS) -> list[dict[str, Score]]:
    """``run_methods(*job, methods)`` for every job ``(trajectory, noise, truth_motion, theta_max)``, in order; on
    ``pool`` (a ``concurrent.futures`` executor) when given. The jobs are made before, so the random draws
    and the results do not depend on the number of workers."""
    jobs = [(*job, methods) for job in jobs]
    if pool is None:
        return [run_methods(*job) for job in jobs]
    return list(pool.map(_run_job, jobs, chunksize=max(1, len(jobs) // 8)))


def _run_job(job: tuple) -> dict[str, Score]:
    return run_methods(*job)


def _run_method(method: str, trajectory: Trajectory, noise: MeasurementNoise, shared: dict | None = None,
                ) -> tuple[np.ndarray, JointType]:
    """One method's twist and type. ``shared`` keeps the revolute/prismatic fits (per noise scale) between the
    ``evidence`` and ``bic`` rules of one trajectory: they choose among the same fits (``fit_models``)."""
    if method in SCREWGRAPH_METHODS:
        rule, noise_scale = SCREWGRAPH_METHODS[method]
        config = EstimatorConfig(noise=noise, type_rule=rule, noise_scale=noise_scale)
        if rule == "paper" or shared is None:
            est = estimate_articulation(trajectory, config)
        else:
            if noise_scale not in shared:
                shared[noise_scale] = fit_models(trajectory, config)[0]
            est = estimate_from_fits(shared[noise_scale], trajectory.positions_world[0], rule, config=config,
                                     has_orientation=trajectory.has_orientation,
                                     far_index=farthest_from_first(trajectory))
        return est.twist_world, est.joint_type
    if method == "two-pose":
        b = two_pose_estimate(trajectory)
    else:
        b = sturm_estimate(trajectory, noise.sigma_position_m)
    return np.asarray(b.twist_world), b.joint_type


def aggregate_scores(scores: list[dict[str, Score]], true_type: JointType) -> dict:
    agg = {}
    for method in (scores[0] if scores else METHODS):
        ts = np.array([s[method].tangent_similarity for s in scores])
        ok = np.isfinite(ts)
        agg[method] = {
            "mean": float(np.mean(ts[ok])) if ok.any() else None,
            "std": float(np.std(ts[ok])) if ok.any() else None,
            "type_accuracy": float(np.mean([s[method].joint_type == true_type for s in scores])),
            "n": int(ok.sum()),
        }
    return agg
