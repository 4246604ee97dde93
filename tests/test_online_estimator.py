"""Tests of the online (iSAM2) articulation estimator and its measurement selector.

Streams are synthetic and seeded with their own ``numpy.random.Generator``. Accuracy is the paper's
tangent similarity over a 90-degree door swing or a 0.40 m drawer stroke.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
import pytest

from screwgraph.errors import InputError
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.estimation.measurement_selection import MeasurementSelector
from screwgraph.estimation.online_estimator import (
    OnlineArticulationEstimator,
    OnlineConfig,
)
from screwgraph.metrics import tangent_similarity
from screwgraph.noise_profile import noise_profile
from screwgraph.screw import JointType, point_velocity
from screwgraph.synthetic import noisy_pose, sample_door, sample_drawer

NOISY = noise_profile("noisy")
DOOR_RANGE_RAD = np.deg2rad(90.0)
DRAWER_RANGE_M = 0.40


def _similarity(twist_world, truth) -> float:
    theta_max = DOOR_RANGE_RAD if truth.joint_type is JointType.REVOLUTE else DRAWER_RANGE_M
    return tangent_similarity(twist_world, truth.grasp_position, truth.grasp_velocity, theta_max)


def _truth(kind, rng):
    return sample_door(rng) if kind == "door" else sample_drawer(rng)


# --------------------------------------------------------------------------------------------
# Measurement selection
# --------------------------------------------------------------------------------------------


def _rot_deg(axis, deg) -> gtsam.Rot3:
    axis = np.asarray(axis, dtype=float)
    return gtsam.Rot3.Expmap(axis / np.linalg.norm(axis) * np.deg2rad(deg))


def test_selector_thresholds():
    sel = MeasurementSelector(0.002, np.deg2rad(0.5))
    R0 = _rot_deg([0.3, -0.2, 1.0], 40.0)
    p0 = np.array([0.5, -0.1, 0.9])

    assert sel.accept(p0, R0)  # the first pose is always taken
    small_step = p0 + np.array([1e-3, 0.0, 0.0])
    assert not sel.accept(small_step, R0.compose(_rot_deg([1, 0, 0], 0.1)))  # 1 mm, 0.1 deg
    assert sel.accept(p0 + np.array([0.0, 2.5e-3, 0.0]), R0)  # 2.5 mm from the last accepted
    p1 = p0 + np.array([0.0, 2.5e-3, 0.0])
    assert sel.accept(p1, R0.compose(_rot_deg([0, 1, 1], 0.6)))  # a pure 0.6-degree turn


def test_selector_measures_from_last_accepted_pose():
    sel = MeasurementSelector(0.002, np.deg2rad(0.5))
    R = gtsam.Rot3()
    assert sel.accept(np.zeros(3), R)
    assert not sel.accept(np.array([1.5e-3, 0, 0]), R)  # rejected poses do not become the reference
    assert sel.accept(np.array([3.0e-3, 0, 0]), R)  # 3 mm from the first, 1.5 mm from the rejected one
    assert not sel.accept(np.array([4.5e-3, 0, 0]), R)


def test_selector_position_only():
    sel = MeasurementSelector(0.002, np.deg2rad(0.5))
    assert sel.accept(np.zeros(3))
    assert not sel.accept(np.array([0.0, 0.0, 1.9e-3]))
    assert sel.accept(np.array([0.0, 0.0, 2.1e-3]))


@pytest.mark.parametrize("distance, angle", [(-1e-3, 0.01), (0.002, -0.01), (np.nan, 0.01)])
def test_selector_rejects_bad_thresholds(distance, angle):
    with pytest.raises(InputError, match="non-negative"):
        MeasurementSelector(distance, angle)


def test_online_config_with_negative_threshold_raises():
    with pytest.raises(InputError):
        OnlineArticulationEstimator(OnlineConfig(min_distance_m=-0.001))
    with pytest.raises(InputError):
        OnlineArticulationEstimator(OnlineConfig(min_angle_deg=-0.5))


def test_online_estimator_rejects_paper_type_rule():
    with pytest.raises(InputError, match="evidence"):
        OnlineArticulationEstimator(OnlineConfig(estimator=EstimatorConfig(type_rule="paper")))


# --------------------------------------------------------------------------------------------
# Streaming 600 control-loop poses
# --------------------------------------------------------------------------------------------


@dataclass
class StreamRecord:
    truth: object
    est: OnlineArticulationEstimator
    n_offered: int
    n_selected: int
    none_after_3: int  # selected measurements (n >= 3) after which an accessor returned None
    non_finite: int  # ... after which twist_world() had a NaN or inf
    none_before_3: int  # selected measurements (n < 3) after which estimate() was NOT None
    types_after_half: set
    final: object  # the incremental estimate at the end of the stream (with covariance)


def _stream(kind: str, seed: int, n_poses: int = 600, max_resolve: int | None = None) -> StreamRecord:
    rng = np.random.default_rng(seed)
    truth = _truth(kind, rng)
    theta_max = DOOR_RANGE_RAD if kind == "door" else DRAWER_RANGE_M
    config = OnlineConfig(estimator=EstimatorConfig(noise=NOISY))
    if max_resolve is not None:
        config = OnlineConfig(estimator=config.estimator, max_resolve_measurements=max_resolve)
    est = OnlineArticulationEstimator(config)
    n_selected = none_after = non_finite = none_before = 0
    types = set()
    for theta in np.linspace(0.0, theta_max, n_poses):
        if not est.add_pose(noisy_pose(truth.grasp_pose(theta), NOISY, rng), t=float(theta)):
            continue
        n_selected += 1
        assert est.n_measurements == n_selected
        if n_selected < 3:
            none_before += est.estimate(covariance=False) is not None or est.twist_world() is not None
            continue
        tw, e = est.twist_world(), est.estimate(covariance=False)
        if tw is None or e is None:
            none_after += 1
            continue
        non_finite += not (np.all(np.isfinite(tw)) and np.all(np.isfinite(e.twist_world)))
        if theta > theta_max / 2:
            types.add(e.joint_type)
    return StreamRecord(truth, est, n_poses, n_selected, none_after, non_finite, none_before, types, est.estimate())


@pytest.fixture(scope="module", params=["door", "drawer"])
def stream(request) -> StreamRecord:
    return _stream(request.param, seed=0)


@pytest.mark.slow
def test_streaming_converges(stream):
    truth, est, final = stream.truth, stream.est, stream.final
    assert stream.none_before_3 == 0
    assert stream.none_after_3 == 0
    assert stream.non_finite == 0
    # The noisy profile's 0.5-degree rotation noise makes nearly every pose a measurement.
    assert 0.5 * stream.n_offered < stream.n_selected <= stream.n_offered
    assert len(est.update_times_s) == stream.n_selected == est.n_measurements
    assert all(np.isfinite(t) and t >= 0.0 for t in est.update_times_s)
    assert len(est.trajectory()) == stream.n_selected

    assert final.joint_type is truth.joint_type
    assert stream.types_after_half == {truth.joint_type}
    assert _similarity(final.twist_world, truth) > 0.99
    assert final.n_measurements == stream.n_selected
    assert final.thetas[0] == 0.0 and final.thetas[-1] > 0.0
    np.testing.assert_allclose(est.twist_world(), final.twist_world, atol=1e-9)

    C = final.covariance_world
    assert C is not None and C.shape == (6, 6) and np.all(np.isfinite(C))
    np.testing.assert_allclose(C, C.T, atol=1e-15)
    eig = np.linalg.eigvalsh(C)
    assert eig.min() >= -1e-10 * eig.max()


# A shorter stream than the 600-pose one, with scheduled re-solves stopped at 40 measurements so
# that the last ~60 come from iSAM2 updates alone: a batch re-solve of ~580 measurements takes
# 35-70 s here (Levenberg-Marquardt from every start), too long for a unit test.
@pytest.mark.slow
@pytest.mark.parametrize("kind", ["door", "drawer"])
def test_solve_batch_agrees_with_incremental(kind):
    record = _stream(kind, seed=1, n_poses=100, max_resolve=40)
    truth, est, incremental = record.truth, record.est, record.final
    assert est.n_measurements > 80
    resolves = est.batch_resolves
    batch = est.solve_batch()
    assert est.batch_resolves == resolves + 1
    assert batch.joint_type is incremental.joint_type is truth.joint_type
    # Tangent similarity of the batch twist against the incremental one, along the true grasp path.
    theta_max = DOOR_RANGE_RAD if truth.joint_type is JointType.REVOLUTE else DRAWER_RANGE_M
    incremental_velocity = lambda th: point_velocity(incremental.twist_world, truth.grasp_position(th))  # noqa: E731
    assert tangent_similarity(batch.twist_world, truth.grasp_position, incremental_velocity, theta_max) > 0.99
    assert _similarity(batch.twist_world, truth) > 0.99
    after = est.estimate()
    assert after.covariance_world.shape == (6, 6)
    assert np.all(np.isfinite(after.covariance_world))
    assert np.all(np.isfinite(est.twist_world()))


def test_fewer_than_three_measurements():
    rng = np.random.default_rng(3)
    truth = sample_door(rng)
    est = OnlineArticulationEstimator()
    assert est.estimate() is None and est.twist_world() is None
    assert est.add_pose(truth.grasp_pose(0.0))
    assert est.add_pose(truth.grasp_pose(0.05))
    assert est.estimate() is None and est.twist_world() is None
    with pytest.raises(InputError, match="at least 3"):
        est.solve_batch()
    assert est.add_pose(truth.grasp_pose(0.10))
    assert est.estimate() is not None
    assert len(est.update_times_s) == 3


# --------------------------------------------------------------------------------------------
# Position-only streams and bad input
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["door", "drawer"])
def test_position_only_streaming(kind):
    rng = np.random.default_rng(1)
    truth = _truth(kind, rng)
    theta_max = np.deg2rad(60.0) if kind == "door" else 0.20
    est = OnlineArticulationEstimator(position_only=True)
    selected = 0
    for theta in np.linspace(0.0, theta_max, 60):
        if est.add_position(truth.grasp_position(theta) + rng.normal(scale=1e-3, size=3)):
            selected += 1
            if selected >= 3:
                assert np.all(np.isfinite(est.twist_world()))
    assert len(est.update_times_s) == selected == est.n_measurements
    assert not est.trajectory().has_orientation
    final = est.estimate()
    assert final.joint_type is truth.joint_type
    assert _similarity(final.twist_world, truth) > 0.98
    assert np.all(np.isfinite(final.covariance_world))


def test_wrong_add_method_raises():
    rng = np.random.default_rng(0)
    T = sample_door(rng).grasp_pose(0.0)
    with pytest.raises(InputError, match="add_position"):
        OnlineArticulationEstimator(position_only=True).add_pose(T)
    with pytest.raises(InputError, match="add_pose"):
        OnlineArticulationEstimator().add_position(np.asarray(T.translation()))


def test_non_finite_input_raises_and_is_not_recorded():
    rng = np.random.default_rng(0)
    truth = sample_door(rng)
    est = OnlineArticulationEstimator()
    est.add_pose(truth.grasp_pose(0.0))
    with pytest.raises(InputError, match="non-finite"):
        est.add_pose(gtsam.Pose3(gtsam.Rot3(), np.array([np.nan, 0.0, 1.0])))
    with pytest.raises(InputError, match="non-finite"):
        est.add_pose(gtsam.Pose3(truth.grasp_pose(0.1).rotation(), np.array([0.5, np.inf, 1.0])))
    assert est.n_measurements == 1 and len(est.update_times_s) == 1

    pos = OnlineArticulationEstimator(position_only=True)
    with pytest.raises(InputError, match="non-finite"):
        pos.add_position([0.1, np.nan, 0.3])
    assert pos.n_measurements == 0


# --------------------------------------------------------------------------------------------
# Robustness: a grasp slip
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("seed, max_resolve", [(0, 120), (1, 40)])
def test_slip_does_not_flip_converged_type(seed, max_resolve):
    """A 3 cm offset on 3 consecutive measurements half-way through a 90-degree door opening.

    With the default schedule (re-solves up to 120 measurements) the slip enters the batch
    re-solves at 62 and 93 measurements; with re-solves stopped at 40 it meets iSAM2 alone.
    """
    rng = np.random.default_rng(seed)
    truth = sample_door(rng)
    config = OnlineConfig(estimator=EstimatorConfig(noise=NOISY), max_resolve_measurements=max_resolve)
    est = OnlineArticulationEstimator(config)
    direction = rng.normal(size=3)
    offset = 0.03 * direction / np.linalg.norm(direction)
    slip_at, slipped, before, types_after = 60, 0, None, []
    for theta in np.linspace(0.0, DOOR_RANGE_RAD, 120):
        T = noisy_pose(truth.grasp_pose(theta), NOISY, rng)
        slipping = est.n_measurements >= slip_at and slipped < 3
        if slipping:
            if before is None:
                before = est.estimate(covariance=False)
            T = gtsam.Pose3(T.rotation(), np.asarray(T.translation()) + offset)
        if est.add_pose(T):
            slipped += slipping
            if before is not None:
                types_after.append(est.estimate(covariance=False).joint_type)
    assert slipped == 3
    assert before.joint_type is JointType.REVOLUTE
    assert _similarity(before.twist_world, truth) > 0.99  # converged before the slip
    assert set(types_after) == {JointType.REVOLUTE}
    final = est.estimate()
    assert final.joint_type is JointType.REVOLUTE
    assert _similarity(final.twist_world, truth) > 0.99


class _DoorFeed:
    """A noisy door opened to ``max_deg`` in ``n_poses`` steps, fed to an estimator that stops batch
    re-solves after 10 measurements (so that iSAM2 does the work)."""

    def __init__(self, seed: int, max_deg: float, n_poses: int):
        self.rng = np.random.default_rng(seed)
        self.truth = sample_door(self.rng)
        self.est = OnlineArticulationEstimator(OnlineConfig(estimator=EstimatorConfig(noise=NOISY),
                                                            max_resolve_measurements=10))
        self._thetas = iter(np.linspace(0.0, np.deg2rad(max_deg), n_poses))

    def until(self, n_measurements: int) -> OnlineArticulationEstimator:
        while self.est.n_measurements < n_measurements:
            self.est.add_pose(noisy_pose(self.truth.grasp_pose(next(self._thetas)), NOISY, self.rng))
        return self.est


def test_an_indeterminate_isam2_update_is_rolled_back_by_a_batch_re_solve():
    """iSAM2 raises on an indeterminate linear system; the estimator re-solves instead of crashing."""
    feed = _DoorFeed(4, 30.0, 400)
    est = feed.until(20)

    class Indeterminate:
        def update(self, *args):
            raise RuntimeError("Indeterminate linear system detected while working near variable x0")

    for state in est._states.values():
        state.isam = Indeterminate()
    resolves = est.batch_resolves
    feed.until(21)
    assert est.batch_resolves == resolves + 1
    assert all(not isinstance(s.isam, Indeterminate) for s in est._states.values())
    assert np.all(np.isfinite(est.twist_world()))


def test_a_rebuild_that_cholesky_cannot_factor_falls_back_to_qr_and_keeps_it(monkeypatch):
    """Campaign seed 4, trial 94 (a drawer): the revolute model's batch fit had its hinge 300 m away
    (Jacobian condition 3e7), iSAM2's Cholesky called it indeterminate and the trial crashed. Here a
    Cholesky that always fails stands in for that conditioning: the rebuild must succeed with QR."""
    import screwgraph.estimation.incremental_model as incremental

    real = incremental.gtsam.ISAM2

    class CholeskyFails:
        def __init__(self, params):
            self.cholesky = params.getFactorization() == "CHOLESKY"
            self.isam = real(params)

        def update(self, *args):
            if self.cholesky:
                raise RuntimeError("Indeterminate linear system detected while working near variable x0")
            return self.isam.update(*args)

        def __getattr__(self, name):
            return getattr(self.isam, name)

    monkeypatch.setattr(incremental.gtsam, "ISAM2", CholeskyFails)
    feed = _DoorFeed(4, 30.0, 400)
    est = feed.until(30)  # batch re-solves, selections and iSAM2 updates, all on QR
    assert all(s.factorization == "QR" for s in est._all_states())
    assert est.estimate().joint_type is JointType.REVOLUTE
    assert _similarity(est.twist_world(), feed.truth) > 0.95


def test_a_rebuild_that_even_qr_cannot_solve_raises_and_leaves_the_state_unchanged(monkeypatch):
    import screwgraph.estimation.incremental_model as incremental

    est = _DoorFeed(4, 30.0, 400).until(20)
    state = est._states[JointType.REVOLUTE]
    before = (state.isam, state.fit, state.n)

    class AlwaysFails:
        def __init__(self, params):
            pass

        def update(self, *args):
            raise RuntimeError("Indeterminate linear system detected while working near variable x0")

    monkeypatch.setattr(incremental.gtsam, "ISAM2", AlwaysFails)
    with pytest.raises(RuntimeError, match="Indeterminate"):
        state.reset(state.fit)
    assert (state.isam, state.fit, state.n) == before


def test_the_lagging_model_catches_up_in_steps_of_n_over_100_with_extra_iterations_only_at_the_end():
    feed = _DoorFeed(5, 80.0, 2000)
    est = feed.until(250)
    lagging = [s for m, s in est._states.items() if m != est._chosen]
    assert len(lagging) == 1 and lagging[0].n < est.n_measurements - 1  # the premise: it lags
    state, calls = lagging[0], []
    add = state.add
    state.add = lambda trajectory, indices, iterations=None: calls.append((list(indices), iterations)) or add(
        trajectory, indices, iterations)
    k = est.n_measurements - 1
    assert est._catch_up([state], k) and state.n == k + 1
    step = (k + 1) // 100
    assert step == 2 and all(len(ix) <= step for ix, _ in calls)
    assert [j for ix, _ in calls for j in ix] == list(range(calls[0][0][0], k + 1))  # every pending one, in order
    assert all(it == 0 for _, it in calls[:-1]) and calls[-1][1] == (2 if len(calls[-1][0]) > 1 else 0)
