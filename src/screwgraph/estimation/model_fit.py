"""Fitting one joint model: its factor graph solved by Levenberg-Marquardt from several starts.

A joint model (revolute, prismatic, the paper's unconstrained screw, or rigid: no motion) is the graph of
:mod:`~screwgraph.estimation.articulation_graph` over every measurement. It is solved from each closed-form
start of :mod:`~screwgraph.estimation.initial_guess` and the lowest cost wins: the cost surface of a short
arc has poor local minima, and the starts cost little next to the solve. The result, :class:`ModelFit`, keeps
what the type selection needs (cost, parameter counts, BIC) and the graph for the twist's covariance.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from screwgraph.errors import EstimationError
from screwgraph.estimation import articulation_graph as ag
from screwgraph.estimation.estimator_config import EstimatorConfig
from screwgraph.estimation.factors.affordance_factor import TwistPrior, prior_in_reference_frame
from screwgraph.estimation.factors.projected_articulation_factor import ProjectedArticulation
from screwgraph.estimation.initial_guess import (
    candidate_twists_world,
    cast_to_model,
    project_thetas,
    reference_pose_guess,
)
from screwgraph.estimation.joint_parameters import (
    insert_joint_parameter,
    read_twist,
    twist_and_jacobian,
    twist_prior_factor,
)
from screwgraph.noise_profile import MeasurementNoise
from screwgraph.screw import JointType, transform_twist
from screwgraph.trajectory import Trajectory


@dataclass(frozen=True)
class ModelFit:
    """The solution of one joint model's graph.

    ``xi_ref`` is in the frame of ``T_world_ref`` (the static part B); ``thetas`` are the angles of
    the fitted measurements (``thetas[0] == 0``). ``data_error`` is the cost of the kinematic and
    articulation factors alone (GTSAM's ``0.5 * sum ||r||^2``, robust kernel applied), in units of ``noise``
    (the measurement noise the fit assumed; None: the estimator configuration's).
    """

    model: JointType
    T_world_ref: gtsam.Pose3
    xi_ref: np.ndarray
    thetas: np.ndarray
    data_error: float
    n_params: int
    n_obs: int
    n_local: int = 0
    obs_dim: int = 6
    graph: gtsam.NonlinearFactorGraph | None = None
    values: gtsam.Values | None = None
    data: gtsam.NonlinearFactorGraph | None = None
    noise: MeasurementNoise | None = None
    #: For the rigid model with the noise read from the data: its probability as tested at the noise of the data
    #: at rest (``noise_scale``), which the type choice uses instead of the BICs at ``noise``; else None.
    at_rest_probability: float | None = None

    @property
    def bic(self) -> float:
        """``2 * data_error + k log n`` for the global parameters, ``+ log d`` per angle.

        Each angle theta_k is informed only by its own measurement's ``d`` scalars, so it is
        penalised by ``log d`` rather than ``log n`` (a per-parameter BIC). Charging ``log n`` for
        every angle would make a short, clearly significant motion look rigid.
        """
        return 2.0 * self.data_error + self.n_params * np.log(max(self.n_obs, 2)) + self.n_local * np.log(self.obs_dim)

    @property
    def twist_world(self) -> np.ndarray:
        return transform_twist(self.T_world_ref, self.xi_ref)

    def twist_covariance_world(self) -> np.ndarray | None:
        """Marginal covariance of the spatial twist, propagated from that of ``xi`` and ``T_world_B``."""
        if self.graph is None or self.values is None:
            return None
        try:
            marginals = gtsam.Marginals(self.graph, self.values)
            joint = marginals.jointMarginalCovariance([ag.KEY_XI, ag.KEY_REF]).fullMatrix()
        except RuntimeError:
            return None
        _, d_xi = twist_and_jacobian(self.model, self.values, ag.KEY_XI)
        return world_twist_covariance(self.T_world_ref, self.xi_ref, d_xi, joint)


def world_twist_covariance(T_world_ref: gtsam.Pose3, xi_ref: np.ndarray, d_xi: np.ndarray, joint_cov: np.ndarray) -> np.ndarray:
    """Covariance of ``Ad(T_world_B) xi`` given the joint covariance of (joint parameters, ``T_world_B``).

    With ``T_world_B <- T_world_B Exp(delta)`` and ``d xi = d_xi d(parameters)``:
    ``d xi_world = Ad(T) d_xi d(parameters) - Ad(T) ad(xi) delta``.
    """
    ad_T = T_world_ref.AdjointMap()
    jac = np.hstack([ad_T @ d_xi, -ad_T @ gtsam.Pose3.adjointMap(xi_ref)])
    cov = jac @ joint_cov @ jac.T
    return 0.5 * (cov + cov.T)


def _affordance(model: JointType, prior: TwistPrior | None, T_world_ref: gtsam.Pose3):
    """The affordance factor if the prior is of this model's type, else None."""
    if prior is None or model == JointType.SCREW or prior.joint_type is not model:
        return None, None
    xi_tilde, cov = prior_in_reference_frame(prior, T_world_ref)
    noise = gtsam.noiseModel.Gaussian.Covariance(cov)
    return twist_prior_factor(model, ag.KEY_XI, xi_tilde, noise), xi_tilde


def _initial_values(model, settings, trajectory, indices, T_world_ref, xi_ref):
    thetas = project_thetas(trajectory, indices, T_world_ref, xi_ref)
    thetas = thetas - thetas[0]
    values = gtsam.Values()
    insert_joint_parameter(values, ag.KEY_XI, model, xi_ref)
    values.insert(ag.KEY_REF, T_world_ref)
    for k, theta in zip(indices, thetas):
        ag.insert_measurement_values(values, settings, trajectory, int(k), T_world_ref, xi_ref, theta)
    return values


def _solve(graph, values, max_iterations, relative_tolerance=1e-10):
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(relative_tolerance)
    params.setAbsoluteErrorTol(1e-12)
    try:
        result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    except RuntimeError:
        return None, np.inf
    error = graph.error(result)
    return (result, error) if np.isfinite(error) else (None, np.inf)


def fit_joint_model(
    model: JointType,
    trajectory: Trajectory,
    config: EstimatorConfig = EstimatorConfig(),
    prior: TwistPrior | None = None,
    starts_world: list[np.ndarray] | None = None,
    max_starts: int | None = None,
) -> ModelFit:
    """Fit one joint model to all measurements of ``trajectory``; raises EstimationError if no start converges.

    ``max_starts`` keeps only the starts with the lowest initial cost (the online estimator's re-solves use
    this: with a converged estimate among the starts, optimising every closed-form guess is wasted time).
    """
    settings = config.graph_settings(not trajectory.has_orientation)
    indices = np.arange(len(trajectory))
    T_world_ref = reference_pose_guess(trajectory)
    affordance, xi_tilde = _affordance(model, prior, T_world_ref)
    starts = list(starts_world) if starts_world is not None else candidate_twists_world(trajectory)
    if prior is not None:
        starts.append(np.asarray(prior.twist_world, dtype=float))
    if config.angles == "eliminated":
        return _fit_projected(model, trajectory, config, settings, T_world_ref, affordance, xi_tilde, starts, max_starts)
    data = ag.data_factors(model, settings, trajectory, indices)
    problems = []
    for xi_world in starts:
        xi_ref = cast_to_model(xi_world, model, T_world_ref)
        if xi_ref is None:
            continue
        graph = gtsam.NonlinearFactorGraph(data)
        graph.push_back(ag.model_factors(model, settings, xi_ref if xi_tilde is None else xi_tilde, T_world_ref, affordance))
        problems.append((graph, _initial_values(model, settings, trajectory, indices, T_world_ref, xi_ref)))
    if max_starts is not None and len(problems) > max_starts:
        initial_cost = [graph.error(values) for graph, values in problems]
        problems = [problems[i] for i in np.argsort(initial_cost)[:max_starts]]
    best = (None, np.inf, None)
    for graph, values in problems:
        result, error = _solve(graph, values, config.max_iterations)
        if error < best[1]:
            best = (result, error, graph)
    result, _, graph = best
    if result is None:
        raise EstimationError(f"no start of the {model} model converged on {trajectory.source}")
    return _model_fit(model, settings, trajectory, data, graph, result)


def _fit_projected(model, trajectory, config, settings, T_world_ref, affordance, xi_tilde, starts, max_starts):
    """``fit_joint_model`` on the graph whose part poses and angles are eliminated (``projected_articulation_factor``)."""
    indices = np.arange(len(trajectory))
    measurements = ProjectedArticulation(model, trajectory, settings.noise, settings.robust, settings.model_sigma_ratio,
                                         np.zeros(len(trajectory)))
    problems = []
    for xi_world in starts:
        xi_ref = cast_to_model(xi_world, model, T_world_ref)
        if xi_ref is None:
            continue
        thetas = project_thetas(trajectory, indices, T_world_ref, xi_ref)
        data = measurements.starting_at(thetas - thetas[0])
        graph = gtsam.NonlinearFactorGraph()
        graph.add(data.factor(ag.KEY_XI, ag.KEY_REF))
        graph.push_back(ag.model_factors(model, settings, xi_ref if xi_tilde is None else xi_tilde, T_world_ref, affordance))
        values = gtsam.Values()
        insert_joint_parameter(values, ag.KEY_XI, model, xi_ref)
        values.insert(ag.KEY_REF, T_world_ref)
        problems.append((graph, values, data))
    result, graph, data = _solve_from_best_starts(problems, config, max_starts)
    if result is None:
        raise EstimationError(f"no start of the {model} model converged on {trajectory.source}")
    data_graph = gtsam.NonlinearFactorGraph()
    data_graph.add(graph.at(0))  # the graph is this factor, then the model's own (marginalised_model relies on it)
    return model_fit_from_values(model, settings, len(trajectory), result, data_graph, graph,
                                 thetas=data.angles_at(result, ag.KEY_XI, ag.KEY_REF))


#: The eliminated graph's starts solved whatever their cost (the rest only if they begin below the best end).
ELIMINATED_STARTS = 2
#: Relative decrease of the cost below which the eliminated graph's solve stops. The type choice compares
#: costs to about 0.1 (half chi-square units); 1e-6 of a cost is far below that for any cost under 1e4, and
#: a fit that costs more loses its comparison by far more.
ELIMINATED_RELATIVE_TOLERANCE = 1e-6


def _solve_from_best_starts(problems, config, max_starts):
    """Solve the starts in order of their cost; returns the lowest end ``(values, graph, data)``.

    With the angles eliminated, a start's cost is that of its own best angles, a good guide to where it
    ends. The ``ELIMINATED_STARTS`` (or ``max_starts``) cheapest are solved; a further start is solved only
    if it begins below the lowest cost reached so far (it must then end lower still, so it cannot be
    skipped). The closed-form starts of one model often lead to one minimum: solving each of them was most of
    the batch's time.
    """
    costs = np.array([graph.error(values) for graph, values, _ in problems])
    always = ELIMINATED_STARTS if max_starts is None else max_starts
    best = (None, np.inf, None, None)
    for rank, i in enumerate(np.argsort(costs)):
        if rank >= always and not costs[i] < best[1]:
            continue
        graph, values, data = problems[i]
        result, error = _solve(graph, values, config.max_iterations, ELIMINATED_RELATIVE_TOLERANCE)
        if error < best[1]:
            best = (result, error, graph, data)
    return best[0], best[2], best[3]


def _model_fit(model, settings, trajectory, data, graph, result) -> ModelFit:
    return model_fit_from_values(model, settings, len(trajectory), result, data, graph)


def model_fit_from_values(model: JointType, settings: ag.GraphSettings, n: int, values: gtsam.Values,
                          data: gtsam.NonlinearFactorGraph | None, graph: gtsam.NonlinearFactorGraph | None = None,
                          thetas: np.ndarray | None = None) -> ModelFit:
    """A ModelFit from the solved values of a model's graph over measurements ``0 .. n-1``.

    ``data`` (the kinematic and articulation factors) gives ``data_error``; without it the error is
    reported as NaN (callers that only need the twist skip the cost of evaluating it). ``thetas`` are read
    from ``values`` unless given (the eliminated graph has no angle variables).
    """
    if thetas is None:
        thetas = np.array([0.0] + [values.atDouble(ag.key_theta(k)) for k in range(1, n)])
    dim = ag.data_dimension(settings)
    ref_dof = 3 if settings.position_only else 6
    return ModelFit(
        model=model,
        T_world_ref=values.atPose3(ag.KEY_REF),
        xi_ref=read_twist(model, values, ag.KEY_XI),
        thetas=thetas,
        data_error=float(data.error(values)) if data is not None else float("nan"),
        n_params=ag.MODEL_DOF[model] + ref_dof,
        n_obs=dim * n,
        n_local=n - 1,
        obs_dim=dim,
        graph=graph,
        values=values,
        data=data,
        noise=settings.noise,
    )


def fit_rigid(trajectory: Trajectory, config: EstimatorConfig = EstimatorConfig()) -> ModelFit:
    """The no-motion model: every measurement is of one fixed pose ``T_world_B``."""
    settings = config.graph_settings(not trajectory.has_orientation)
    data = gtsam.NonlinearFactorGraph()
    noise = settings.kinematic_noise()
    for k in range(len(trajectory)):
        data.add(ag.measurement_factor(settings, trajectory, k, noise, key=ag.KEY_REF))
    T_first = reference_pose_guess(trajectory)
    graph = gtsam.NonlinearFactorGraph(data)
    if settings.position_only:
        graph.add(ag.rotation_gauge_prior(T_first))
    # Start at the mean position (and the first rotation): LM then converges in a few iterations.
    T_world_ref = gtsam.Pose3(T_first.rotation(), trajectory.positions_world.mean(axis=0))
    values = gtsam.Values()
    values.insert(ag.KEY_REF, T_world_ref)
    result, _ = _solve(graph, values, 20)
    if result is None:
        raise EstimationError(f"the rigid model did not converge on {trajectory.source}")
    ref_dof = 3 if settings.position_only else 6
    n = len(trajectory)
    own = gtsam.NonlinearFactorGraph()  # the model's own factors: the gauge prior of position-only data
    if settings.position_only:
        own.add(graph.at(graph.size() - 1))
    return ModelFit(JointType.RIGID, result.atPose3(ag.KEY_REF), np.zeros(6), np.zeros(n),
                    float(data.error(result)), ref_dof, ag.data_dimension(settings) * n,
                    0, ag.data_dimension(settings), graph=own, values=result, data=data,
                    noise=settings.noise)
