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
    """A noisy door opened to ``max_deg`` in ``n_poses`` steps, fed to the online estimator."""

    def __init__(self, seed: int, max_deg: float, n_poses: int):
        self.rng = np.random.default_rng(seed)
        self.truth = sample_door(self.rng)
        self.est = OnlineArticulationEstimator(OnlineConfig(estimator=EstimatorConfig(noise=NOISY)))
        self._thetas = iter(np.linspace(0.0, np.deg2rad(max_deg), n_poses))

    def until(self, n_measurements: int) -> OnlineArticulationEstimator:
        while self.est.n_measurements < n_measurements:
            self.est.add_pose(noisy_pose(self.truth.grasp_pose(next(self._thetas)), NOISY, self.rng))
        return self.est


def test_a_step_that_cannot_be_solved_is_rolled_back_by_a_batch_re_solve():
    """A singular or non-finite update (a hinge hundreds of metres away makes the system near singular:
    campaign seed 4, trial 94) is not absorbed: the estimator re-solves in batch instead of crashing."""
    feed = _DoorFeed(4, 30.0, 400)
    est = feed.until(20)
    for state in est._states.values():
        state.H = np.full_like(state.H, np.nan)
    resolves = est.batch_resolves
    feed.until(21)
    assert est.batch_resolves == resolves + 1
    assert all(np.all(np.isfinite(s.H)) and s.n == 21 for s in est._states.values())
    assert np.all(np.isfinite(est.twist_world()))
    assert est.estimate().joint_type is JointType.REVOLUTE


def test_every_model_absorbs_every_selected_measurement():
    """No model lags: after each update every state (and the rigid one) holds every measurement."""
    feed = _DoorFeed(5, 80.0, 2000)
    for n in (12, 40, 250):
        est = feed.until(n)
        assert est._rigid.n == n and all(s.n == n for s in est._all_states())
        assert est._states[JointType.REVOLUTE].thetas.size == n


def test_an_update_evaluates_only_the_new_measurement(monkeypatch):
    """Constant time: between the geometric re-solves an update evaluates one row per moving model,
    whatever the number of measurements, and every n / 10 updates all of them; the re-solves grow by half
    each time. Both keep the mean cost per measurement constant."""
    from screwgraph.estimation.factors.projected_articulation_factor import ProjectedArticulation

    feed = _DoorFeed(6, 80.0, 2000)
    est = feed.until(100)
    rows = []
    evaluate = ProjectedArticulation.evaluate
    monkeypatch.setattr(ProjectedArticulation, "evaluate",
                        lambda self, *args, **kw: rows.append(len(self.p_world)) or evaluate(self, *args, **kw))
    per_update, resolved_at = [], []
    while est.n_measurements < 400:
        rows.clear()
        resolves = est.batch_resolves
        n = est.n_measurements
        feed.until(n + 1)
        if est.batch_resolves > resolves:
            resolved_at.append(est.n_measurements)
        else:
            per_update.append(list(rows))
    # One row per moving model; every n / 10 updates also a relinearisation over all n measurements.
    relinearising = [r for r in per_update if r != [2]]
    assert all(r[0] == 2 and min(r[1:]) >= 100 for r in relinearising)
    assert 10 <= len(relinearising) <= 16  # 100 to 400 in steps of n / 10: 10 ln 4 = 14
    assert len(per_update) - len(relinearising) > 250
    assert len(resolved_at) in (3, 4)  # 100 to 400 is 1.5^3.4
    assert all(b >= 1.5 * a for a, b in zip(resolved_at, resolved_at[1:]))


def test_the_online_estimate_stays_with_the_batch_fit_of_the_same_measurements():
    """The marginalised models lose nothing that matters: at 400 measurements, most of them absorbed one by
    one, the online twist and cost agree with a batch fit of the same measurements."""
    from screwgraph.estimation.model_fit import fit_joint_model

    feed = _DoorFeed(7, 80.0, 1500)
    est = feed.until(400)
    state = est._states[JointType.REVOLUTE]
    batch = fit_joint_model(JointType.REVOLUTE, est.trajectory(), est.config.estimator, None,
                            [state.twist_world()])
    online = est.estimate()
    assert est.n_measurements - est._last_resolve_n > 50  # the premise: the newest were absorbed, not re-solved
    assert online.joint_type is JointType.REVOLUTE
    assert abs(_similarity(online.twist_world, feed.truth) - _similarity(batch.twist_world, feed.truth)) < 0.01
    # A marginalised measurement keeps the linearisation it arrived with: its cost is that of the batch optimum
    # to within a few per cent.
    assert state.fit_now().data_error == pytest.approx(batch.data_error, rel=0.05)


@pytest.mark.parametrize("model", [JointType.REVOLUTE, JointType.PRISMATIC])
def test_a_relinearisation_moves_either_model_downhill_on_all_measurements(model):
    """``MarginalisedModel.relinearise`` runs a few LM iterations on every measurement before it rebuilds the
    quadratic, for the slide's parametrisation (a Unit3) as for the hinge's (a Pose3). (It once read every
    state's twist as a hinge's, so a slide's LM raised, was skipped, and the slide was never moved.)"""
    from screwgraph.estimation import articulation_graph as ag
    from screwgraph.estimation.factors.projected_articulation_factor import ProjectedArticulation

    rng = np.random.default_rng(8)
    truth = sample_door(rng) if model is JointType.REVOLUTE else sample_drawer(rng)
    est = OnlineArticulationEstimator(OnlineConfig(estimator=EstimatorConfig(noise=NOISY)))
    span = np.pi / 3 if model is JointType.REVOLUTE else 0.3
    for theta in np.linspace(0.0, span, 200):
        est.add_pose(noisy_pose(truth.grasp_pose(theta), NOISY, rng))
    state, settings, trajectory = est._states[model], est.settings, est.trajectory()
    measurements = ProjectedArticulation(model, trajectory, settings.noise, settings.robust,
                                         settings.model_sigma_ratio, np.zeros(len(trajectory)))
    # Knock the state off its optimum: a small step along every tangent direction.
    state.values, state._cached = state._retract(np.full(state.H.shape[0], 2e-3)), None

    def cost() -> float:
        xi, _, R, t = state.state()
        return measurements.starting_at(state.thetas).cost(xi, R, t)

    before = cost()
    est._relinearise()  # the estimator's own call: one ProjectedArticulation of the trajectory for every model
    assert cost() < 0.9 * before
    assert state.c == pytest.approx(cost(), rel=1e-6)
    assert state.n == len(trajectory) and ag.KEY_XI in state.keys
