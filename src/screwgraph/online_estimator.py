"""Online articulation estimation with iSAM2, one measurement at a time.

Usage:
    est = OnlineArticulationEstimator()
    for T_world_ee in control_loop():          # 100 Hz or more
        if est.add_pose(T_world_ee):            # selected (2 mm / 0.5 deg) -> graph updated
            print(est.estimate().twist_world)

Per joint model (revolute, prismatic) the estimator keeps one iSAM2 instance. Each selected
measurement adds its kinematic and articulation factors with initial values predicted by the current
estimate (warm start) and runs one incremental update. While the graph is small, and whenever it has
grown by ``resolve_growth`` since the last time, every model is re-solved in batch from the
closed-form starts plus the current estimate, and iSAM2 is rebuilt from that solution: the early,
short-arc estimates are the ones most likely to sit in a poor local minimum, and the geometric
schedule keeps the amortised cost per measurement constant. The joint type is re-selected (BIC) at
every batch re-solve and every ``selection_every`` measurements. Robust (Huber) kinematic factors keep
a few outliers from flipping a converged estimate; a non-finite update is rolled back by a batch
re-solve, so no NaN is ever returned.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from screwgraph import articulation_graph as ag
from screwgraph.affordance_factor import TwistPrior
from screwgraph.articulation_estimate import ArticulationEstimate
from screwgraph.errors import InputError
from screwgraph.estimator import (
    EstimatorConfig,
    ModelFit,
    estimate_from_fits,
    fit_joint_model,
    fit_rigid,
)
from screwgraph.initial_guess import candidate_twists_world, project_thetas
from screwgraph.joint_parameters import read_twist
from screwgraph.measurement_selection import MeasurementSelector
from screwgraph.trajectory import Trajectory


@dataclass(frozen=True)
class OnlineConfig:
    """Settings of the online estimator.

    Attributes:
        estimator: the batch estimator's settings (noise, robust kernel, type rule).
        min_distance_m, min_angle_deg: measurement selection thresholds (paper: 2 mm, 0.5 degrees).
        resolve_growth: batch re-solve whenever the graph has grown by this factor.
        max_resolve_measurements: no scheduled batch re-solves beyond this many measurements.
        selection_every: re-select the joint type every this many measurements between re-solves.
        relinearize_threshold: iSAM2 relinearisation threshold.
    """

    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    min_distance_m: float = 0.002
    min_angle_deg: float = 0.5
    resolve_growth: float = 1.5
    max_resolve_measurements: int = 120
    selection_every: int = 10
    relinearize_threshold: float = 0.01


class _ModelState:
    """One joint model's iSAM2 instance and its latest solution."""

    def __init__(self, model: str, settings: ag.GraphSettings, relinearize_threshold: float):
        self.model, self.settings = model, settings
        self.relinearize_threshold = relinearize_threshold
        self.isam: gtsam.ISAM2 | None = None
        self.fit: ModelFit | None = None
        self.values: gtsam.Values | None = None

    def reset(self, fit: ModelFit) -> None:
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.relinearize_threshold)
        # Checking every variable for relinearisation at every update costs more than it gains:
        # a converged twist moves by far less than the threshold per measurement.
        params.relinearizeSkip = 10
        self.isam = gtsam.ISAM2(params)
        self.isam.update(fit.graph, fit.values)
        self.values, self.fit = fit.values, fit

    def twist_and_ref(self) -> tuple[np.ndarray, gtsam.Pose3]:
        return read_twist(self.model, self.values, ag.KEY_XI), self.values.atPose3(ag.KEY_REF)

    def add(self, trajectory: Trajectory, k: int, previous_theta: float) -> bool:
        """One incremental update with measurement k; False if it produced a non-finite estimate."""
        xi_ref, T_world_ref = self.twist_and_ref()
        theta = _continue_angle(project_thetas(trajectory, [0, k], T_world_ref, xi_ref), previous_theta, self.model, xi_ref)
        new_values = gtsam.Values()
        ag.insert_measurement_values(new_values, self.settings, trajectory, k, T_world_ref, xi_ref, theta)
        self.isam.update(ag.data_factors(self.model, self.settings, trajectory, [k]), new_values)
        values = self.isam.calculateEstimate()
        xi, T = read_twist(self.model, values, ag.KEY_XI), values.atPose3(ag.KEY_REF)
        if not (np.all(np.isfinite(xi)) and np.all(np.isfinite(T.matrix()))):
            return False
        self.values = values
        return True


def _continue_angle(thetas: np.ndarray, previous: float, model: str, xi_ref: np.ndarray) -> float:
    """The projected angle of the new measurement, unwrapped next to the previous one."""
    theta = float(thetas[1] - thetas[0])
    if model == "revolute":
        period = 2 * np.pi / max(np.linalg.norm(xi_ref[:3]), 1e-12)
        theta = previous + (theta - previous + period / 2) % period - period / 2
    return theta


class OnlineArticulationEstimator:
    """Streams grasp poses (or positions) into per-model iSAM2 graphs and returns the latest estimate."""

    MODELS = ("revolute", "prismatic")

    def __init__(self, config: OnlineConfig = OnlineConfig(), prior: TwistPrior | None = None,
                 position_only: bool = False, type_prior: dict[str, float] | None = None):
        if config.estimator.type_rule != "bic":
            raise InputError("the online estimator selects the joint type by BIC; use type_rule='bic'")
        self.config, self.prior, self.type_prior = config, prior, type_prior
        self.position_only = position_only
        self.selector = MeasurementSelector(config.min_distance_m, np.deg2rad(config.min_angle_deg))
        settings = config.estimator.graph_settings(position_only)
        self._states = {m: _ModelState(m, settings, config.relinearize_threshold) for m in self.MODELS}
        self._positions: list[np.ndarray] = []
        self._quaternions: list[np.ndarray] = []
        self._times: list[float] = []
        self._last_resolve_n = 0
        self._estimate: ArticulationEstimate | None = None
        self._since_selection = 0
        self._stale = False
        self._chosen = "rigid"
        #: Wall-clock seconds of each graph update (selected measurements only), for benchmarks.
        self.update_times_s: list[float] = []
        self.batch_resolves = 0

    @property
    def n_measurements(self) -> int:
        return len(self._positions)

    def trajectory(self) -> Trajectory:
        """The selected measurements so far."""
        quats = None if self.position_only else np.array(self._quaternions).reshape(-1, 4)
        return Trajectory(np.array(self._positions).reshape(-1, 3), quats, None, "online")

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
        self._quaternions.append(np.array([q.x(), q.y(), q.z(), q.w()]))
        return self._add(p, t)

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

    def _add(self, p: np.ndarray, t: float | None) -> bool:
        start = time.perf_counter()
        self._positions.append(p)
        self._times.append(np.nan if t is None else float(t))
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
        trajectory, k = self.trajectory(), self.n_measurements - 1
        for state in self._states.values():
            previous = state.values.atDouble(ag.key_theta(k - 1)) if k > 1 else 0.0
            if not state.add(trajectory, k, previous):
                self.solve_batch()  # roll back a non-finite update
                return
        self._since_selection += 1
        if self._since_selection >= self.config.selection_every:
            self._select()
        else:
            self._stale = True

    def solve_batch(self) -> ArticulationEstimate:
        """Re-solve every model in batch (warm-started) and rebuild iSAM2 from the solutions."""
        trajectory = self.trajectory()
        if len(trajectory) < 3:
            raise InputError(f"need at least 3 selected measurements for an estimate; have {len(trajectory)}")
        starts = candidate_twists_world(trajectory)
        for state in self._states.values():
            if state.values is not None:
                starts.append(state.fit.twist_world if state.fit is not None else None)
                starts.append(_current_twist_world(state))
            fit = fit_joint_model(state.model, trajectory, self.config.estimator, self.prior,
                                  [s for s in starts if s is not None])
            state.reset(fit)
        self._last_resolve_n = len(trajectory)
        self.batch_resolves += 1
        self._select()
        return self._estimate

    def _current_fits(self) -> dict[str, ModelFit]:
        trajectory = self.trajectory()
        fits = {"rigid": fit_rigid(trajectory, self.config.estimator)}
        for model, state in self._states.items():
            fits[model] = _fit_from_values(state, trajectory)
        return fits

    def _select(self) -> None:
        fits = self._current_fits()
        self._estimate = estimate_from_fits(fits, self._positions[0], "bic", self.type_prior, covariance=False)
        self._chosen = self._estimate.joint_type.value
        self._since_selection = 0
        self._stale = False

    def _refresh_estimate(self) -> None:
        """The chosen model's latest twist, without re-running model selection."""
        self._stale = False
        if self._chosen == "rigid":
            return
        state = self._states[self._chosen]
        fit = _fit_from_values(state, self.trajectory(), with_error=False)
        self._estimate = estimate_from_fits({self._chosen: fit}, self._positions[0], "fixed",
                                            None, covariance=False, probabilities=self._estimate.type_probabilities)

    def twist_world(self) -> np.ndarray | None:
        """The latest normalised spatial twist of the selected model (cheap: for a control loop)."""
        if self._estimate is None:
            return None
        if self._chosen == "rigid":
            return np.zeros(6)
        xi_world = _current_twist_world(self._states[self._chosen])
        sign = np.sign(self._estimate.twist_world @ xi_world) or 1.0
        return sign * xi_world / np.linalg.norm(xi_world[:3] if self._chosen == "revolute" else xi_world[3:])

    def estimate(self, covariance: bool = True) -> ArticulationEstimate | None:
        """The latest estimate (None before 3 measurements), with the marginal covariance of the twist."""
        if self._estimate is None:
            return None
        if self._stale:
            self._refresh_estimate()
        if not covariance or self._estimate.joint_type.value == "rigid":
            return self._estimate
        state = self._states[self._estimate.joint_type.value]
        joint = state.isam.jointMarginalCovariance([ag.KEY_XI, ag.KEY_REF]).fullMatrix()
        fit = _fit_from_values(state, self.trajectory(), with_error=False)
        return estimate_from_fits({fit.model: fit}, self._positions[0], "fixed", None,
                                  probabilities=self._estimate.type_probabilities, joint_covariance=joint)


def _current_twist_world(state: _ModelState) -> np.ndarray:
    xi_ref, T_world_ref = state.twist_and_ref()
    return T_world_ref.AdjointMap() @ xi_ref


def _fit_from_values(state: _ModelState, trajectory: Trajectory, with_error: bool = True) -> ModelFit:
    values, n = state.values, len(trajectory)
    thetas = np.array([0.0] + [values.atDouble(ag.key_theta(k)) for k in range(1, n)])
    dim = ag.data_dimension(state.settings)
    error = 0.0
    if with_error:
        error = float(ag.data_factors(state.model, state.settings, trajectory, range(n)).error(values))
    ref_dof = 3 if state.settings.position_only else 6
    return ModelFit(state.model, values.atPose3(ag.KEY_REF), read_twist(state.model, values, ag.KEY_XI), thetas,
                    error, ag.MODEL_DOF[state.model] + ref_dof, dim * n, n - 1, dim, None, values)
