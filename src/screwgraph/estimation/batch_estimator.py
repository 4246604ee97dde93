"""Batch articulation estimation: fit each joint model by nonlinear least squares, then pick one.

Usage:
    from screwgraph.estimation.batch_estimator import estimate_articulation
    from screwgraph.trajectory_io import read_trajectory
    estimate = estimate_articulation(read_trajectory("door.csv"))
    print(estimate.joint_type, estimate.twist_world)

Each joint model (``revolute``, ``prismatic``, and the paper's unconstrained ``screw``) is a factor
graph (``articulation_graph``) solved with Levenberg-Marquardt from several closed-form starts
(``initial_guess``); ``model_selection`` then compares the fits.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from screwgraph.errors import EstimationError, InputError
from screwgraph.estimation import articulation_graph as ag
from screwgraph.estimation.articulation_estimate import (
    ArticulationEstimate,
    estimate_from_twist,
)
from screwgraph.estimation.factors.affordance_factor import (
    TwistPrior,
    prior_in_reference_frame,
)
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
from screwgraph.estimation.model_selection import (
    select_by_bic,
    select_by_evidence,
    select_by_paper_rule,
)
from screwgraph.estimation.type_evidence import TypeEvidenceConfig
from screwgraph.noise_profile import MeasurementNoise
from screwgraph.screw import JointType, transform_twist
from screwgraph.trajectory import Trajectory

TYPE_RULES = ("evidence", "bic", "paper")


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the estimator.

    Attributes:
        noise: standard deviations of one measurement (default 1 mm, 0.5 degrees).
        robust: Huber kernel on the kinematic factors, so a few outliers lose weight.
        type_rule: ``"evidence"`` (fit revolute and prismatic; curvature Bayes factor with a prior on
            hinge radii, see ``type_evidence``), ``"bic"`` (compare the fits by BIC) or ``"paper"`` (fit
            the unconstrained screw; ``|omega| < 0.01`` after normalising means prismatic).
        type_evidence: priors and losses of the ``evidence`` rule.
        model_sigma_ratio: articulation factor sigma as a fraction of the measurement sigma.
        max_iterations: Levenberg-Marquardt iteration limit per start.
    """

    noise: MeasurementNoise = field(default_factory=MeasurementNoise)
    robust: bool = True
    type_rule: str = "evidence"
    type_evidence: TypeEvidenceConfig = field(default_factory=TypeEvidenceConfig)
    model_sigma_ratio: float = 0.1
    max_iterations: int = 50

    def __post_init__(self):
        if self.type_rule not in TYPE_RULES:
            raise InputError(f"type_rule must be one of {', '.join(TYPE_RULES)}; got {self.type_rule!r}")

    def graph_settings(self, position_only: bool) -> ag.GraphSettings:
        return ag.GraphSettings(self.noise, position_only, self.robust, self.model_sigma_ratio)


@dataclass(frozen=True)
class ModelFit:
    """The solution of one joint model's graph.

    ``xi_ref`` is in the frame of ``T_world_ref`` (the static part B); ``thetas`` are the angles of
    the fitted measurements (``thetas[0] == 0``). ``data_error`` is the cost of the kinematic and
    articulation factors alone (GTSAM's ``0.5 * sum ||r||^2``, robust kernel applied).
    """

    model: str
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


def check_trajectory(trajectory: Trajectory) -> None:
    """Reject what no joint model can be fitted to (the readers check files more thoroughly)."""
    n, n_min = len(trajectory), (2 if trajectory.has_orientation else 3)
    if n < n_min:
        what = "poses" if trajectory.has_orientation else "positions"
        raise InputError(f"need at least {n_min} {what} to estimate a joint; got {n}", trajectory.source)
    if not np.all(np.isfinite(trajectory.positions_world)):
        raise InputError("positions contain NaN or inf", trajectory.source)
    if trajectory.has_orientation and not np.all(np.isfinite(trajectory.quaternions_xyzw)):
        raise InputError("quaternions contain NaN or inf", trajectory.source)


def _affordance(model: str, prior: TwistPrior | None, T_world_ref: gtsam.Pose3):
    """The affordance factor if the prior is of this model's type, else None."""
    if prior is None or model == "screw" or prior.joint_type.value != model:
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


def _solve(graph, values, max_iterations):
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-12)
    try:
        result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    except RuntimeError:
        return None, np.inf
    error = graph.error(result)
    return (result, error) if np.isfinite(error) else (None, np.inf)


def fit_joint_model(
    model: str,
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


def _model_fit(model, settings, trajectory, data, graph, result) -> ModelFit:
    return model_fit_from_values(model, settings, len(trajectory), result, data, graph)


def model_fit_from_values(model: str, settings: ag.GraphSettings, n: int, values: gtsam.Values,
                          data: gtsam.NonlinearFactorGraph | None, graph: gtsam.NonlinearFactorGraph | None = None,
                          ) -> ModelFit:
    """A ModelFit from the solved values of a model's graph over measurements ``0 .. n-1``.

    ``data`` (the kinematic and articulation factors) gives ``data_error``; without it the error is
    reported as NaN (callers that only need the twist skip the cost of evaluating it).
    """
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
    return ModelFit("rigid", result.atPose3(ag.KEY_REF), np.zeros(6), np.zeros(n),
                    float(data.error(result)), ref_dof, ag.data_dimension(settings) * n,
                    0, ag.data_dimension(settings))


def estimate_articulation(
    trajectory: Trajectory,
    config: EstimatorConfig = EstimatorConfig(),
    prior: TwistPrior | None = None,
    type_prior: dict[str, float] | None = None,
) -> ArticulationEstimate:
    """Estimate the joint from every measurement of ``trajectory`` (batch).

    ``prior`` enters the model of its own type as the affordance factor. The joint type is chosen on
    the maximum-likelihood fits (without the prior: a prior that pulls a fit away from the data must not
    count against its model); ``type_prior`` (model name -> probability) weighs that choice. Raises
    InputError for unusable data and EstimationError when no model could be fitted.
    """
    check_trajectory(trajectory)
    fits = {"rigid": fit_rigid(trajectory, config)}
    starts = candidate_twists_world(trajectory)
    models = ("screw",) if config.type_rule == "paper" else ("revolute", "prismatic")
    for model in models:
        fits[model] = fit_joint_model(model, trajectory, config, None, starts)
    report = dict(fits)
    if prior is not None:
        for model in models:
            report[model] = fit_joint_model(model, trajectory, config, prior, starts + [fits[model].twist_world])
    return estimate_from_fits(fits, trajectory.positions_world[0], config.type_rule, type_prior,
                              config=config, has_orientation=trajectory.has_orientation, report_fits=report,
                              twist_prior=prior)


def estimate_from_fits(
    fits: dict[str, ModelFit],
    first_position,
    type_rule: str = "evidence",
    type_prior: dict[str, float] | None = None,
    covariance: bool = True,
    probabilities: dict[str, float] | None = None,
    joint_covariance: np.ndarray | None = None,
    config: EstimatorConfig = EstimatorConfig(),
    has_orientation: bool = True,
    report_fits: dict[str, ModelFit] | None = None,
    twist_prior: TwistPrior | None = None,
) -> ArticulationEstimate:
    """Select the joint type among fitted models and package the chosen fit.

    ``twist_prior`` (the affordance prior, if any) informs the ``evidence`` rule.
    ``type_rule``: ``"evidence"``, ``"bic"``, ``"paper"`` (needs a ``screw`` fit), or ``"fixed"``
    (``fits`` holds the one model to report; ``probabilities`` are passed through). The type is chosen
    on ``fits``; the estimate reported is that type's fit in ``report_fits`` (default ``fits``). The
    twist covariance comes from ``joint_covariance`` (of the joint parameters and ``T_world_B``) when
    given, else from the chosen fit's graph when ``covariance`` is True.
    """
    report_fits = fits if report_fits is None else report_fits
    diagnostics = {"bic": {m: f.bic for m, f in fits.items()}}
    if type_rule == "evidence":
        joint_type, probs = select_by_evidence(fits, config.noise, has_orientation, config.type_evidence, type_prior,
                                               twist_prior, first_position)
        chosen = report_fits[joint_type.value]
    elif type_rule == "bic":
        joint_type, probs = select_by_bic(diagnostics["bic"], type_prior)
        chosen = report_fits[joint_type.value]
    elif type_rule == "paper":
        chosen = report_fits["screw"]
        joint_type, probs = select_by_paper_rule(chosen.xi_ref), None
        if fits["rigid"].bic < fits["screw"].bic:
            joint_type = JointType.RIGID
    else:
        (chosen,) = fits.values()
        joint_type, probs = JointType(chosen.model if chosen.model != "screw" else "revolute"), probabilities
    cov = None
    if joint_type is not JointType.RIGID:
        if joint_covariance is not None:
            _, d_xi = twist_and_jacobian(chosen.model, chosen.values, ag.KEY_XI)
            cov = world_twist_covariance(chosen.T_world_ref, chosen.xi_ref, d_xi, joint_covariance)
        elif covariance:
            cov = chosen.twist_covariance_world()
    return estimate_from_twist(joint_type, chosen.twist_world, chosen.thetas, chosen.T_world_ref,
                               first_position, cov, probs, diagnostics)
