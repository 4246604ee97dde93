"""The hand-guiding experiment's scoring (``experiments.hand_guiding_scoring``)."""

from __future__ import annotations

import numpy as np
import pytest

from screwgraph.estimation.batch_estimator import estimate_articulation
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.experiments.hand_guiding_scoring import GIVEN_NOISE_METHOD, METHODS, SCREWGRAPH_METHODS, run_methods
from screwgraph.metrics import tangent_similarity
from screwgraph.noise_profile import NOISE_PROFILES
from screwgraph.synthetic import measure, sample_door, sample_drawer


@pytest.mark.parametrize("kind", ["door", "drawer"])
def test_the_evidence_and_bic_rules_scored_from_shared_fits_are_those_of_their_own_estimates(kind):
    """``run_methods`` fits revolute and prismatic once for both rules; each rule's score must be what its own
    ``estimate_articulation`` gives."""
    rng = np.random.default_rng(11)
    noise = NOISE_PROFILES["noisy"]
    truth = sample_door(rng) if kind == "door" else sample_drawer(rng)
    span, theta_max = (np.deg2rad(2.0), np.pi / 2) if kind == "door" else (0.02, 0.4)
    trajectory = measure(truth, np.linspace(0.0, span, 10), noise, rng)
    methods = METHODS + (GIVEN_NOISE_METHOD,)
    scores = run_methods(trajectory, noise, truth, theta_max, methods)
    assert set(scores) == set(methods)
    for method, (rule, noise_scale) in SCREWGRAPH_METHODS.items():
        own = estimate_articulation(trajectory, EstimatorConfig(noise=noise, type_rule=rule, noise_scale=noise_scale))
        expected = tangent_similarity(own.twist_world, truth.grasp_position, truth.grasp_velocity, theta_max)
        assert scores[method].joint_type is own.joint_type
        assert scores[method].tangent_similarity == pytest.approx(expected, abs=1e-9)
