"""The hand-guiding study on synthetic doors and drawers, under both noise profiles."""

from __future__ import annotations

import numpy as np

from screwgraph.experiments import hand_guiding_scoring as scoring
from screwgraph.noise_profile import NOISE_PROFILES
from screwgraph.screw import JointType
from screwgraph.synthetic import JointTruth, measure, sample_door, sample_drawer


def synthetic_study(trials: int, seed: int, progress=None, pool=None, methods=scoring.METHODS) -> dict:
    """Both studies for doors and drawers under both noise profiles (scored on ``pool`` if given)."""
    results = {}
    for profile, noise in NOISE_PROFILES.items():
        for kind in ("door", "drawer"):
            rng = np.random.default_rng([seed, len(profile), kind == "door"])
            truths = [sample_door(rng) if kind == "door" else sample_drawer(rng) for _ in range(trials)]
            theta_max = scoring.DOOR_RANGE_RAD if kind == "door" else scoring.DRAWER_RANGE_M
            cell = {"window": {}, "n": {}}
            for window_deg in scoring.WINDOWS_DEG:
                span = np.deg2rad(window_deg) * (1.0 if kind == "door" else scoring.REFERENCE_RADIUS_M)
                cell["window"][str(window_deg)] = _study_point(
                    truths, np.linspace(0.0, span, scoring.WINDOW_MEASUREMENTS), noise, rng, theta_max, kind, pool,
                    methods)
                _tick(progress, f"{profile} {kind} window {window_deg} deg")
            for n in scoring.N_STUDY:
                cell["n"][str(n)] = _study_point(truths, np.linspace(0.0, theta_max, n), noise, rng, theta_max, kind, pool,
                                                 methods)
                _tick(progress, f"{profile} {kind} N={n}")
            results.setdefault(profile, {})[kind] = cell
    return results


def _study_point(truths: list[JointTruth], thetas, noise, rng, theta_max, kind, pool=None,
                 methods=scoring.METHODS) -> dict:
    jobs = [(measure(t, thetas, noise, rng), noise, t, theta_max) for t in truths]
    scores = scoring.score_all(jobs, pool, methods)
    return scoring.aggregate_scores(scores, JointType.REVOLUTE if kind == "door" else JointType.PRISMATIC)


def _tick(progress, message: str) -> None:
    if progress is not None:
        progress(message)
