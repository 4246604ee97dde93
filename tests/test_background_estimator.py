"""The online estimator in a worker process (``estimation.background_estimator``)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from screwgraph.errors import InputError
from screwgraph.estimation.background_estimator import BackgroundEstimator
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.estimation.online_estimator import OnlineArticulationEstimator, OnlineConfig
from screwgraph.noise_profile import noise_profile
from screwgraph.screw import JointType
from screwgraph.synthetic import noisy_pose, sample_door, sample_drawer

NOISY = noise_profile("noisy")
CONFIG = OnlineConfig(estimator=EstimatorConfig(noise=NOISY))


def _poses(kind: str, seed: int, n: int):
    rng = np.random.default_rng(seed)
    truth = sample_door(rng) if kind == "door" else sample_drawer(rng)
    span = np.pi / 3 if kind == "door" else 0.3
    return [noisy_pose(truth.grasp_pose(theta), NOISY, rng) for theta in np.linspace(0.0, span, n)]


@pytest.mark.parametrize("kind", ["door", "drawer"])
def test_the_worker_reaches_the_in_process_estimate(kind):
    """Same measurements, same estimator: after ``wait`` the worker's twist is the in-process one."""
    poses = _poses(kind, 2, 150)
    reference = OnlineArticulationEstimator(CONFIG)
    with BackgroundEstimator(CONFIG) as background:
        selected = [background.add_pose(p, t=float(k)) for k, p in enumerate(poses)]
        for p in poses:
            reference.add_pose(p)
        final = background.wait()
        assert background.lag == 0 and background.n_measurements == reference.n_measurements == sum(selected)
        expected = JointType.REVOLUTE if kind == "door" else JointType.PRISMATIC
        assert final.joint_type is expected and background.joint_type() is expected
        np.testing.assert_allclose(final.twist_world, reference.estimate(covariance=False).twist_world, atol=1e-9)
        np.testing.assert_allclose(background.twist_world(), reference.twist_world(), atol=1e-9)
        assert background.estimate(covariance=True).covariance_world is not None
        assert background.estimate() is not None


def test_nothing_is_published_before_three_measurements():
    with BackgroundEstimator(CONFIG) as background:
        for p in _poses("door", 3, 60)[:2]:
            background.add_pose(p)
        assert background.wait() is None
        assert background.twist_world() is None and background.joint_type() is None


def test_a_batch_re_solve_in_the_worker_answers_and_its_errors_reach_the_caller():
    with BackgroundEstimator(CONFIG) as background:
        background.add_pose(_poses("door", 4, 60)[0])
        with pytest.raises(InputError, match="at least 3 selected measurements"):
            background.solve_batch()
        for p in _poses("door", 4, 60)[1:]:
            background.add_pose(p)
        assert background.solve_batch().joint_type is JointType.REVOLUTE


def test_bad_input_is_refused_in_the_caller():
    with BackgroundEstimator(CONFIG) as background:
        bad = gtsam.Pose3(gtsam.Rot3(), np.array([np.nan, 0.0, 0.0]))
        with pytest.raises(InputError, match="non-finite pose"):
            background.add_pose(bad)
        with pytest.raises(InputError, match="call add_pose"):
            background.add_position([0.0, 0.0, 0.0])
    with BackgroundEstimator(CONFIG, position_only=True) as background:
        with pytest.raises(InputError, match="positions only"):
            background.add_pose(gtsam.Pose3())
        assert background.add_position([0.0, 0.0, 0.0])


def test_a_measurement_from_elsewhere_needs_a_unit_quaternion():
    estimator = OnlineArticulationEstimator(CONFIG)
    with pytest.raises(InputError, match="unit quaternion"):
        estimator.add_measurement([0.0, 0.0, 0.0], None, (0.0, 0.0, 0.0, 2.0))
    with pytest.raises(InputError, match="exactly when"):
        estimator.add_measurement([0.0, 0.0, 0.0])


def test_close_stops_the_worker():
    background = BackgroundEstimator(CONFIG)
    background.close()
    assert not background._process.is_alive()
    with pytest.raises(Exception, match="has stopped"):
        background.add_pose(gtsam.Pose3())
