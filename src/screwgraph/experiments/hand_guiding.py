"""The paper's hand-guiding experiment (Sec. V-B), on synthetic and real recorded trajectories.

Usage:
    screwgraph experiment hand-guiding --trials 50 --out results/hand-guiding

Two studies, as in the paper's Fig. 5: (1) fixed windows -- the first 0.5, 1, 2, 5, 10 degrees of a
door (drawers: the same arc length as a 0.45 m door), ``WINDOW_MEASUREMENTS`` evenly spaced poses;
(2) N = 2 .. 20 poses evenly spaced over the whole range (doors 90 degrees, drawers 0.40 m). Score:
tangent similarity over the path to 90 degrees / 0.40 m, and joint-type accuracy. Methods: this
estimator with its default type rule (curvature evidence), with BIC model selection and with the
paper's ``|omega| < 0.01`` rule, the two-pose
shortcut ``Log(T_0^-1 T_last)`` and a Sturm-style circle/line fit. Writes ``results.json``,
``results.md`` and one PNG per noise profile into ``--out``.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from screwgraph import metrics
from screwgraph.estimation.two_pose_shortcut import two_pose_estimate
from screwgraph.experiments.baselines import sturm_estimate
from screwgraph.errors import ScrewgraphError
from screwgraph.estimation.batch_estimator import EstimatorConfig, estimate_articulation
from screwgraph.noise_profile import NOISE_PROFILES, MeasurementNoise
from screwgraph.synthetic import JointTruth, measure, sample_door, sample_drawer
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
    tangent_similarity: float
    joint_type: str


def run_methods(trajectory: Trajectory, noise: MeasurementNoise, truth_motion, theta_max: float) -> dict[str, Score]:
    """Every method on one trajectory; a method that cannot run on it scores NaN (and type 'none')."""
    out = {}
    for method in METHODS:
        try:
            twist, jtype = _run_method(method, trajectory, noise)
            ts = metrics.tangent_similarity(twist, truth_motion.grasp_position, truth_motion.grasp_velocity, theta_max)
            out[method] = Score(ts, jtype)
        except (ScrewgraphError, ValueError):
            out[method] = Score(float("nan"), "none")
    return out


def _run_method(method: str, trajectory: Trajectory, noise: MeasurementNoise) -> tuple[np.ndarray, str]:
    if method.startswith("screwgraph"):
        rule = {"screwgraph": "evidence", "screwgraph-bic": "bic", "screwgraph-paper": "paper"}[method]
        est = estimate_articulation(trajectory, EstimatorConfig(noise=noise, type_rule=rule))
        return est.twist_world, est.joint_type.value
    if method == "two-pose":
        b = two_pose_estimate(trajectory)
    else:
        b = sturm_estimate(trajectory, noise.sigma_position_m)
    return np.asarray(b.twist_world), b.joint_type


def _aggregate(scores: list[dict[str, Score]], true_type: str) -> dict:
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


def synthetic_study(trials: int, seed: int, progress=None) -> dict:
    """Both studies for doors and drawers under both noise profiles."""
    results = {}
    for profile, noise in NOISE_PROFILES.items():
        for kind in ("door", "drawer"):
            rng = np.random.default_rng([seed, len(profile), kind == "door"])
            truths = [sample_door(rng) if kind == "door" else sample_drawer(rng) for _ in range(trials)]
            theta_max = DOOR_RANGE_RAD if kind == "door" else DRAWER_RANGE_M
            cell = {"window": {}, "n": {}}
            for window_deg in WINDOWS_DEG:
                span = np.deg2rad(window_deg) * (1.0 if kind == "door" else REFERENCE_RADIUS_M)
                cell["window"][str(window_deg)] = _study_point(
                    truths, np.linspace(0.0, span, WINDOW_MEASUREMENTS), noise, rng, theta_max, kind)
                _tick(progress, f"{profile} {kind} window {window_deg} deg")
            for n in N_STUDY:
                cell["n"][str(n)] = _study_point(truths, np.linspace(0.0, theta_max, n), noise, rng, theta_max, kind)
                _tick(progress, f"{profile} {kind} N={n}")
            results.setdefault(profile, {})[kind] = cell
    return results


def _study_point(truths: list[JointTruth], thetas, noise, rng, theta_max, kind) -> dict:
    scores = [run_methods(measure(t, thetas, noise, rng), noise, t, theta_max) for t in truths]
    return _aggregate(scores, "revolute" if kind == "door" else "prismatic")


def _tick(progress, message: str) -> None:
    if progress is not None:
        progress(message)


def run_from_args(args) -> int:
    from screwgraph.experiments import hand_guiding_real, hand_guiding_report

    if args.trials < 1:
        raise ScrewgraphError(f"--trials must be at least 1; got {args.trials}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    progress = lambda msg: print(f"[{time.perf_counter() - start:7.1f} s] {msg}", file=sys.stderr, flush=True)  # noqa: E731
    results = {"config": {"trials": args.trials, "seed": args.seed, "windows_deg": list(WINDOWS_DEG),
                          "window_measurements": WINDOW_MEASUREMENTS, "n_study": list(N_STUDY)},
               "synthetic": synthetic_study(args.trials, args.seed, progress)}
    if not args.no_real:
        results["real"] = hand_guiding_real.real_study(args.real_dir, progress)
    results["wall_time_s"] = time.perf_counter() - start
    (out / "results.json").write_text(json.dumps(results, indent=1))
    markdown = hand_guiding_report.markdown(results)
    (out / "results.md").write_text(markdown)
    for png in hand_guiding_report.plot(results, out):
        print(f"wrote {png}", file=sys.stderr)
    print(markdown)
    print(f"wrote {out / 'results.json'} and {out / 'results.md'}", file=sys.stderr)
    return 0
