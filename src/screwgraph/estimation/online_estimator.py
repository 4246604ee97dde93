"""Online articulation estimation, one measurement at a time, at a cost that does not grow with their number.

Usage:
    est = OnlineArticulationEstimator()
    for T_world_ee in control_loop():          # 100 Hz or more
        if est.add_pose(T_world_ee):            # selected (2 mm / 0.5 deg) -> every model updated
            print(est.estimate().twist_world)

Every joint model (rigid, revolute, prismatic; with an affordance prior, also the prior-free twins of the
two moving ones, used only to choose the type) is a ``marginalised_model``: its cost as a quadratic in the
joint parameters and ``T_world_B``, the angles of old measurements marginalised. Each selected measurement is
evaluated under every moving model in one stacked call (``measurement_rows``), absorbed, and followed by one
Gauss-Newton step per model; then the type is re-selected (by the configured rule, curvature evidence by
default; every n / 50 measurements once n > 50). No model lags and none catches up. While the graph is small, and whenever it has grown by
``resolve_growth`` since the last time (up to ``max_resolve_measurements``), every model is re-solved in
batch (the eliminated graph, from the closed-form starts and the current estimates) and restarted from that
solution: the early, short-arc estimates are the ones most likely to sit in a poor local minimum, and the
linearisation of a measurement absorbed while the estimate still moved is refreshed. The geometric schedule
keeps the amortised cost per measurement constant. Robust (Huber) residuals keep a few outliers from
flipping a converged estimate; a non-finite update is rolled back by a batch re-solve, so no NaN is ever
returned.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import gtsam
import numpy as np

from screwgraph.errors import InputError
from screwgraph.estimation import articulation_graph as ag
from screwgraph.estimation.articulation_estimate import ArticulationEstimate
from screwgraph.estimation.batch_estimator import estimate_from_fits
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.estimation.factors.affordance_factor import TwistPrior
from screwgraph.estimation.factors.kinematic_factor import position_measurement_factor
from screwgraph.estimation.factors.projected_articulation_factor import ProjectedArticulation
from screwgraph.estimation.initial_guess import candidate_twists_world
from screwgraph.estimation.marginalised_model import MarginalisedModel, measurement_rows
from screwgraph.estimation.measurement_selection import MeasurementIntake, MeasurementSelector
from screwgraph.estimation.model_fit import fit_joint_model, fit_rigid
from screwgraph.screw import JointType
from screwgraph.trajectory import Trajectory

#: Every moving model is relinearised at all measurements every max(this, n / 10) measurements.
RELINEARISE_EVERY = 10
#: The type is re-selected every max(1, n / this) measurements (and after every relinearisation and
#: re-solve): the evidence changes by O(1/n) per measurement, and a selection costs more than an update.
SELECTION_DIVISOR = 50


@dataclass(frozen=True)
class OnlineConfig:
    """Settings of the online estimator.

    Attributes:
        estimator: the batch estimator's settings (noise, robust kernel, type rule). Its re-solves always use
            the eliminated graph (``angles="eliminated"``), whose solution the marginalised models start from.
        min_distance_m, min_angle_deg: measurement selection thresholds (paper: 2 mm, 0.5 degrees).
        resolve_growth: batch re-solve whenever the graph has grown by this factor.
        max_resolve_measurements: no scheduled batch re-solves beyond this many measurements.
        resolve_starts: a batch re-solve optimises only this many starts, those of lowest initial cost
            (the closed-form guesses, the previous estimates and the prior).
    """

    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    min_distance_m: float = 0.002
    min_angle_deg: float = 0.5
    resolve_growth: float = 1.5
    max_resolve_measurements: int | None = None
    resolve_starts: int = 4


class OnlineArticulationEstimator(MeasurementIntake):
    """Streams grasp poses (or positions) into marginalised joint models and returns the latest estimate."""

    MODELS = (JointType.REVOLUTE, JointType.PRISMATIC)

    def __init__(self, config: OnlineConfig = OnlineConfig(), prior: TwistPrior | None = None,
                 position_only: bool = False, type_prior: dict[JointType, float] | None = None):
        if config.estimator.type_rule not in ("evidence", "bic"):
            raise InputError("the online estimator fits revolute and prismatic models and needs type_rule "
                             f"'evidence' or 'bic'; got {config.estimator.type_rule!r}")
        if config.estimator.angles != "eliminated":
            config = replace(config, estimator=replace(config.estimator, angles="eliminated"))
        self.config, self.prior, self.type_prior = config, prior, type_prior
        self.position_only = position_only
        self.selector = MeasurementSelector(config.min_distance_m, np.deg2rad(config.min_angle_deg))
        self.settings = settings = config.estimator.graph_settings(position_only)
        self._states = {m: MarginalisedModel(m, settings) for m in self.MODELS}
        # With an affordance prior, the type is chosen on maximum-likelihood twins of the models: a prior
        # that pulls its model's fit away from the data must not count against that model.
        self._ml_states = {} if prior is None else {m: MarginalisedModel(m, settings) for m in self.MODELS}
        self._rigid = MarginalisedModel(JointType.RIGID, settings)
        self._kinematic_noise = settings.kinematic_noise()
        self._template: ProjectedArticulation | None = None  # the noise, kernel and kind of data of a new row
        # Growing buffers (capacity doubles), so that the trajectory so far is a view, not a copy.
        self._buffer = np.empty((64, 8))  # x y z qx qy qz qw t
        self._n = 0
        self._last_resolve_n = self._last_relinearised_n = 0
        #: Relinearisations of every model at its current estimate (``MarginalisedModel.relinearise``).
        self.relinearisations = 0
        self._estimate: ArticulationEstimate | None = None
        self._chosen = JointType.RIGID
        self._since_selection = 0
        self._stale = False  # the models moved since the last selection: estimate() refreshes the twist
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

    def _take(self, p: np.ndarray, t: float | None, q_xyzw) -> bool:
        return self._add(p, t, (0.0, 0.0, 0.0, 1.0) if q_xyzw is None else q_xyzw)

    def add_measurement(self, p_world, t: float | None = None, q_xyzw=None) -> None:
        """Add a measurement that was selected elsewhere (``BackgroundEstimator`` selects in the control
        loop's process): position ``p_world`` and, unless position-only, the unit quaternion ``q_xyzw``."""
        p = np.asarray(p_world, dtype=float).reshape(3)
        if (q_xyzw is None) != self.position_only:
            raise InputError("a measurement has a quaternion exactly when the estimator expects full poses")
        q = (0.0, 0.0, 0.0, 1.0) if q_xyzw is None else tuple(float(v) for v in q_xyzw)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-6):
            raise InputError(f"a measurement needs a finite position and a unit quaternion; got {p}, {q}")
        self._add(p, t, q)

    def _add(self, p: np.ndarray, t: float | None, q_xyzw=(0.0, 0.0, 0.0, 1.0)) -> bool:
        start = time.perf_counter()
        if self._n == self._buffer.shape[0]:
            self._buffer = np.concatenate([self._buffer, np.empty_like(self._buffer)])
        self._buffer[self._n] = (*p, *q_xyzw, np.nan if t is None else float(t))
        self._n += 1
        n = self.n_measurements
        if n >= 3:
            last = self.config.max_resolve_measurements
            due = n >= self._last_resolve_n * self.config.resolve_growth and (last is None or n <= last)
            if self._last_resolve_n == 0 or due or not self._update(p, q_xyzw):
                self.solve_batch()
        self.update_times_s.append(time.perf_counter() - start)
        return True

    def _update(self, p: np.ndarray, q_xyzw) -> bool:
        """Absorb the newest measurement into every model and re-select the type; False if a step failed."""
        moving = self._all_states()
        for state, (e, J, theta) in zip(moving, measurement_rows(self._template, p, q_xyzw, moving)):
            if not state.absorb(e, J, theta):
                return False
        if not self._rigid.absorb_factor(self._rigid_factor(p, q_xyzw)):
            return False
        n = self.n_measurements
        self._since_selection += 1
        if n - self._last_relinearised_n >= max(RELINEARISE_EVERY, n // 10):
            self._relinearise()
            self._select()
        elif self._since_selection >= max(1, n // SELECTION_DIVISOR):
            self._select()
        else:
            self._stale = True
        return True

    def _relinearise(self) -> None:
        """Every moving model's quadratic rebuilt from all measurements at its current estimate."""
        trajectory = self.trajectory()
        measurements = ProjectedArticulation(JointType.REVOLUTE, trajectory, self.settings.noise, self.settings.robust,
                                             self.settings.model_sigma_ratio, np.zeros(len(trajectory)))
        for state in self._all_states():
            state.relinearise(measurements)
        self._last_relinearised_n = self.n_measurements
        self.relinearisations += 1

    def _rigid_factor(self, p: np.ndarray, q_xyzw) -> gtsam.NonlinearFactor:
        if self.position_only:
            return position_measurement_factor(ag.KEY_REF, p, self._kinematic_noise)
        x, y, z, w = q_xyzw
        return gtsam.PriorFactorPose3(ag.KEY_REF, gtsam.Pose3(gtsam.Rot3.Quaternion(w, x, y, z), p), self._kinematic_noise)

    def solve_batch(self) -> ArticulationEstimate:
        """Re-solve every model in batch (warm-started) and restart the marginalised models from the solutions."""
        trajectory = self.trajectory()
        if len(trajectory) < 3:
            raise InputError(f"need at least 3 selected measurements for an estimate; have {len(trajectory)}")
        starts = candidate_twists_world(trajectory)
        for state in self._all_states():
            if state.fit is not None:
                starts.append(state.fit.twist_world)
                starts.append(state.twist_world())
        k = self.config.resolve_starts
        for model, state in self._ml_states.items():
            state.reset(fit_joint_model(model, trajectory, self.config.estimator, None, starts, k))
        for model, state in self._states.items():
            # A prior-free twin has just been fitted from every start: the prior's fit starts from it.
            own = starts
            if model in self._ml_states:
                own = [self._ml_states[model].fit.twist_world]
                if state.fit is not None:
                    own += [state.fit.twist_world, state.twist_world()]
            state.reset(fit_joint_model(model, trajectory, self.config.estimator, self.prior, own, k))
        self._rigid.reset(fit_rigid(trajectory, self.config.estimator))
        self._template = ProjectedArticulation(JointType.REVOLUTE, trajectory.subset(np.arange(1)), self.settings.noise,
                                               self.settings.robust, self.settings.model_sigma_ratio, np.zeros(1))
        self._last_resolve_n = self._last_relinearised_n = len(trajectory)
        self.batch_resolves += 1
        self._select()
        return self._estimate

    def _all_states(self) -> list[MarginalisedModel]:
        return list(self._states.values()) + list(self._ml_states.values())

    def _select(self) -> None:
        """Re-select the joint type on the models' current fits."""
        rigid = self._rigid.fit_now()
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

    def _current_fits(self, states: dict[JointType, MarginalisedModel], rigid, repair: bool) -> dict:
        """Each state's fit now; with ``repair`` (prior-free states), one worse than no motion is refitted.

        A moving model contains the rigid one (every angle zero), so a prior-free data cost above the
        rigid fit's means the state sits on a wrong branch of the angles, not that the model is wrong.
        Measured on a campaign flap (with the earlier iSAM2 states): after the last scheduled re-solve the
        revolute state's cost had grown to 2e7 (rigid: thousands, the revolute batch fit: 3.7), and the flap
        was typed prismatic. The refit is a batch solve of that one model (``resolve_starts`` starts). States
        with the prior are not repaired: a wrong prior can hold its state's cost above the rigid fit's, and
        then drop_contradicted_prior reports the prior-free twin instead.
        """
        fits = {}
        for model, state in states.items():
            fits[model] = state.fit_now()
            if not (repair and fits[model].data_error > rigid.data_error):
                continue
            trajectory = self.trajectory()
            starts = candidate_twists_world(trajectory) + [state.twist_world()]
            try:
                state.reset(fit_joint_model(model, trajectory, self.config.estimator, None, starts, self.config.resolve_starts))
            except RuntimeError:  # an indeterminate system (measured once in a campaign): keep the state
                continue
            self.repairs += 1
            fits[model] = state.fit_now()
        return fits

    def _reported_state(self, model: JointType) -> MarginalisedModel:
        """The model's state whose twist is reported: the prior-free twin where the data contradict the prior."""
        return self._ml_states[model] if model in self._prior_rejected else self._states[model]

    def _refresh_estimate(self) -> None:
        """The chosen model's latest twist, without re-running the type selection."""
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
        return estimate_from_fits({state.model: state.fit_now(with_error=False)}, self._first_position, "fixed", None,
                                  probabilities=self._estimate.type_probabilities, joint_covariance=state.covariance(),
                                  diagnostics=self._estimate.diagnostics)
