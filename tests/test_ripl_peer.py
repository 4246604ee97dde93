"""ripl-articulation (the paper's authors' estimator) as a peer on the same poses (``benchmarks.ripl_peer``).

ripl pins numpy <= 1.26.4, so it runs in its own interpreter: ``.ci/run`` builds one and sets
``SCREWGRAPH_RIPL_PYTHON``; without it the comparison is skipped with that reason.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from screwgraph.benchmarks.ripl_peer import ENVIRONMENT_VARIABLE, ripl_python, run_ripl
from screwgraph.errors import InputError
from screwgraph.estimation.batch_estimator import estimate_articulation
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.metrics import tangent_similarity
from screwgraph.noise_profile import NOISE_PROFILES
from screwgraph.screw import JointType, paper_joint_type
from screwgraph.synthetic import measure, sample_door, sample_drawer

RIPL = os.environ.get(ENVIRONMENT_VARIABLE)
needs_ripl = pytest.mark.skipif(not RIPL, reason=f"{ENVIRONMENT_VARIABLE} is not set: no interpreter with "
                                                 "ripl-articulation (.ci/run builds one)")


def test_a_missing_ripl_interpreter_is_named(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        ripl_python(str(tmp_path / "no-python"))


def test_no_flag_and_no_environment_means_no_peer(monkeypatch):
    monkeypatch.delenv(ENVIRONMENT_VARIABLE, raising=False)
    assert ripl_python(None) is None


@needs_ripl
@pytest.mark.parametrize("kind", ["door", "drawer"])
def test_ripl_and_screwgraph_on_the_same_poses(kind):
    """On a noisy door (20 deg) or drawer (10 cm) of 10 poses screwgraph types the joint and its similarity is
    at least ripl's less 0.01. (ripl's type is not asserted: on this drawer its screw has |omega| / |xi| of
    about 0.4, which the paper's rule calls revolute.)"""
    rng = np.random.default_rng(3)
    truth = sample_door(rng) if kind == "door" else sample_drawer(rng)
    span = np.deg2rad(20.0) if kind == "door" else 0.10
    noise = NOISE_PROFILES["noisy"]
    trajectory = measure(truth, np.linspace(0.0, span, 10), noise, rng)
    (answer,) = run_ripl(ripl_python(None), [trajectory])
    ours = estimate_articulation(trajectory, EstimatorConfig(noise=noise))
    expected = JointType.REVOLUTE if kind == "door" else JointType.PRISMATIC
    similarity = {name: tangent_similarity(xi, truth.grasp_position, truth.grasp_velocity, span)
                  for name, xi in (("ripl", answer["twist_world"]), ("screwgraph", ours.twist_world))}
    assert ours.joint_type is expected, ours.joint_type
    assert similarity["screwgraph"] > 0.95 and similarity["screwgraph"] >= similarity["ripl"] - 0.01, (
        similarity, paper_joint_type(answer["twist_world"]))
    assert answer["cpu_ms"] > 0.0
