"""Online articulation estimation with iSAM2, one measurement at a time.

Usage:
    est = OnlineArticulationEstimator()
    for T_world_ee in control_loop():          # 100 Hz or more
        if est.add_pose(T_world_ee):            # selected (2 mm / 0.5 deg) -> graph updated
            print(est.estimate().twist_world)

Per joint model (revolute, prismatic) the estimator keeps one iSAM2 instance. Each selected
measurement adds its kinematic and articulation factors with initial values predicted by the current
estimate (warm start) and runs one incremental update of the currently chosen model; the other model
catches up with its pending measurements, in steps of n / 100 (at least one), when the type is next
re-selected. While the graph is small, and whenever it has
grown by ``resolve_growth`` since the last time, every model is re-solved in batch from the
closed-form starts plus the current estimate, and iSAM2 is rebuilt from that solution: the early,
short-arc estimates are the ones most likely to sit in a poor local minimum, and the geometric
schedule keeps the amortised cost per measurement constant. The joint type is re-selected (by the
configured rule, curvature evidence by default) at every batch re-solve and every ``selection_every``
measurements. With an affordance prior, each model has a prior-free twin that is used only for that
selection. Robust (Huber) kinematic factors keep
a few outliers from flipping a converged estimate; a non-finite update is rolled back by a batch
re-solve, so no NaN is ever returned.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from screwgraph.errors import InputError
from screwgraph.estimation import articulation_graph as ag
from screwgraph.estimation.articulation_estimate import ArticulationEstimate
from screwgraph.estimation.batch_estimator import estimate_from_fits
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.estimation.factors.affordance_factor import TwistPrior
from screwgraph.estimation.incremental_model import CATCH_UP_ITERATIONS, CATCH_UP_STEPS_PER_N, IncrementalModel
from screwgraph.estimation.initial_guess import (
    candidate_twists_world,
)
from screwgraph.estimation.measurement_selection import MeasurementSelector
from screwgraph.estimation.model_fit import fit_joint_model, fit_rigid, with_full_graph
from screwgraph.screw import JointType
from screwgraph.trajectory import Trajectory


@dataclass(frozen=True)
class OnlineConfig:
    """Settings of the online estimator.

    Attributes:
        estimator: the batch estimator's settings (noise, robust kernel, type rule).
        min_distance_m, min_angle_deg: measurement selection thresholds (paper: 2 mm, 0.5 degrees).
        resolve_growth: batch re-solve whenever the graph has grown by this factor.
        max_resolve_measurements: no scheduled batch re-solves beyond this many measurements.
        selection_every: re-select the joint type every this many measurements between re-solves (or every
            n / 10 once the graph holds n > 10 * selection_every measurements).
        relinearize_threshold: iSAM2 relinearisation threshold.
        resolve_starts: a batch re-solve optimises only this many starts, those of lowest initial cost
            (the closed-form guesses, the previous estimates and the prior).
    """

    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    min_distance_m: float = 0.002
    min_angle_deg: float = 0.5
    resolve_growth: float = 1.5
    max_resolve_measurements: int = 120
    selection_every: int = 10
    resolve_starts: int = 4
    relinearize_threshold: float = 0.01


class OnlineArticulationEstimator:
    """Streams grasp poses (or positions) into per-model iSAM2 graphs and returns the latest estimate."""

    MODELS = (JointType.REVOLUTE, JointType.PRISMATIC)

    def __init__(self, config: OnlineConfig = OnlineConfig(), prior: TwistPrior | None = None,
                 position_only: bool = False, type_prior: dict[JointType, float] | None = None):
        if config.estimator.type_rule not in ("evidence", "bic"):
            raise InputError("the online estimator fits revolute and prismatic models and needs type_rule "
                             f"'evidence' or 'bic'; got {config.estimator.type_rule!r}")
        self.config, self.prior, self.type_prior = config, prior, type_prior
        self.position_only = position_only
        self.selector = MeasurementSelector(config.min_distance_m, np.deg2rad(config.min_angle_deg))
        settings = config.estimator.graph_settings(position_only)
        self._states = {m: IncrementalModel(m, settings, config.relinearize_threshold) for m in self.MODELS}
        # With an affordance prior, the type is chosen on maximum-likelihood twins of the models: a prior
        # that pulls its model's fit away from the data must not count against that model.
        self._ml_states = {} if prior is None else {
            m: IncrementalModel(m, settings, config.relinearize_threshold) for m in self.MODELS}
        # Growing buffers (capacity doubles), so that the trajectory so far is a view, not a copy.
        self._buffer = np.empty((64, 8))  # x y z qx qy qz qw t
        self._n = 0
        self._last_resolve_n = 0
        self._estimate: ArticulationEstimate | None = None
        self._since_selection = 0
        self._stale = False
        self._chosen = JointType.RIGID
        self._prior_rejected: set[JointType] = set()
        #: Wall-clock seconds of each graph update (selected measurements only), for benchmarks.
        self.update_times_s: list[float] = []
        self.batch_resolves = 0
        #: Single-model refits of a state that had fallen behind the rigid fit (see ``_current_fits``).
        self.repairs = 0

    @property
    def n_measurements(self) -> int:
        return self._n

    def trajectory(self) -> Trajectory:
        """The selected measurements so far."""
        rows = self._buffer[:self._n]
        return Trajectory(rows[:, :3], None if self.position_only else rows[:, 3:7], None, "online")

    @property
    def _first_position(self) -> np.ndarray:
        return self._buffer[0, :3]

    def add_pose(self, T_world_ee: gtsam.Pose3, t: float | None = None) -> bool:
        """Offer one measured grasp pose; returns True if it was selected and the graph updated."""
        if self.position_only:
            raise InputError("this estimator was created for positions only; call add_position")
        p = np.asarray(T_world_ee.translation(), dtype=float)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(T_world_ee.rotation().matrix()))):
            raise InputError(f"non-finite pose offered to the online estimator: {T_world_ee}")
        if not self.selector.accept(p, T_world_ee.rotation()):
            return False
        q = T_world_ee.rotation().toQuaternion()
        return self._add(p, t, (q.x(), q.y(), q.z(), q.w()))

    def add_position(self, p_world_ee, t: float | None = None) -> bool:
        """Offer one measured grasp position (position-only estimator)."""
        if not self.position_only:
            raise InputError("this estimator expects full poses; call add_pose or create it with position_only=True")
        p = np.asarray(p_world_ee, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)):
            raise InputError(f"non-finite position offered to the online estimator: {p}")
        if not self.selector.accept(p):
            return False
        return self._add(p, t)

    def _add(self, p: np.ndarray, t: float | None, q_xyzw=(0.0, 0.0, 0.0, 1.0)) -> bool:
        start = time.perf_counter()
        if self._n == self._buffer.shape[0]:
            self._buffer = np.concatenate([self._buffer, np.empty_like(self._buffer)])
        self._buffer[self._n] = (*p, *q_xyzw, np.nan if t is None else float(t))
        self._n += 1
        n = self.n_measurements
        if n >= 3:
            due = n >= self._last_resolve_n * self.config.resolve_growth and n <= self.config.max_resolve_measurements
            if self._last_resolve_n == 0 or due:
                self.solve_batch()
            else:
                self._incremental_update()
        self.update_times_s.append(time.perf_counter() - start)
        return True

    def _incremental_update(self) -> None:
        """Update the chosen model (and its maximum-likelihood twin) now; the others catch up at selection."""
        k = self.n_measurements - 1
        self._since_selection += 1
        # The evidence for a type changes by O(1/n) per measurement, so long streams re-select less often.
        if self._since_selection >= max(self.config.selection_every, self.n_measurements // 10):
            self._select()
            return
        self._stale = True
        if self._chosen != JointType.RIGID:
            chosen = [self._states[self._chosen]] + ([self._ml_states[self._chosen]] if self._ml_states else [])
            if not self._catch_up(chosen, k):
                self.solve_batch()  # roll back a non-finite update

    def _catch_up(self, states, k: int) -> bool:
        trajectory = self.trajectory()
        # In small steps: each step's new angles are projected from a twist that has seen the steps
        # before. One burst projected from a stale twist put angles on the wrong branch (measured in the
        # closed loop: a door's revolute model, lagging while prismatic was chosen, ended 50 to 1e6 times
        # worse than the data, and the door was followed along its chord). Steps grow with n (n / 100
        # measurements), where the twist is settled, to bound the time a selection takes; only the last
        # step gets the extra iterations of a multi-measurement update.
        step = max(1, (k + 1) // CATCH_UP_STEPS_PER_N)
        for state in states:
            while state.n <= k:
                last = state.n + step > k
                indices = list(range(state.n, min(state.n + step, k + 1)))
                if not state.add(trajectory, indices, CATCH_UP_ITERATIONS if last and len(indices) > 1 else 0):
                    return False
        return True

    def solve_batch(self) -> ArticulationEstimate:
        """Re-solve every model in batch (warm-started) and rebuild iSAM2 from the solutions."""
        trajectory = self.trajectory()
        if len(trajectory) < 3:
            raise InputError(f"need at least 3 selected measurements for an estimate; have {len(trajectory)}")
        starts = candidate_twists_world(trajectory)
        for state in self._all_states():
            if state.latest is not None:
                starts.append(state.fit.twist_world)
                starts.append(state.twist_world())
        k = self.config.resolve_starts
        for model, state in self._ml_states.items():
            state.reset(self._batch_fit(model, trajectory, None, starts, k))
        for model, state in self._states.items():
            # A prior-free twin has just been fitted from every start: the prior's fit starts from it.
            own = starts
            if model in self._ml_states:
                own = [self._ml_states[model].fit.twist_world]
                if state.latest is not None:
                    own += [state.fit.twist_world, state.twist_world()]
            state.reset(self._batch_fit(model, trajectory, self.prior, own, k))
        self._last_resolve_n = len(trajectory)
        self.batch_resolves += 1
        self._select()
        return self._estimate

    def _batch_fit(self, model: JointType, trajectory: Trajectory, prior, starts, max_starts: int):
        """A batch fit of one model for an iSAM2 rebuild (solved in the configured graph form, handed over in the full one)."""
        fit = fit_joint_model(model, trajectory, self.config.estimator, prior, starts, max_starts)
        return with_full_graph(fit, trajectory, self.config.estimator, prior)

    def _all_states(self) -> list[IncrementalModel]:
        return list(self._states.values()) + list(self._ml_states.values())

    def _select(self) -> None:
        """Bring every model up to date and re-select the joint type."""
        if not self._catch_up(self._all_states(), self.n_measurements - 1) \
                or not all(state.relinearize() for state in self._all_states()):
            self.solve_batch()
            return
        trajectory = self.trajectory()
        rigid = fit_rigid(trajectory, self.config.estimator)
        # The states without the prior: the twins if there is a prior, else the states themselves.
        fits = {JointType.RIGID: rigid, **self._current_fits(self._ml_states or self._states, rigid, repair=True)}
        report = fits if not self._ml_states else {
            JointType.RIGID: rigid, **self._current_fits(self._states, rigid, repair=False)}
        self._estimate = estimate_from_fits(fits, self._first_position, self.config.estimator.type_rule, self.type_prior,
                                            covariance=False, config=self.config.estimator,
                                            has_orientation=not self.position_only, report_fits=report,
                                            twist_prior=self.prior)
        self._prior_rejected = {JointType(name) for name in self._estimate.diagnostics.get("prior_rejected", {})}
        self._chosen = self._estimate.joint_type
        self._since_selection = 0
        self._stale = False

    def _current_fits(self, states: dict[JointType, IncrementalModel], rigid, repair: bool) -> dict:
        """Each state's fit now; with ``repair`` (prior-free states), one worse than no motion is refitted.

        A moving model contains the rigid one (every angle zero), so a prior-free data cost above the
        rigid fit's means iSAM2 sits on a wrong branch of the angles, not that the model is wrong.
        Measured on a campaign flap: after the last scheduled re-solve the revolute state's cost had
        grown to 2e7 (rigid: thousands, the revolute batch fit: 3.7), and the flap was typed prismatic.
        The refit is a batch solve of that one model (``resolve_starts`` starts), which also rebuilds
        its iSAM2. States with the prior are not repaired: a wrong prior can hold its state's cost above
        the rigid fit's, and then drop_contradicted_prior reports the prior-free twin instead (refitting
        such states at every selection cost 80 s of CPU on a campaign door whose prior was rejected).
        """
        fits = {}
        for model, state in states.items():
            fits[model] = state.fit_now()
            if not (repair and fits[model].data_error > rigid.data_error):
                continue
            trajectory = self.trajectory()
            starts = candidate_twists_world(trajectory) + [state.twist_world()]
            try:
                state.reset(self._batch_fit(model, trajectory, None, starts, self.config.resolve_starts))
            except RuntimeError:  # an indeterminate system (measured once in a campaign): keep the state
                continue
            self.repairs += 1
            fits[model] = state.fit
        return fits

    def _reported_state(self, model: JointType) -> IncrementalModel:
        """The model's state whose twist is reported: the prior-free twin where the data contradict the prior."""
        return self._ml_states[model] if model in self._prior_rejected else self._states[model]

    def _refresh_estimate(self) -> None:
        """The chosen model's latest twist, without re-running model selection."""
        self._stale = False
        if self._chosen == JointType.RIGID:
            return
        fit = self._reported_state(self._chosen).fit_now(with_error=False)
        self._estimate = estimate_from_fits({self._chosen: fit}, self._first_position, "fixed",
                                            None, covariance=False, probabilities=self._estimate.type_probabilities,
                                            diagnostics=self._estimate.diagnostics)

    def twist_world(self) -> np.ndarray | None:
        """The latest normalised spatial twist of the selected model (cheap: for a control loop)."""
        if self._estimate is None:
            return None
        if self._chosen == JointType.RIGID:
            return np.zeros(6)
        xi_world = self._reported_state(self._chosen).twist_world()
        sign = np.sign(self._estimate.twist_world @ xi_world) or 1.0
        return sign * xi_world / np.linalg.norm(xi_world[:3] if self._chosen == JointType.REVOLUTE else xi_world[3:])

    def estimate(self, covariance: bool = True) -> ArticulationEstimate | None:
        """The latest estimate (None before 3 measurements), with the marginal covariance of the twist."""
        if self._estimate is None:
            return None
        if self._stale:
            self._refresh_estimate()
        if not covariance or self._estimate.joint_type is JointType.RIGID:
            return self._estimate
        state = self._reported_state(self._estimate.joint_type)
        joint = state.isam.jointMarginalCovariance([ag.KEY_XI, ag.KEY_REF]).fullMatrix()
        return estimate_from_fits({state.model: state.fit_now(with_error=False)}, self._first_position, "fixed", None,
                                  probabilities=self._estimate.type_probabilities, joint_covariance=joint,
                                  diagnostics=self._estimate.diagnostics)
